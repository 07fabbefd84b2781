"""Per-episode flight logs as MCAP files that Foxglove (or any MCAP reader) opens.

One file per finished episode, ``flightlogs/episode_{index:06d}.mcap`` beside ``data/``,
written from the episode's recorded columns (never from the tick: the recorder calls
:func:`write_flight_log` on the dataset-file thread, after the Parquet file is durable).
Every channel has one message per recorded tick, at the tick's daemon-clock time
(``log_time`` = ``t_s`` in ns, the same clock as the dataset's ``timestamp``).

Messages are JSON; the geometry channels use Foxglove's well-known schema names, so its
3D panel draws them; the rest are plain JSON-schema channels for its plot panels:

    /tf              foxglove.FrameTransform  world (ENU, Foxglove's z-up) → ned (fixed)
    /pad/observed    foxglove.PoseInFrame     pad in the ``heading`` frame: the policy input
    /vehicle/pose    foxglove.PoseInFrame     truth vehicle position in ``ned`` (SITL only)
    /pad/pose        foxglove.PoseInFrame     truth pad position in ``ned`` (SITL only)
    /command, /policy, /authority, /cue, /altitude, /state,
    /why, /gamepad                                       aerolearn.* (see _PLAIN)

The vehicle pose is turned by its yaw where the state carries it (``yaw_encoding`` raw or
sincos), else left unrotated (the dataset records no attitude). A truth channel is left
out of an episode that has no finite truth (a real flight); NaN values elsewhere are JSON
``null``. A new Sample column joins a log by naming it in one row of :data:`_PLAIN` (its
JSON schema follows from the column's dtype and width).
"""

from __future__ import annotations

import io
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import Writer

import aerolearn
from aerolearn.core.errors import AerolearnError, JournalError
from aerolearn.core.types import EpisodeKind, Source
from aerolearn.data.buffer import SampleColumns
from aerolearn.data.dataset import (
    ACTION_NAMES,
    EpisodeRecord,
    atomic_write,
    episode_files,
    listed_hashes,
    read_episode,
    read_episode_record,
)
from aerolearn.data.dataset_tools import check_dataset
from aerolearn.data.diskio import DiskIO

FOLDER = "flightlogs"
_NED = ("north_m", "east_m", "down_m")
_ENUMS: dict[str, type[Source] | type[EpisodeKind]] = {"source": Source, "kind": EpisodeKind}
# ENU → NED: a half turn about (1, 1, 0)/√2 (x north = ENU y, y east = ENU x, z down = -z)
_ENU_TO_NED = {"x": math.sqrt(0.5), "y": math.sqrt(0.5), "z": 0.0, "w": 0.0}
_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}

_PLAIN: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    # topic, schema name, SampleColumns fields (or "state:<name>" for one state entry)
    ("/command", "aerolearn.Command", ("action", "human_action")),
    ("/policy", "aerolearn.Policy", ("policy_mean", "policy_std", "uncertainty",
                                     "policy_version")),
    ("/authority", "aerolearn.Authority", ("source", "kind")),
    ("/cue", "aerolearn.Cue", ("cue_leds", "cue_buzzer")),
    ("/altitude", "aerolearn.Altitude", ("state:altitude_m",)),
    ("/state", "aerolearn.State", ("state",)),
    ("/why", "aerolearn.Why", ("hold_reason", "envelope_clamp_mask", "deadline_missed",
                               "telemetry_age_s", "pad_obs_age_s", "authority")),
    ("/gamepad", "aerolearn.Gamepad", ("gamepad_connected", "gamepad_trigger",
                                       "gamepad_age_s")),
)


def flight_log_path(root: Path, episode_index: int) -> Path:
    return Path(root) / FOLDER / f"episode_{episode_index:06d}.mcap"


# ---- JSON schemas ------------------------------------------------------------------------

_NUM = {"type": "number"}
_VEC3 = {"type": "object", "properties": {k: _NUM for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: _NUM for k in "xyzw"}}
_TIME = {"type": "object", "properties": {"sec": {"type": "integer"},
                                          "nsec": {"type": "integer"}}}
FOXGLOVE_SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.FrameTransform": {"type": "object", "properties": {
        "timestamp": _TIME, "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"}, "translation": _VEC3, "rotation": _QUAT}},
    "foxglove.PoseInFrame": {"type": "object", "properties": {
        "timestamp": _TIME, "frame_id": {"type": "string"},
        "pose": {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}}},
}


