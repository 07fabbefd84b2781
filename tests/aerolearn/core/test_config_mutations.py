"""Config mutation tables over the shipped configurations (issue 11 items 4 and 6).

Every numeric key of every table a shipped config can hold — including the ones it leaves
at their defaults — is set to an absurd value in turn; each must be refused at load with a
ConfigError naming exactly that key. A second table sets keys to values that are in range
for the type but wrong for the session (zeros, counts it cannot fly).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
import typing
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from aerolearn.core.config import load_backend
from aerolearn.core.errors import ConfigError
from aerolearn.daemon.settings import LINKS, AppConfig, settings_from_mapping

pytestmark = pytest.mark.faults  # the fault-injection suite (tests/faults/README.md)

ROOT = Path(__file__).resolve().parents[3]
SHIPPED = sorted(p.name for p in (ROOT / "configs").glob("*.toml") if p.name != "vehicle.toml")
SEEDS = {"run.seed", "policy.seed", "trainer.seed", "session.starts_seed"}
"""Any non-negative integer is a valid seed."""
NO_LIMIT = {f"link.reef.{axis}.{lim}" for axis in ("u", "v", "w", "altitude", "yaw")
            for lim in ("out_limit", "i_limit")}
"""PID clamps whose default is no clamp (inf): a huge value means the same."""
HUGE_IS_VALID = SEEDS | NO_LIMIT


def _document(name: str) -> dict[str, Any]:
    return tomllib.loads((ROOT / "configs" / name).read_text())


def _sections(doc: dict[str, Any]) -> Iterator[tuple[str, type]]:
    for f in dataclasses.fields(AppConfig):
        if f.name not in ("link_type", "link", "source"):
            yield f.name, type(f.default_factory())  # type: ignore[misc]
    link_type = doc.get("link", {}).get("type", "sim")
    yield "link", load_backend(LINKS[link_type][0])


def _numeric_leaves(cls: type, prefix: str) -> Iterator[tuple[str, type]]:
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        tp, key = hints[f.name], f"{prefix}.{f.name}"
        if dataclasses.is_dataclass(tp):
            yield from _numeric_leaves(tp, key)  # type: ignore[arg-type]
        elif tp in (int, float):
            yield key, tp


def _as_table(obj: Any) -> dict[str, Any]:
    """A dataclass instance as the TOML table that builds it (non-finite defaults left out)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            out[f.name] = _as_table(v)
        elif isinstance(v, float) and not math.isfinite(v):
            continue
        elif isinstance(v, tuple):
            out[f.name] = [list(x) if isinstance(x, tuple) else x for x in v]
        elif v is not None:
            out[f.name] = v
    return out


def _set(doc: dict[str, Any], key: str, value: Any) -> dict[str, Any]:
    """``doc`` with ``key`` set; a table the document leaves out is written with its
    defaults first (a table with required keys, like a PID's kp, is then complete)."""
    out = copy.deepcopy(doc)
    table = out
    *path, leaf = key.split(".")
    link_type = doc.get("link", {}).get("type", "sim")
    obj: Any = load_backend(LINKS[link_type][0])() if path[0] == "link" else AppConfig()
    for i, part in enumerate(path):
        if i or part != "link":
            obj = getattr(obj, part)
        if part not in table:
            table[part] = _as_table(obj) if dataclasses.is_dataclass(obj) else {}
        table = table[part]
    table[leaf] = value
    return out


def _mutations() -> list[tuple[str, str, type]]:
    rows = []
    for name in SHIPPED:
        doc = _document(name)
        for section, cls in _sections(doc):
            rows.extend((name, key, tp) for key, tp in _numeric_leaves(cls, section))
    return rows


MUTATIONS = _mutations()


def _refused(name: str, key: str, value: Any) -> ConfigError:
    doc = _document(name)
    with pytest.raises(ConfigError) as err:
        settings_from_mapping(_set(doc, key, value), source=name)
    return err.value


def test_the_sweep_covers_every_section_of_every_shipped_config() -> None:
    assert len(SHIPPED) == 6
    keys = {k for _, k, _ in MUTATIONS}
    for table in ("run", "policy", "trainer", "cue_levels", "cues", "gamepad", "arbiter",
                  "envelope", "telemetry", "journal", "pilot", "session", "view",
                  "link.sim.sensors", "link.sim.inner_loop", "link.reef.u", "link.mocap"):
        assert any(k.startswith(table + ".") for k in keys), table
    assert len(MUTATIONS) > 400


