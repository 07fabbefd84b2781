"""Scenario suites: named sets of overrides on the SITL config, loaded from TOML and checked.

A suite file (``configs/scenarios/NAME.toml``, or any path) has one ``[suite]`` table and
one ``[scenario.NAME]`` table per scenario, flown in file order. The keys are documented in
the header of ``configs/scenarios/default.toml`` and in docs/design.md §9; in short, a
scenario holds

* ``description`` — one line for the tables;
* any key of the SITL config (``[link.sim]``: ``pad``, ``wind``, ``ground_effect_gain``,
  ``max_episode_s``, ``inner_loop`` …), merged over the experiment config's own SITL
  config, table by table; of ``sensors`` only the camera's ``target_*`` keys (the batched
  evaluator observes the vehicle's truth; the pad comes through the camera model);
* ``payload`` — ``mass_kg``, ``cg_offset_frd_m``, ``when = "settled" | "at_start"``;
* ``starts`` — the start ring around the pad: ``r_min_m``, ``r_max_m``, ``alt_min_m``,
  ``alt_max_m`` (default: the paper's demonstration ring).

Everything is checked at load: an unknown key, a bad value or an empty suite is one
:class:`ConfigError` naming the file and the dotted key (``[scenario.gusty.wind.gust_sd]``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from aerolearn.core.config import (
    check_choice,
    check_range,
    from_mapping,
    load_toml,
    resolve_config_path,
)
from aerolearn.core.errors import ConfigError
from sitl.sim import SimConfig
from sitl.world.pad import PadConfig

REPO = Path(__file__).resolve().parents[2]
SCENARIO_DIR = "configs/scenarios"
CONTROLLERS = ("demo", "rai", "pid", "lqr", "mrac")  # demo- and R.A.I.-trained policy, baselines
LABELS = {"demo": "Demo policy", "rai": "R.A.I. policy", "pid": "PID", "lqr": "LQR",
          "mrac": "MRAC"}
OWN_KEYS = ("description", "payload", "starts")
CAMERA_KEYS = ("target_hz", "target_latency_s", "target_noise_m", "target_noise_per_m",
               "target_dropout_prob")


@dataclass(frozen=True)
class Payload:
    """A payload carried in every episode of the scenario (0 kg: none)."""

    mass_kg: float = 0.0
    cg_offset_frd_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    when: str = "settled"  # settled: trimmed under it | at_start: added as the episode begins

    def __post_init__(self) -> None:
        check_range("mass_kg", self.mass_kg, -0.5, 1.0, "kg on a ~1 kg vehicle")
        for i, v in enumerate(self.cg_offset_frd_m):
            check_range(f"cg_offset_frd_m[{i}]", v, -0.1, 0.1, "m, within the frame")
        check_choice("when", self.when, ("settled", "at_start"))

    @property
    def active(self) -> bool:
        return self.mass_kg != 0.0 or any(v != 0.0 for v in self.cg_offset_frd_m)


@dataclass(frozen=True)
class StartRing:
    """Seeded starts uniform in an annulus around the pad's start (sitl.world.starts)."""

    r_min_m: float = 1.5
    r_max_m: float = 3.0
    alt_min_m: float = 1.0
    alt_max_m: float = 2.5

    def __post_init__(self) -> None:
        check_range("r_min_m", self.r_min_m, 0.0, 9.0, "m, inside the geofence")
        check_range("r_max_m", self.r_max_m, self.r_min_m, 9.0, "m, at least r_min_m")
        check_range("alt_min_m", self.alt_min_m, 0.5, 5.5, "m, below the ceiling")
        check_range("alt_max_m", self.alt_max_m, self.alt_min_m, 5.5, "m, at least alt_min_m")


