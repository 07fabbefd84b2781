"""Finished episodes on disk: Parquet files plus metadata, LeRobot-style, pyarrow-readable.

Layout under the data directory::

    data/episode_{index:06d}.parquet   one file per episode (rows = ticks)
    meta/info.json                     features (dtype, shape, names, units), fps, counts
    meta/episodes.jsonl                one line per episode (kind, length, outcome, ...)

Columns follow LeRobot's names (``observation.state``, ``action``, ``episode_index``,
``frame_index``, ``timestamp``, ``index``, ``next.done``) plus aerolearn's own
(``human_action``, ``policy.*``, ``cue.*``, ``source``, ``episode_kind``, ``truth.*``).
Two deliberate differences from LeRobot: ``timestamp`` is the daemon clock's absolute time
in float64 seconds (the journal, the SITL and crash recovery all work in that clock), not
float32 seconds from the episode start; ``source`` and ``episode_kind`` are the int8 enum
values, their names listed in info.json.

Every file is written to a hidden temp name, fsynced, then ``os.replace``d over its final
name and the directory fsynced: a reader sees a whole file or none, and a crash never
touches a file written earlier. Each Parquet file also carries its episodes.jsonl line in
its schema metadata, so ``meta/`` can always be rebuilt from ``data/``. Its episodes.jsonl
line also holds the sha256 of the finished file (a file cannot hold its own hash):
:func:`read_episode` given that hash refuses a file whose bytes changed since it was
written, naming it, instead of reading bit rot back as flight data. An episode with no
ticks has no file.

The read-only summary (``aerolearn dataset info``) is in :mod:`aerolearn.data.dataset_info`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import aerolearn
from aerolearn.core.errors import JournalError
from aerolearn.core.types import EpisodeKind, LandingOutcome, Source, StartPose
from aerolearn.data.buffer import ACTION_DIM, PAD_VEL_DIM, TRUTH_DIM, SampleColumns
from aerolearn.data.diskio import DiskIO, write_all
from aerolearn.data.faults import fault_point
from aerolearn.data.why import WHY_COLUMNS, WhySummary, fill_unrecorded, why_features

FORMAT_VERSION = 3  # 2: the per-tick why columns (aerolearn.data.why); 3: the pad velocity
# estimate; older files read with "not recorded" defaults
META_KEY = b"aerolearn.episode"
ACTION_NAMES = ("forward_mps", "right_mps", "down_mps", "yaw_rate_rad_s")
_VEL_UNITS = ("m/s", "m/s", "m/s", "rad/s")
_NED = ("north_m", "east_m", "down_m")

# column, Sample field (None = derived), arrow value type, width (0 scalar, -1 state)
_COLUMNS: tuple[tuple[str, str | None, pa.DataType, int], ...] = (
    ("observation.state", "state", pa.float32(), -1),
    ("action", "action", pa.float32(), ACTION_DIM),
    ("human_action", "human_action", pa.float32(), ACTION_DIM),
    ("policy.mean", "policy_mean", pa.float32(), ACTION_DIM),
    ("policy.std", "policy_std", pa.float32(), ACTION_DIM),
    ("policy.uncertainty", "uncertainty", pa.float32(), 0),
    ("policy.version", "policy_version", pa.int32(), 0),
    ("cue.leds", "cue_leds", pa.uint8(), 0),
    ("cue.buzzer", "cue_buzzer", pa.bool_(), 0),
    ("source", "source", pa.int8(), 0),
    ("episode_kind", "kind", pa.int8(), 0),
    ("episode_index", "episode_index", pa.int64(), 0),
    ("frame_index", "frame_index", pa.int64(), 0),
    ("timestamp", "t_s", pa.float64(), 0),
    ("index", None, pa.int64(), 0),
    ("next.done", None, pa.bool_(), 0),
    ("truth.vehicle_pos_ned_m", "truth_vehicle_pos_ned_m", pa.float32(), TRUTH_DIM),
    ("truth.pad_pos_ned_m", "truth_pad_pos_ned_m", pa.float32(), TRUTH_DIM),
)
_V1_COLUMNS = tuple(c[0] for c in _COLUMNS)  # every file has these
_COLUMNS += tuple((name, f, typ, 0) for name, f, typ in WHY_COLUMNS)
PAD_VEL_COLUMN = "pad.vel_heading_est_mps"  # format 3
_COLUMNS += ((PAD_VEL_COLUMN, "pad_vel_heading_est_mps", pa.float32(), PAD_VEL_DIM),)
COLUMN_NAMES = tuple(c[0] for c in _COLUMNS)


def episode_path(root: Path, episode_index: int) -> Path:
    return Path(root) / "data" / f"episode_{episode_index:06d}.parquet"


# ---- episode metadata --------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class EpisodeMeta:
    """What is known when an episode begins."""

    start_pose: StartPose | None = None
    pad_summary: str = ""  # e.g. "static" or "moving 0.25 m/s"
    policy_version: int = -1
    note: str = ""
    wall_start_unix_s: float = math.nan  # wall clock (time.time()) when it began


@dataclass(frozen=True, slots=True)
class EpisodeRecord:
    """One line of meta/episodes.jsonl (also stored inside the episode's Parquet file)."""

    episode_index: int
    kind: EpisodeKind
    length: int
    source_counts: tuple[int, int, int, int]  # indexed by Source value
    t_start_s: float
    t_end_s: float
    dataset_from_index: int  # global ``index`` of the first frame
    meta: EpisodeMeta
    outcome: LandingOutcome | None
    interrupted: bool  # recovered from a journal: the episode did not end normally
    sha256: str = ""  # of the finished Parquet file ("" inside the file itself)
    why: WhySummary | None = None  # None: written before format 2

    def to_json(self) -> dict[str, Any]:
        return {
            "episode_index": self.episode_index,
            "kind": self.kind.name,
            "length": self.length,
            "sources": {s.name: self.source_counts[s] for s in Source},
            "t_start_s": _num(self.t_start_s),
            "t_end_s": _num(self.t_end_s),
            "dataset_from_index": self.dataset_from_index,
            "dataset_to_index": self.dataset_from_index + self.length,
            "interrupted": self.interrupted,
            **meta_to_json(self.meta),
            "outcome": outcome_to_json(self.outcome),
            "sha256": self.sha256 or None,
            "why": None if self.why is None else self.why.to_json(),
        }

    @staticmethod
    def from_json(d: Mapping[str, Any]) -> EpisodeRecord:
        """Parse a line; raises (KeyError, TypeError, ValueError) if it is malformed."""
        counts = tuple(int(d["sources"][s.name]) for s in Source)
        return EpisodeRecord(
            int(d["episode_index"]), EpisodeKind[d["kind"]], int(d["length"]),
            (counts[0], counts[1], counts[2], counts[3]),
            _float(d["t_start_s"]), _float(d["t_end_s"]), int(d["dataset_from_index"]),
            meta_from_json(d), outcome_from_json(d["outcome"]), bool(d["interrupted"]),
            str(d.get("sha256") or ""), WhySummary.from_json(d.get("why")),
        )


def meta_to_json(m: EpisodeMeta) -> dict[str, Any]:
    pose = None if m.start_pose is None else _dc_json(m.start_pose)
    return {"start_pose": pose, "pad": m.pad_summary, "policy_version": m.policy_version,
            "note": m.note, "wall_start_unix_s": _num(m.wall_start_unix_s)}


def meta_from_json(d: Mapping[str, Any]) -> EpisodeMeta:
    pose = d["start_pose"]
    return EpisodeMeta(None if pose is None else _dc_from(StartPose, pose), str(d["pad"]),
                       int(d["policy_version"]), str(d["note"]),
                       _float(d.get("wall_start_unix_s")))


def outcome_to_json(o: LandingOutcome | None) -> dict[str, Any] | None:
    return None if o is None else _dc_json(o)


def outcome_from_json(d: Mapping[str, Any] | None) -> LandingOutcome | None:
    return None if d is None else _dc_from(LandingOutcome, d)


def build_record(columns: SampleColumns, episode_index: int, kind: EpisodeKind,
                 meta: EpisodeMeta, outcome: LandingOutcome | None, *, interrupted: bool,
                 dataset_from_index: int) -> EpisodeRecord:
    """The summary line for an episode's samples."""
    counts = np.bincount(columns.source.astype(np.int64), minlength=len(Source))
    n = len(columns)
    t0 = float(columns.t_s[0]) if n else math.nan
    t1 = float(columns.t_s[-1]) if n else math.nan
    c = tuple(int(x) for x in counts[: len(Source)])
    return EpisodeRecord(episode_index, kind, n, (c[0], c[1], c[2], c[3]), t0, t1,
                         dataset_from_index, meta, outcome, interrupted,
                         why=WhySummary.of(columns))


def _num(x: float) -> float | None:
    return x if math.isfinite(x) else None  # strict JSON has no NaN


def _float(x: Any) -> float:
    return math.nan if x is None else float(x)


def _dc_json(obj: Any) -> dict[str, Any]:
    return {k: (_num(v) if isinstance(v, float) else v) for k, v in dataclasses.asdict(obj).items()}


def _dc_from(cls: type, d: Mapping[str, Any]) -> Any:
    hints = typing.get_type_hints(cls)
    kw = {k: (_float(v) if hints[k] is float else v) for k, v in d.items() if k in hints}
    return cls(**kw)


# ---- Parquet -----------------------------------------------------------------------------

def episode_table(columns: SampleColumns, record: EpisodeRecord) -> pa.Table:
    """The episode as an Arrow table with the dataset's column names and types."""
    n = len(columns)
    arrays = []
    for name, field, typ, width in _COLUMNS:
        if name == "index":
            data = np.arange(record.dataset_from_index, record.dataset_from_index + n)
        elif name == "next.done":
            data = np.arange(n) == n - 1
        else:
            data = getattr(columns, str(field))
        if width == 0:
            arrays.append(pa.array(data, type=typ))
        else:
            w = columns.state_dim if width == -1 else width
            flat = pa.array(np.ascontiguousarray(data).reshape(-1), type=typ)
            arrays.append(pa.FixedSizeListArray.from_arrays(flat, w))
    meta = {META_KEY: json.dumps(record.to_json()).encode()}
    return pa.Table.from_arrays(arrays, names=list(COLUMN_NAMES), metadata=meta)


def columns_from_table(table: pa.Table, where: str) -> SampleColumns:
    """Back from an Arrow table to columns; JournalError names a missing/bad column.

    A file without the why columns (format 1) reads with "not recorded" values
    (:func:`aerolearn.data.why.fill_unrecorded`); one with only some of them is refused.
    A file without the pad velocity (before format 3) reads it as NaN."""
    missing = [c for c in _V1_COLUMNS if c not in table.column_names]
    why_missing = [c for c, _f, _t in WHY_COLUMNS if c not in table.column_names]
    if missing or 0 < len(why_missing) < len(WHY_COLUMNS):
        raise JournalError(f"{where}: missing columns {missing + why_missing}")
    state_dim = table.schema.field("observation.state").type.list_size
    out = SampleColumns.empty(table.num_rows, state_dim)
    for name, field, _typ, width in _COLUMNS:
        if field is None or name in why_missing:
            continue
        if name == PAD_VEL_COLUMN and name not in table.column_names:
            out.pad_vel_heading_est_mps[...] = np.nan
            continue
        col = table.column(name).combine_chunks()
        dst = getattr(out, field)
        if width:
            values = col.flatten().to_numpy(zero_copy_only=False)
            if values.size != dst.size:
                raise JournalError(f"{where}: column {name} has the wrong width")
            dst[...] = values.reshape(dst.shape)
        else:
            dst[...] = col.to_numpy(zero_copy_only=False)
    if why_missing:
        fill_unrecorded(out)
    return out


def file_sha256(path: str | Path) -> str:
    """Hex sha256 of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def read_episode(path: str | Path, sha256: str = "") -> SampleColumns:
    """One episode file's samples (``.to_samples()`` for Sample objects).

    With ``sha256`` (from episodes.jsonl) a file whose bytes differ is refused: JournalError
    naming the file.
    """
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise JournalError(f"{path}: cannot read episode: {exc}") from None
    if sha256:
        got = hashlib.sha256(data).hexdigest()
        if got != sha256:
            raise JournalError(
                f"{path}: checksum mismatch (sha256 {got[:16]}…, episodes.jsonl records "
                f"{sha256[:16]}…): the file changed after it was written; refused")
    try:
        table = pq.read_table(pa.BufferReader(data))
    except (OSError, pa.ArrowException) as exc:
        raise JournalError(f"{path}: cannot read episode: {exc}") from None
    return columns_from_table(table, str(path))


def read_episode_record(path: str | Path) -> EpisodeRecord:
    """The episodes.jsonl line stored inside an episode file."""
    try:
        raw = (pq.read_schema(path).metadata or {})[META_KEY]
        return EpisodeRecord.from_json(json.loads(raw))
    except (OSError, pa.ArrowException, KeyError, TypeError, ValueError) as exc:
        raise JournalError(f"{path}: no readable episode metadata: {exc}") from None


def episode_files(root: str | Path) -> dict[int, Path]:
    """Episode index → Parquet file, for every complete episode file under ``root``."""
    out = {}
    for p in (Path(root) / "data").glob("episode_*.parquet"):
        stem = p.stem.removeprefix("episode_")
        if stem.isdigit():
            out[int(stem)] = p
    return dict(sorted(out.items()))


def load_dataset(root: str | Path) -> list[SampleColumns]:
    """Every episode under ``root``, in index order, ready for ``ReplayBuffer.load_episodes``;
    each checked against its episodes.jsonl hash (JournalError names a changed file)."""
    hashes = listed_hashes(root)
    return [read_episode(p, hashes.get(i, "")) for i, p in episode_files(root).items()]


def listed_hashes(root: str | Path) -> dict[int, str]:
    """Episode index → the sha256 episodes.jsonl records for its file (where it has one)."""
    listed, _ = read_episodes_jsonl(Path(root) / "meta" / "episodes.jsonl")
    return {r.episode_index: r.sha256 for r in listed if r.sha256}


def atomic_write(io: DiskIO, path: Path, data: bytes, fault: str = "") -> None:
    """Write ``path`` as a whole or not at all: temp file, fsync, replace, fsync dir.

    ``fault`` names the :func:`~aerolearn.data.faults.fault_point` between the temp file
    and the rename (tests kill the process there)."""
    tmp = path.with_name(f".{path.name}.tmp")
    fd = io.create(tmp, exclusive=False)
    try:
        write_all(io, fd, data)
        io.fsync(fd)
    finally:
        io.close(fd)
    if fault:
        fault_point(fault)
    io.replace(tmp, path)
    io.fsync_dir(path.parent)


def write_episode_file(root: Path, columns: SampleColumns, record: EpisodeRecord,
                       io: DiskIO) -> str:
    """Write one episode's Parquet file atomically; returns the file's sha256."""
    sink = pa.BufferOutputStream()
    pq.write_table(episode_table(columns, dataclasses.replace(record, sha256="")), sink)
    data = sink.getvalue().to_pybytes()
    atomic_write(io, episode_path(root, record.episode_index), data, fault="parquet-write")
    return hashlib.sha256(data).hexdigest()


# ---- meta/ -------------------------------------------------------------------------------

def read_episodes_jsonl(path: str | Path) -> tuple[list[EpisodeRecord], int]:
    """The records of episodes.jsonl and how many lines were dropped (torn or malformed)."""
    try:
        text = Path(path).read_bytes().decode("utf-8", errors="replace")
    except FileNotFoundError:
        return [], 0
    records, dropped = [], 0
    for line in text.splitlines():
        if not line.strip():
            continue
        try:
            records.append(EpisodeRecord.from_json(json.loads(line)))
        except (KeyError, TypeError, ValueError, AttributeError):
            dropped += 1
    return records, dropped


def read_unflown(root: str | Path) -> list[EpisodeRecord]:
    """Episodes that ended before their first tick, with the reason (meta/unflown.jsonl)."""
    records, _ = read_episodes_jsonl(Path(root) / "meta" / "unflown.jsonl")
    return records


def _unit(name: str) -> str:
    for suffix, unit in (("_rad_s", "rad/s"), ("_mps", "m/s"), ("_m", "m"), ("_rad", "rad"),
                         ("_s", "s")):
        if name.endswith(suffix):
            return unit
    return ""


def info_json(records: Iterable[EpisodeRecord], state_names: tuple[str, ...],
              fps: float) -> dict[str, Any]:
    """The contents of meta/info.json for these episodes."""
    recs = list(records)
    d = len(state_names)
    vel = {"dtype": "float32", "shape": [ACTION_DIM], "names": list(ACTION_NAMES),
           "units": list(_VEL_UNITS)}
    ned = {"dtype": "float32", "shape": [TRUTH_DIM], "names": list(_NED), "units": ["m"] * 3}
    scalar = {"shape": [1], "names": None}
    feats: dict[str, Any] = {
        "observation.state": {"dtype": "float32", "shape": [d], "names": list(state_names),
                              "units": [_unit(n) for n in state_names]},
        "action": vel, "human_action": vel, "policy.mean": vel, "policy.std": vel,
        "policy.uncertainty": {"dtype": "float32", **scalar, "units": "(m/s)^2",
                               "description": "sum of forward, right, down variances"},
        "policy.version": {"dtype": "int32", **scalar},
        "cue.leds": {"dtype": "uint8", **scalar, "units": "count"},
        "cue.buzzer": {"dtype": "bool", **scalar},
        "source": {"dtype": "int8", "shape": [1], "names": [s.name for s in Source]},
        "episode_kind": {"dtype": "int8", "shape": [1], "names": [k.name for k in EpisodeKind]},
        "episode_index": {"dtype": "int64", **scalar}, "frame_index": {"dtype": "int64", **scalar},
        "timestamp": {"dtype": "float64", **scalar, "units": "s"},
        "index": {"dtype": "int64", **scalar}, "next.done": {"dtype": "bool", **scalar},
        "truth.vehicle_pos_ned_m": ned, "truth.pad_pos_ned_m": ned,
        **why_features(),
        PAD_VEL_COLUMN: {"dtype": "float32", "shape": [PAD_VEL_DIM],
                         "names": ["forward_mps", "right_mps"], "units": ["m/s", "m/s"],
                         "description": "the pad's estimated world velocity in the heading "
                         "frame (camera-track filter); NaN before a fix or not recorded"},
    }
    return {
        "format": "aerolearn-episodes", "format_version": FORMAT_VERSION,
        "codebase_version": aerolearn.__version__, "fps": fps, "state_dim": d,
        "total_episodes": len(recs), "total_frames": sum(r.length for r in recs),
        "frames_by_source": {s.name: sum(r.source_counts[s] for r in recs) for s in Source},
        "episodes_by_kind": {k.name: sum(r.kind == k for r in recs) for k in EpisodeKind},
        "data_path": "data/episode_{episode_index:06d}.parquet",
        "features": feats,
    }


class DatasetWriter:
    """Writes finished episodes and keeps meta/ in step (one thread at a time)."""

    def __init__(self, root: Path, state_names: tuple[str, ...], fps: float,
                 io: DiskIO | None = None) -> None:
        self.root = Path(root)
        self.state_names = state_names
        self.fps = fps
        self.io = io or DiskIO()
        self.records: dict[int, EpisodeRecord] = {}
        # Listed in episodes.jsonl, file present but refused (changed or unreadable): the
        # line is kept, so its hash keeps refusing the file until someone removes it.
        self.refused: dict[int, EpisodeRecord] = {}
        for sub in ("data", "meta"):
            (self.root / sub).mkdir(parents=True, exist_ok=True)
        # Episodes that ended before their first tick (arm refused, start not reached):
        # no data file, but their outcome is kept in meta/unflown.jsonl.
        self.unflown = {r.episode_index: r for r in read_unflown(self.root)}

    def write_episode(self, columns: SampleColumns, record: EpisodeRecord) -> None:
        """Parquet file first (skipped on a retry once durable), then meta/; raises on I/O error.

        An episode without ticks writes no file and no episodes.jsonl line; if it has an
        outcome (why it was not flown) that goes to meta/unflown.jsonl."""
        if record.episode_index not in self.records and len(columns):
            sha = write_episode_file(self.root, columns, record, self.io)
            self.records[record.episode_index] = dataclasses.replace(record, sha256=sha)
        elif not len(columns) and record.outcome is not None:
            self.unflown[record.episode_index] = record
            lines = "".join(json.dumps(self.unflown[i].to_json()) + "\n"
                            for i in sorted(self.unflown)).encode()
            atomic_write(self.io, self.root / "meta" / "unflown.jsonl", lines)
        self.write_meta()

    def write_meta(self) -> None:
        """Rewrite episodes.jsonl (with the refused files' lines) and info.json atomically."""
        listed = {**self.refused, **self.records}
        lines = "".join(json.dumps(listed[i].to_json()) + "\n" for i in sorted(listed)).encode()
        atomic_write(self.io, self.root / "meta" / "episodes.jsonl", lines)
        recs = [self.records[i] for i in sorted(self.records)]
        info = json.dumps(info_json(recs, self.state_names, self.fps), indent=2).encode()
        atomic_write(self.io, self.root / "meta" / "info.json", info, fault="meta-write")