@pytest.mark.parametrize("name", SHIPPED)
def test_every_numeric_key_set_to_1e12_is_refused_naming_it(name: str) -> None:
    accepted, misnamed = [], []
    for cfg_name, key, tp in MUTATIONS:
        if cfg_name != name or key in HUGE_IS_VALID:
            continue
        value = 10**12 if tp is int else 1e12
        try:
            settings_from_mapping(_set(_document(name), key, value), source=name)
        except ConfigError as exc:
            if exc.key != key or f"[{key}]" not in str(exc):
                misnamed.append(f"{key} -> {exc.key}")
        else:
            accepted.append(key)
    assert not accepted, f"{name}: 1e12 accepted for {accepted}"
    assert not misnamed, f"{name}: wrong key named: {misnamed}"


@pytest.mark.parametrize("name", SHIPPED)
def test_every_numeric_key_set_to_minus_1e12_is_refused_naming_it(name: str) -> None:
    accepted, misnamed = [], []
    for cfg_name, key, tp in MUTATIONS:
        if cfg_name != name:
            continue
        value = -(10**12) if tp is int else -1e12
        try:
            settings_from_mapping(_set(_document(name), key, value), source=name)
        except ConfigError as exc:
            if exc.key != key:
                misnamed.append(f"{key} -> {exc.key}")
        else:
            accepted.append(key)
    assert not accepted, f"{name}: -1e12 accepted for {accepted}"
    assert not misnamed, f"{name}: wrong key named: {misnamed}"


# Values of the right type and sign that are still wrong: (key, value, words in the message)
WRONG_FOR_THE_SESSION: list[tuple[str, Any, str]] = [
    ("trainer.val_fraction", 0.0, "validation gate"),
    ("cue_levels.calibrate_quantiles", [0.5, 2.0, 3.0], "quantile"),
    ("cue_levels.calibrate_quantiles", [0.9, 0.8, 0.95], "increasing"),
    ("cue_levels.calibrate_buzzer_quantile", 0.5, "last of calibrate_quantiles"),
    ("cue_levels.buzzer_threshold", 0.0, "allowed"),
    ("session.demos", 11, "10 distinct start poses"),
    ("session.rollouts", 30, "6 distinct start poses"),
    ("session.intervention_episodes", 5, "4 distinct start poses"),
    ("session.moving_interventions", 17, "16 distinct start poses"),
    ("session.moving_speed_mps", 30.0, "m/s"),
    ("run.data_dir", "", "empty"),
    ("run.data_dir", "   ", "empty"),
    ("arbiter.pad_stale_s", 0.0, "never flies"),
    ("envelope.slow_descent_alt_m", 7.0, "below the ceiling"),
]
SIM_ONLY: list[tuple[str, Any, str]] = [
    ("link.sim.inner_loop.rate_p", 0.0, "uncontrolled"),
    ("link.sim.inner_loop.vel_xy_p", 0.0, "uncontrolled"),
    ("link.sim.sensors.target_hz", 600.0, "physics_hz"),  # above the 500 Hz physics
    ("link.sim.vehicle_file", "", "not a regular file"),
    ("link.sim.vehicle_file", "configs", "not a regular file"),
    ("link.sim.vehicle_file", "configs/nope.toml", "not found"),
]
MC_DROPOUT_ONLY: list[tuple[str, Any, str]] = [  # an ensemble has its spread without dropout
    ("policy.dropout_p", 0.0, "MC-dropout"),
    ("policy.dropout_layers", 0, "MC-dropout"),
]
ROSFLIGHT_ONLY: list[tuple[str, Any, str]] = [
    ("link.reef.u.kp", 0.0, "uncontrolled"),
    ("link.reef.yaw.kp", 0.0, "uncontrolled"),
]


def _wrong_rows() -> list[tuple[str, str, Any, str]]:
    rows = []
    for name in SHIPPED:
        link = _document(name).get("link", {}).get("type", "sim")
        extra = SIM_ONLY if link == "sim" else ROSFLIGHT_ONLY if link == "rosflight" else []
        if _document(name).get("policy", {}).get("uncertainty", "mc_dropout") == "mc_dropout":
            extra = extra + MC_DROPOUT_ONLY
        rows.extend((name, k, v, w) for k, v, w in WRONG_FOR_THE_SESSION + extra)
    return rows


@pytest.mark.parametrize(("name", "key", "value", "words"), _wrong_rows())
def test_values_wrong_for_the_session_are_refused_at_load(name: str, key: str, value: Any,
                                                          words: str) -> None:
    exc = _refused(name, key, value)
    assert exc.key.split("[")[0] == key, (exc.key, key)
    assert f"{name}: [{exc.key}]" in str(exc) and words in str(exc), str(exc)


def test_shipped_configs_still_load() -> None:
    for name in SHIPPED:
        settings_from_mapping(_document(name), source=name)