@dataclass(frozen=True)
class Scenario:
    """One named condition: the SITL config it flies and its payload and starts."""

    name: str
    description: str
    sim: SimConfig
    payload: Payload = field(default_factory=Payload)
    starts: StartRing = field(default_factory=StartRing)
    overrides: Mapping[str, Any] = field(default_factory=dict)  # as written in the file

    @property
    def pad(self) -> PadConfig:
        return self.sim.pad

    def fingerprint(self, extra: Mapping[str, Any]) -> str:
        """What the results of this scenario depend on (a changed file is flown again)."""
        blob = json.dumps({"sim": dataclasses.asdict(self.sim),
                           "payload": dataclasses.asdict(self.payload),
                           "starts": dataclasses.asdict(self.starts), **extra},
                          sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class SuiteSettings:
    """``[suite]``: how each scenario is flown."""

    description: str = ""
    starts: int = 30  # M starts per scenario, controller and seed
    controllers: tuple[str, ...] = CONTROLLERS
    mc_samples: int = 200  # MC-dropout passes per cue estimate
    cue_every_ticks: int = 2  # the cue replay scores every k-th tick (50 Hz / k)

    def __post_init__(self) -> None:
        check_range("starts", self.starts, 1, 10_000, "episodes per controller and seed")
        if not self.controllers:
            raise ConfigError("controllers", "needs at least one controller")
        for i, c in enumerate(self.controllers):
            check_choice(f"controllers[{i}]", c, CONTROLLERS)
        check_range("mc_samples", self.mc_samples, 2, 5000, "MC-dropout passes")
        check_range("cue_every_ticks", self.cue_every_ticks, 1, 50, "ticks")


@dataclass(frozen=True)
class Suite:
    name: str
    path: Path
    settings: SuiteSettings
    scenarios: tuple[Scenario, ...]


def suite_path(name: str, repo: Path) -> Path:
    """``NAME`` → ``configs/scenarios/NAME.toml``; a path (with / or .toml) as given."""
    if "/" in name or name.endswith(".toml"):
        return Path(resolve_config_path(name, repo))
    return repo / SCENARIO_DIR / f"{name}.toml"


def _merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, Mapping) and isinstance(
            out.get(k), Mapping) else v
    return out


def _check_sensors(over: Mapping[str, Any], key: str, source: str) -> None:
    sensors = over.get("sensors")
    if sensors is None:
        return
    if not isinstance(sensors, Mapping):
        raise ConfigError(f"{key}.sensors", f"must be a table, got {sensors!r}", source=source)
    for k in sensors:
        if k not in CAMERA_KEYS:
            raise ConfigError(f"{key}.sensors.{k}", "not modelled by the scenario runner (it "
                              "observes the vehicle's truth); allowed: "
                              + ", ".join(CAMERA_KEYS), source=source)


def load_scenario(name: str, table: Any, base: SimConfig, source: str) -> Scenario:
    """One ``[scenario.NAME]`` table over ``base``; errors name ``scenario.NAME.key``."""
    key = f"scenario.{name}"
    if not isinstance(table, Mapping):
        raise ConfigError(key, f"must be a table, got {table!r}", source=source)
    sim_fields = {f.name for f in dataclasses.fields(SimConfig)}
    for k in table:
        if k not in sim_fields and k not in OWN_KEYS:
            raise ConfigError(f"{key}.{k}", "unknown key; allowed: " + ", ".join(
                sorted((*OWN_KEYS, *sim_fields))), source=source)
    desc = table.get("description", "")
    if not isinstance(desc, str):
        raise ConfigError(f"{key}.description", f"must be text, got {desc!r}", source=source)
    over = {k: v for k, v in table.items() if k in sim_fields}
    _check_sensors(over, key, source)
    sim = from_mapping(SimConfig, _merge(dataclasses.asdict(base), over), prefix=key,
                       source=source)
    payload = from_mapping(Payload, table.get("payload", {}), prefix=f"{key}.payload",
                           source=source)
    starts = from_mapping(StartRing, table.get("starts", {}), prefix=f"{key}.starts",
                          source=source)
    return Scenario(name, desc, sim, payload, starts, dict(table))


def load_suite(name: str, base: SimConfig, repo: Path) -> Suite:
    """The suite ``name`` (see :func:`suite_path`), every scenario checked over ``base``."""
    path = suite_path(name, repo)
    if not path.exists():
        known = sorted(p.stem for p in (repo / SCENARIO_DIR).glob("*.toml"))
        raise ConfigError("--suite", f"no suite {name!r} ({path}); known: {', '.join(known)}")
    source = str(path)
    data = load_toml(path, key="--suite", source=source)
    unknown = sorted(set(data) - {"suite", "scenario"})
    if unknown:
        raise ConfigError(unknown[0], "unknown table; a suite has [suite] and "
                          "[scenario.NAME] tables", source=source)
    settings = from_mapping(SuiteSettings, data.get("suite", {}), prefix="suite",
                            source=source)
    tables = data.get("scenario", {})
    if not isinstance(tables, Mapping) or not tables:
        raise ConfigError("scenario", "needs at least one [scenario.NAME] table",
                          source=source)
    scenarios = tuple(load_scenario(n, t, base, source) for n, t in tables.items())
    return Suite(path.stem, path, settings, scenarios)


def find_scenario(suite: Suite, name: str) -> Scenario:
    """The scenario ``name`` of ``suite``; an unknown name lists the suite's scenarios."""
    for sc in suite.scenarios:
        if sc.name == name:
            return sc
    raise ConfigError("--scenario", f"no scenario {name!r} in suite {suite.name} ({suite.path});"
                      f" known: {', '.join(sc.name for sc in suite.scenarios)}")