def _names_for(field: str, width: int, state_names: Sequence[str]) -> tuple[str, ...]:
    if field == "state":
        return tuple(state_names)
    if width == len(ACTION_NAMES):
        return ACTION_NAMES
    if width == len(_NED):
        return _NED
    return tuple(f"{i}" for i in range(width))


def _value_schema(field: str, col: np.ndarray, state_names: Sequence[str]) -> dict[str, Any]:
    if field in _ENUMS:
        return {"type": "string", "enum": [e.name for e in _ENUMS[field]]}
    if col.ndim == 2:
        names = _names_for(field, col.shape[1], state_names)
        item = _value_schema(field, col[:, 0], state_names)
        return {"type": "object", "properties": {n: item for n in names}}
    if col.dtype == np.bool_:
        return {"type": "boolean"}
    if np.issubdtype(col.dtype, np.integer):
        return {"type": "integer"}
    return {"type": ["number", "null"]}


# ---- per-tick values ---------------------------------------------------------------------

@dataclass(frozen=True)
class _Field:
    key: str  # JSON key
    schema: dict[str, Any]
    values: list[Any]  # one JSON value per tick


def _clean(v: Any) -> Any:
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _field(spec: str, cols: SampleColumns, state_names: Sequence[str]) -> _Field:
    """One channel field: its key, schema and per-tick JSON values."""
    if spec.startswith("state:"):
        name = spec.removeprefix("state:")
        col = cols.state[:, list(state_names).index(name)]
        return _Field(name, _value_schema(name, col, state_names), [_clean(v) for v in
                                                                    col.tolist()])
    col = getattr(cols, spec)
    schema = _value_schema(spec, col, state_names)
    if spec in _ENUMS:
        enum = _ENUMS[spec]
        return _Field(spec, schema, [enum(v).name for v in col.tolist()])
    if col.ndim == 2:
        names = _names_for(spec, col.shape[1], state_names)
        rows = [{n: _clean(v) for n, v in zip(names, row, strict=True)} for row in col.tolist()]
        return _Field(spec, schema, rows)
    return _Field(spec, schema, [_clean(v) for v in col.tolist()])


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _xyz(v: Sequence[float]) -> dict[str, float]:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _yaw_quat(yaw_rad: float) -> dict[str, float]:
    """Rotation about z (down in ``ned``) by ``yaw_rad``."""
    if not math.isfinite(yaw_rad):
        return dict(_IDENTITY)
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw_rad / 2), "w": math.cos(yaw_rad / 2)}


def _yaw(cols: SampleColumns, state_names: Sequence[str]) -> np.ndarray:
    """Vehicle yaw where the state carries it (raw or sin/cos), else NaN."""
    names = list(state_names)
    if "yaw_rad" in names:
        return np.asarray(cols.state[:, names.index("yaw_rad")], dtype=np.float64)
    if "yaw_sin" in names and "yaw_cos" in names:
        yaw = np.arctan2(cols.state[:, names.index("yaw_sin")],
                         cols.state[:, names.index("yaw_cos")])
        return np.asarray(yaw, dtype=np.float64)
    return np.full(len(cols), np.nan)


# ---- the file ----------------------------------------------------------------------------

Message = Callable[[int, int], dict[str, Any]]  # (row, log time ns) → JSON message


def _pose(frame: str, positions: np.ndarray, yaw_rad: np.ndarray) -> Message:
    """PoseInFrame messages: row i's position (N, 3) in ``frame``, turned by its yaw."""
    def build(i: int, ns: int) -> dict[str, Any]:
        return {"timestamp": _stamp(ns), "frame_id": frame,
                "pose": {"position": _xyz(positions[i]),
                         "orientation": _yaw_quat(float(yaw_rad[i]))}}
    return build


def _world_to_ned(i: int, ns: int) -> dict[str, Any]:
    return {"timestamp": _stamp(ns), "parent_frame_id": "world", "child_frame_id": "ned",
            "translation": _xyz((0.0, 0.0, 0.0)), "rotation": _ENU_TO_NED}


def _state_col(cols: SampleColumns, names: Sequence[str], name: str, fallback: int | None
               ) -> np.ndarray:
    if name in names:
        return cols.state[:, list(names).index(name)]
    return cols.state[:, fallback] if fallback is not None else np.full(len(cols), np.nan)


