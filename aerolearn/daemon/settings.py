"""The daemon's whole configuration: one frozen dataclass per TOML table, checked at load.

``load_settings("configs/sitl.toml")`` reads the file, builds every section with
:func:`aerolearn.core.config.from_mapping` (unknown keys, wrong types and out-of-range values
are refused with the dotted key and the file name) and resolves the ``[link]`` table
through :data:`LINKS` by its ``type``. A missing table takes its defaults.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from aerolearn.core.config import (
    check_choice,
    check_cpus,
    check_dir_name,
    check_increasing,
    check_positive,
    check_range,
    from_mapping,
    load_backend,
    load_toml,
    resolve_config_path,
)
from aerolearn.core.errors import ConfigError
from aerolearn.cues import CueConfig
from aerolearn.cues.levels import CueDebounce, CueThresholds
from aerolearn.daemon.arbiter import ArbiterConfig
from aerolearn.daemon.envelope import EnvelopeConfig
from aerolearn.daemon.field_machine import FieldConfig
from aerolearn.daemon.telemetry import TelemetryConfig
from aerolearn.daemon.view_state import ViewConfig
from aerolearn.data.journal import JournalConfig
from aerolearn.gamepads import GamepadConfig
from aerolearn.learning.features import FeatureSpec
from aerolearn.learning.policy import PolicyConfig
from aerolearn.learning.trainer import TrainerConfig
from aerolearn.links.truth_link import TruthConfig
from sitl.pilot import PilotConfig
from sitl.world.starts import paper_starts

_STARTS = paper_starts()
STARTS_AVAILABLE = {"demos": len(_STARTS.demos), "rollouts": len(_STARTS.rollouts),
                    "intervention_episodes": len(_STARTS.interventions),
                    "moving_interventions": 4 * len(_STARTS.interventions)}
"""How many episodes of each kind the session can fly: one distinct start pose each
(the moving-pad interventions cycle the intervention starts up to four times)."""

LINKS: dict[str, tuple[str, str]] = {
    "sim": ("aerolearn.links.sim_link:SimLinkConfig", "aerolearn.links.sim_link:SimLink"),
    "mavsdk": (
        "aerolearn.links.mavsdk_link:MavsdkLinkConfig",
        "aerolearn.links.mavsdk_link:MavsdkLink",
    ),
    "rosflight": (
        "aerolearn.links.rosflight_link:RosflightLinkConfig",
        "aerolearn.links.rosflight_link:RosflightLink",
    ),
}
"""Link backends by ``[link] type``: (config class, link class), imported only when chosen."""

ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class RunConfig:
    """``[run]``: pacing, rates, where data goes."""

    tick_hz: float = 50.0
    seed: int = 0
    data_dir: str = "runs/sitl"
    inference_deadline_s: float = 0.01  # a miss reuses the last action once, then holds
    episode_setup_timeout_s: float = 60.0
    max_episode_wall_s: float = 600.0  # daemon clock: wall in real time, simulated in lockstep
    torch_threads: int = 1
    pad_size_m: float = 1.0  # for the daemon's own outcome estimate on real links
    base_square_m: float = 0.5
    realtime_priority: int = 0  # 1–99: SCHED_FIFO for the event loop (aerolearn.core.realtime)
    cpus: tuple[int, ...] = ()  # pin the daemon to these CPUs (empty: all)
    gc_freeze: bool = True  # freeze the heap at start and between episodes
    flight_log_mcap: bool = True  # dataset/flightlogs/episode_N.mcap per ended episode

    def __post_init__(self) -> None:
        check_range("tick_hz", self.tick_hz, 5.0, 500.0)
        check_range("seed", self.seed, 0, None, "seeds are non-negative")
        check_range("realtime_priority", self.realtime_priority, 0, 99)
        check_cpus("cpus", self.cpus)
        check_dir_name("data_dir", self.data_dir)
        check_positive("inference_deadline_s", self.inference_deadline_s)
        check_range("inference_deadline_s", self.inference_deadline_s, None, 1.0,
                    "s; a later action is stale: 1 s is 50 ticks at 50 Hz")
        check_positive("episode_setup_timeout_s", self.episode_setup_timeout_s)
        check_range("episode_setup_timeout_s", self.episode_setup_timeout_s, None, 600.0,
                    "s; take-off and flying to the start take well under 10 min")
        check_positive("max_episode_wall_s", self.max_episode_wall_s)
        check_range("max_episode_wall_s", self.max_episode_wall_s, None, 3600.0,
                    "s; one landing episode: an hour outlasts any battery")
        check_range("torch_threads", self.torch_threads, 1, 64)
        check_range("pad_size_m", self.pad_size_m, 0.1, 20.0, "m, the pad's side")
        check_range("base_square_m", self.base_square_m, 0.01, self.pad_size_m,
                    "m, the scored square inside the pad")


MAX_UNCERTAINTY = 100.0
"""Largest configurable cue threshold (m²/s²)."""


@dataclass(frozen=True)
class CueLevelsConfig:
    """``[cue_levels]``: thresholds before calibration, and how calibration is done."""

    led_thresholds: tuple[float, ...] = (0.01, 0.02, 0.04)
    buzzer_threshold: float = 0.08
    calibrate_quantiles: tuple[float, ...] = (0.5, 0.8, 0.95)
    calibrate_buzzer_quantile: float = 0.99
    recalibrate: str = "never"  # never | first | every
    target_buzzer_rate: float = 0.02  # used by recalibrate = "every"
    debounce: CueDebounce = field(default_factory=CueDebounce)

    def __post_init__(self) -> None:
        check_choice("recalibrate", self.recalibrate, ("never", "first", "every"))
        check_range("target_buzzer_rate", self.target_buzzer_rate, 1e-6, 0.999,
                    "fraction of ticks; the same bounds calibration uses")
        if len(self.calibrate_quantiles) != len(self.led_thresholds):
            raise ConfigError(
                "calibrate_quantiles",
                f"needs one quantile per LED ({len(self.led_thresholds)}), "
                f"got {len(self.calibrate_quantiles)}",
            )
        for i, q in enumerate(self.calibrate_quantiles):
            check_range(f"calibrate_quantiles[{i}]", q, 0.0, 1.0, "a quantile")
        check_increasing("calibrate_quantiles", self.calibrate_quantiles)
        check_range("calibrate_buzzer_quantile", self.calibrate_buzzer_quantile,
                    self.calibrate_quantiles[-1], 1.0,
                    "a quantile, at least the last of calibrate_quantiles")
        self.initial_thresholds()  # its errors name led_thresholds[i] or buzzer_threshold
        why = ("m²/s², a sum of three velocity variances; commands of a few m/s never "
               "reach it, so the cue could never fire")
        for i, t in enumerate(self.led_thresholds):
            check_range(f"led_thresholds[{i}]", t, None, MAX_UNCERTAINTY, why)
        check_range("buzzer_threshold", self.buzzer_threshold, None, MAX_UNCERTAINTY, why)

    def initial_thresholds(self) -> CueThresholds:
        return CueThresholds(self.led_thresholds, self.buzzer_threshold)


@dataclass(frozen=True)
class SessionConfig:
    """``[session]``: the SITL episode plan (docs/design.md §9)."""

    demos: int = 10
    rollouts: int = 6
    intervention_episodes: int = 4
    starts_seed: int = 7
    final_rollouts: bool = True
    moving_pad: bool = False
    moving_interventions: int = 3
    moving_speed_mps: float = 0.25
    live_status: bool = True
    baselines: tuple[str, ...] = ()  # also fly these after the static session (pid, lqr, mrac)

    def __post_init__(self) -> None:
        check_range("starts_seed", self.starts_seed, 0, None, "seeds are non-negative")
        unknown = sorted(set(self.baselines) - {"pid", "lqr", "mrac"})
        if unknown:
            raise ConfigError("baselines", f"got {unknown}; allowed: pid, lqr, mrac",
                              value=list(self.baselines))
        lo = {"demos": 1}
        for key, most in STARTS_AVAILABLE.items():
            check_range(key, getattr(self, key), lo.get(key, 0), most,
                        f"the session has {most} distinct start poses for these")
        check_positive("moving_speed_mps", self.moving_speed_mps)
        check_range("moving_speed_mps", self.moving_speed_mps, None, 5.0,
                    "m/s; a towed pad the vehicle can follow (the paper's is 0.25 m/s)")


@dataclass(frozen=True)
class AppConfig:
    """Everything the daemon is configured with."""

    run: RunConfig = field(default_factory=RunConfig)
    link_type: str = "sim"
    link: Any = None
    features: FeatureSpec = field(default_factory=FeatureSpec)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    cue_levels: CueLevelsConfig = field(default_factory=CueLevelsConfig)
    cues: CueConfig = field(default_factory=CueConfig)
    gamepad: GamepadConfig = field(default_factory=lambda: GamepadConfig(type="sim_pilot"))
    arbiter: ArbiterConfig = field(default_factory=ArbiterConfig)
    envelope: EnvelopeConfig = field(default_factory=EnvelopeConfig)
    telemetry: TelemetryConfig = field(default_factory=TelemetryConfig)
    journal: JournalConfig = field(default_factory=JournalConfig)
    pilot: PilotConfig = field(default_factory=PilotConfig)
    session: SessionConfig = field(default_factory=SessionConfig)
    truth: TruthConfig = field(default_factory=TruthConfig)  # the pad camera beside a real link
    view: ViewConfig = field(default_factory=ViewConfig)  # the ground-station web page
    fly: FieldConfig = field(default_factory=FieldConfig)  # `aerolearn fly`: the field mode
    source: str = ""

    def link_classes(self) -> tuple[Any, Any]:
        cfg_cls, link_cls = LINKS[self.link_type]
        return load_backend(cfg_cls), load_backend(link_cls)


_PLAIN = {f.name for f in fields(AppConfig)} - {"link_type", "link", "source"}


def settings_from_mapping(data: dict[str, Any], source: str = "") -> AppConfig:
    """Build :class:`AppConfig` from a parsed TOML document."""
    unknown = sorted(set(data) - _PLAIN - {"link"})
    if unknown:
        allowed = ", ".join(sorted(_PLAIN | {"link"}))
        raise ConfigError(unknown[0], f"unknown table; allowed: {allowed}", source=source)
    hints = {f.name: f for f in fields(AppConfig)}
    kwargs: dict[str, Any] = {"source": source}
    for name in _PLAIN:
        if name in data:
            cls = _section_class(hints[name])
            kwargs[name] = from_mapping(cls, data[name], prefix=name, source=source)
    raw_link = data.get("link", {"type": "sim"})
    if not isinstance(raw_link, dict):
        raise ConfigError("link", f"must be a table, got {raw_link!r}", source=source)
    link_table = dict(raw_link)
    link_type = link_table.pop("type", "sim")
    if not isinstance(link_type, str) or link_type not in LINKS:
        raise ConfigError(
            "link.type",
            f"got {link_type!r}; allowed: {', '.join(map(repr, LINKS))}",
            source=source,
        )
    cfg_cls = load_backend(LINKS[link_type][0])
    kwargs["link_type"] = link_type
    kwargs["link"] = from_mapping(cfg_cls, link_table, prefix="link", source=source)
    app = AppConfig(**kwargs)
    check_uncertainty_used(app.policy, source)
    # The arbiter maps sticks with the gamepad's own shape: one source of truth.
    return replace(app, arbiter=replace(app.arbiter, shape=app.gamepad.shape))


def check_uncertainty_used(policy: PolicyConfig, source: str = "") -> None:
    """The daemon's cues (and the pilot's interventions) are driven by MC-dropout
    uncertainty: without dropout it is identically 0 and no cue could ever fire. A deep
    ensemble (``uncertainty = "ensemble"``) has its spread without dropout."""
    if policy.uncertainty != "mc_dropout":
        return
    why = "MC-dropout drives the cues; without dropout the uncertainty is always 0"
    try:
        check_range("dropout_p", policy.dropout_p, 0.01, 0.95, why)
        check_range("dropout_layers", policy.dropout_layers, 1, len(policy.hidden), why)
    except ConfigError as exc:
        raise exc.with_prefix("policy", source) from None


def _section_class(f: Any) -> Any:
    factory = f.default_factory
    return type(factory())


def load_settings(path: str | Path, *, key: str = "<file>") -> AppConfig:
    """Read and check a daemon configuration file (relative paths: cwd, then repo root).

    ``key`` names where the path came from in errors about the file itself (``--config``)."""
    p = resolve_config_path(path, ROOT)
    return settings_from_mapping(load_toml(p, key=key, source=str(path)), source=str(path))
