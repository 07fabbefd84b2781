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
    check_positive,
    check_range,
    from_mapping,
    load_backend,
    load_toml,
)
from aerolearn.core.errors import ConfigError
from aerolearn.cues import CueConfig
from aerolearn.cues.levels import CueDebounce, CueThresholds
from aerolearn.daemon.arbiter import ArbiterConfig
from aerolearn.daemon.envelope import EnvelopeConfig
from aerolearn.daemon.telemetry import TelemetryConfig
from aerolearn.data.journal import JournalConfig
from aerolearn.gamepads import GamepadConfig
from aerolearn.learning.features import FeatureSpec
from aerolearn.learning.policy import PolicyConfig
from aerolearn.learning.trainer import TrainerConfig
from sitl.pilot import PilotConfig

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

    def __post_init__(self) -> None:
        check_range("tick_hz", self.tick_hz, 5.0, 500.0)
        check_range("realtime_priority", self.realtime_priority, 0, 99)
        check_cpus("cpus", self.cpus)
        check_positive("inference_deadline_s", self.inference_deadline_s)
        check_positive("episode_setup_timeout_s", self.episode_setup_timeout_s)
        check_positive("max_episode_wall_s", self.max_episode_wall_s)
        check_range("torch_threads", self.torch_threads, 1, 64)
        check_positive("pad_size_m", self.pad_size_m)
        check_positive("base_square_m", self.base_square_m)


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
        check_range("target_buzzer_rate", self.target_buzzer_rate, 0.0, 1.0)
        check_range("calibrate_buzzer_quantile", self.calibrate_buzzer_quantile, 0.0, 1.0)
        if len(self.calibrate_quantiles) != len(self.led_thresholds):
            raise ConfigError(
                "calibrate_quantiles",
                f"needs one quantile per LED ({len(self.led_thresholds)}), "
                f"got {len(self.calibrate_quantiles)}",
            )
        try:
            self.initial_thresholds()
        except ConfigError as exc:
            raise ConfigError("led_thresholds", exc.detail) from None

    def initial_thresholds(self) -> CueThresholds:
        return CueThresholds(self.led_thresholds, self.buzzer_threshold)


@dataclass(frozen=True)
class SessionConfig:
    """``[session]``: the SITL episode plan (DESIGN.md §9)."""

    demos: int = 10
    rollouts: int = 6
    intervention_episodes: int = 4
    starts_seed: int = 7
    final_rollouts: bool = True
    moving_pad: bool = False
    moving_interventions: int = 3
    moving_speed_mps: float = 0.25
    live_status: bool = True

    def __post_init__(self) -> None:
        check_range("demos", self.demos, 1, 1000)
        check_range("rollouts", self.rollouts, 0, 1000)
        check_range("intervention_episodes", self.intervention_episodes, 0, 1000)
        check_range("moving_interventions", self.moving_interventions, 0, 1000)
        check_positive("moving_speed_mps", self.moving_speed_mps)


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
    link_table = dict(data.get("link", {"type": "sim"}))
    link_type = link_table.pop("type", "sim")
    if link_type not in LINKS:
        raise ConfigError(
            "link.type",
            f"got {link_type!r}; allowed: {', '.join(map(repr, LINKS))}",
            source=source,
        )
    cfg_cls = load_backend(LINKS[link_type][0])
    kwargs["link_type"] = link_type
    kwargs["link"] = from_mapping(cfg_cls, link_table, prefix="link", source=source)
    app = AppConfig(**kwargs)
    # The arbiter maps sticks with the gamepad's own shape: one source of truth.
    return replace(app, arbiter=replace(app.arbiter, shape=app.gamepad.shape))


def _section_class(f: Any) -> Any:
    factory = f.default_factory
    return type(factory())


def load_settings(path: str | Path) -> AppConfig:
    """Read and check a daemon configuration file (relative paths: cwd, then repo root)."""
    p = Path(path)
    if not p.exists() and not p.is_absolute() and (ROOT / p).exists():
        p = ROOT / p
    return settings_from_mapping(load_toml(p), source=str(path))