def _geometry(cols: SampleColumns, state_names: Sequence[str]
              ) -> list[tuple[str, str, Message]]:
    """The Foxglove channels of this episode: (topic, schema name, message builder)."""
    observed = np.stack([_state_col(cols, state_names, "pad_x_forward_m", 0),
                         _state_col(cols, state_names, "pad_y_right_m", 1),
                         _state_col(cols, state_names, "altitude_m", None)], axis=1)
    no_yaw = np.full(len(cols), np.nan)
    out: list[tuple[str, str, Message]] = [
        ("/tf", "foxglove.FrameTransform", _world_to_ned),
        ("/pad/observed", "foxglove.PoseInFrame", _pose("heading", observed, no_yaw)),
    ]
    for topic, col, yaw in (("/vehicle/pose", cols.truth_vehicle_pos_ned_m,
                             _yaw(cols, state_names)),
                            ("/pad/pose", cols.truth_pad_pos_ned_m, no_yaw)):
        if np.isfinite(col).all(axis=1).any():
            out.append((topic, "foxglove.PoseInFrame", _pose("ned", col, yaw)))
    return out


def _plain(fields: Sequence[_Field]) -> Message:
    def build(i: int, ns: int) -> dict[str, Any]:
        return {f.key: f.values[i] for f in fields}
    return build


def _json(obj: Any) -> bytes:
    """Strict JSON (no NaN: Foxglove's parser refuses it) → NaN positions become null."""
    try:
        return json.dumps(obj, allow_nan=False, separators=(",", ":")).encode()
    except ValueError:
        return json.dumps(_nulls(obj), allow_nan=False, separators=(",", ":")).encode()


def _nulls(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _nulls(v) for k, v in obj.items()}
    return _clean(obj)


def flight_log_bytes(cols: SampleColumns, record: EpisodeRecord,
                     state_names: Sequence[str]) -> bytes:
    """The MCAP file of one episode (see the module docstring)."""
    buf = io.BytesIO()
    w = Writer(buf)
    w.start(profile="", library=f"aerolearn {aerolearn.__version__}")
    meta = {k: json.dumps(v) for k, v in record.to_json().items()}
    w.add_metadata("aerolearn.episode", meta)
    channels: list[tuple[int, Message]] = []
    for topic, schema, build in _geometry(cols, state_names):
        sid = w.register_schema(schema, "jsonschema", json.dumps(FOXGLOVE_SCHEMAS[schema]).encode())
        channels.append((w.register_channel(topic, "json", sid), build))
    for topic, schema, specs in _PLAIN:
        if any(s.startswith("state:") and s[6:] not in state_names for s in specs):
            continue
        fields = [_field(s, cols, state_names) for s in specs]
        body = {"type": "object", "properties": {f.key: f.schema for f in fields}}
        sid = w.register_schema(schema, "jsonschema", json.dumps(body).encode())
        channels.append((w.register_channel(topic, "json", sid), _plain(fields)))
    times = [round(t * 1e9) for t in cols.t_s.tolist()]
    for i, ns in enumerate(times):
        time.sleep(0)  # offers the GIL to the event loop between rows (this holds it ~0.3 ms)
        for cid, build in channels:
            w.add_message(cid, log_time=ns, data=_json(build(i, ns)), publish_time=ns,
                          sequence=i)
    w.finish()  # type: ignore[no-untyped-call]
    return buf.getvalue()


def write_flight_log(root: Path, cols: SampleColumns, record: EpisodeRecord,
                     state_names: Sequence[str], io_: DiskIO | None = None) -> Path:
    """Write ``root/flightlogs/episode_XXXXXX.mcap`` atomically; returns its path."""
    path = flight_log_path(root, record.episode_index)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(io_ or DiskIO(), path, flight_log_bytes(cols, record, state_names))
    return path


def export_flight_logs(dataset: Path, out: Path) -> str:
    """``aerolearn dataset export --mcap OUT``: one MCAP file per episode of ``dataset``
    into ``out`` (created if missing; files of the same name are replaced)."""
    files = episode_files(dataset)
    if (dataset / "data").is_dir() and not files:
        raise AerolearnError(f"DATASET {dataset} has no episodes; nothing to export")
    names, _fps = check_dataset(dataset)
    if out.exists() and not out.is_dir():
        raise AerolearnError(f"--mcap {out} is not a folder")
    hashes = listed_hashes(dataset)
    out.mkdir(parents=True, exist_ok=True)
    frames = 0
    try:
        for index, path in files.items():
            cols = read_episode(path, hashes.get(index, ""))
            record = read_episode_record(path)
            target = out / flight_log_path(Path("."), index).name
            atomic_write(DiskIO(), target, flight_log_bytes(cols, record, names))
            frames += len(cols)
    except JournalError as exc:
        raise AerolearnError(str(exc)) from None
    return f"wrote {len(files)} flight logs ({frames:,} ticks) from {dataset} to {out}"
