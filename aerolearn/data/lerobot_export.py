"""``aerolearn dataset export --lerobot``: a LeRobotDataset v3.0 folder from a recorded dataset.

Written with pyarrow alone (no lerobot, pandas or datasets needed to write it); the layout
is the one LeRobot's own loader reads::

    meta/info.json                          codebase_version "v3.0", integer fps, features
    meta/tasks.parquet                      task text (the pandas index) → task_index
    meta/episodes/chunk-000/file-000.parquet one row per episode: length, data file, stats
    meta/stats.json                         min/max/mean/std/count/q01..q99 per feature
    data/chunk-000/file-000.parquet         the frames (a new file past ~100 MB)

Mapping (docs/design.md §6): ``action`` is the executed action; ``timestamp`` is float32
seconds from the episode start (``frame_index / fps``, LeRobot's convention; the daemon
clock's absolute time stays in ``daemon_time_s``); episodes are renumbered 0..N-1 in
source order (LeRobot indexes them by position), their source index kept as
``aerolearn/episode_index``. ``complementary_info.is_intervention`` is 1.0 where the human
flew a tick of an autonomous (or baseline) episode — a correction — and 0.0 elsewhere,
including the demonstrations, which are teleoperation rather than intervention.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from aerolearn.core.errors import AerolearnError, JournalError
from aerolearn.core.types import EpisodeKind, Source
from aerolearn.data.buffer import SampleColumns
from aerolearn.data.dataset import (
    ACTION_NAMES,
    EpisodeRecord,
    episode_files,
    read_episode,
    read_episode_record,
)

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000  # files per chunk folder
FILE_SIZE_MB = 100  # a data file is closed past this (an episode never spans two files)
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
INTERVENTION = "complementary_info.is_intervention"


@dataclass(frozen=True)
class ExportReport:
    out: Path
    episodes: int
    frames: int
    intervention_frames: int
    fps: int

    def __str__(self) -> str:
        return (f"LeRobotDataset v3.0 in {self.out}: {self.episodes} episodes, "
                f"{self.frames:,} frames at {self.fps} fps, "
                f"{self.intervention_frames:,} intervention frames")


def features(state_names: list[str]) -> dict[str, dict[str, Any]]:
    """info.json ``features``: LeRobot dtype strings, shape lists, names."""
    vec = {"dtype": "float32", "shape": [len(ACTION_NAMES)], "names": list(ACTION_NAMES)}
    one = {"shape": [1], "names": None}
    return {
        "observation.state": {"dtype": "float32", "shape": [len(state_names)],
                              "names": list(state_names)},
        "action": vec,
        "human_action": dict(vec),
        "policy.uncertainty": {"dtype": "float32", **one},
        "source": {"dtype": "int8", **one},
        INTERVENTION: {"dtype": "float32", **one},
        "next.done": {"dtype": "bool", **one},
        "daemon_time_s": {"dtype": "float64", **one},
        "timestamp": {"dtype": "float32", **one},
        "frame_index": {"dtype": "int64", **one},
        "episode_index": {"dtype": "int64", **one},
        "index": {"dtype": "int64", **one},
        "task_index": {"dtype": "int64", **one},
    }


def frame_arrays(cols: SampleColumns, kind: EpisodeKind, episode_index: int, from_index: int,
                 fps: int) -> dict[str, np.ndarray]:
    """One episode's frames as numpy arrays, keyed by feature name."""
    n = len(cols)
    human = cols.source == int(Source.HUMAN)
    corrective = kind != EpisodeKind.DEMONSTRATION
    frame = np.arange(n, dtype=np.int64)
    return {
        "observation.state": cols.state.astype(np.float32),
        "action": cols.action.astype(np.float32),
        "human_action": cols.human_action.astype(np.float32),
        "policy.uncertainty": cols.uncertainty.astype(np.float32),
        "source": cols.source.astype(np.int8),
        INTERVENTION: (human & corrective).astype(np.float32),
        "next.done": frame == n - 1,
        "daemon_time_s": cols.t_s.astype(np.float64),
        "timestamp": (frame / fps).astype(np.float32),
        "frame_index": frame,
        "episode_index": np.full(n, episode_index, dtype=np.int64),
        "index": np.arange(from_index, from_index + n, dtype=np.int64),
        "task_index": np.zeros(n, dtype=np.int64),
    }


def _arrow(values: np.ndarray) -> pa.Array:
    if values.ndim == 1:
        return pa.array(values)
    flat = pa.array(np.ascontiguousarray(values).reshape(-1))
    return pa.FixedSizeListArray.from_arrays(flat, values.shape[1])


def frames_table(arrays: dict[str, np.ndarray]) -> pa.Table:
    return pa.Table.from_arrays([_arrow(v) for v in arrays.values()], names=list(arrays))


def stats_of(values: np.ndarray, quantiles: bool = True) -> dict[str, list[float]]:
    """LeRobot's per-feature statistics (per dimension; ``count`` is the frame count)."""
    x = values.astype(np.float64).reshape(len(values), -1)
    out: dict[str, list[float]] = {
        "min": x.min(axis=0).tolist(), "max": x.max(axis=0).tolist(),
        "mean": x.mean(axis=0).tolist(), "std": x.std(axis=0).tolist(), "count": [len(x)]}
    if quantiles:
        for q in QUANTILES:
            out[f"q{round(q * 100):02d}"] = np.quantile(x, q, axis=0).tolist()
    return out


def tasks_table(tasks: list[str]) -> pa.Table:
    """meta/tasks.parquet: pandas reads it back as a frame indexed by the task text."""
    pandas_meta = {
        "index_columns": ["__index_level_0__"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode",
                            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": None},
            {"name": None, "field_name": "__index_level_0__", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": None}],
        "attributes": {}, "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0"}
    return pa.Table.from_arrays(
        [pa.array(range(len(tasks)), pa.int64()), pa.array(tasks, pa.string())],
        names=["task_index", "__index_level_0__"],
        metadata={b"pandas": json.dumps(pandas_meta).encode()})


def _source_info(root: Path) -> tuple[list[str], int]:
    try:
        info = json.loads((root / "meta" / "info.json").read_text())
        names = list(info["features"]["observation.state"]["names"])
        fps_f = float(info["fps"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise AerolearnError(f"{root}: meta/info.json unreadable ({exc}); "
                             "cannot tell the state names and fps") from None
    fps = round(fps_f)
    if fps < 1 or abs(fps - fps_f) > 1e-9:
        raise AerolearnError(f"{root}: fps {fps_f:g} is not a whole number; LeRobot needs one")
    return names, fps


def _episode_rows(records: list[EpisodeRecord], lengths: list[int],
                  stats: list[dict[str, Any]], files: list[tuple[int, int]],
                  task: str) -> pa.Table:
    rows: dict[str, list[Any]] = {
        "episode_index": [], "tasks": [], "length": [], "data/chunk_index": [],
        "data/file_index": [], "dataset_from_index": [], "dataset_to_index": [],
        "aerolearn/episode_index": [], "aerolearn/kind": [], "aerolearn/landed": []}
    start = 0
    for i, (rec, n, (chunk, file)) in enumerate(zip(records, lengths, files, strict=True)):
        rows["episode_index"].append(i)
        rows["tasks"].append([task])
        rows["length"].append(n)
        rows["data/chunk_index"].append(chunk)
        rows["data/file_index"].append(file)
        rows["dataset_from_index"].append(start)
        rows["dataset_to_index"].append(start + n)
        rows["aerolearn/episode_index"].append(rec.episode_index)
        rows["aerolearn/kind"].append(rec.kind.name)
        rows["aerolearn/landed"].append(bool(rec.outcome and rec.outcome.landed))
        start += n
    for key in stats[0]:
        for stat in stats[0][key]:
            rows[f"stats/{key}/{stat}"] = [s[key][stat] for s in stats]
    rows["meta/episodes/chunk_index"] = [0] * len(records)
    rows["meta/episodes/file_index"] = [0] * len(records)
    return pa.table(rows)


def export_lerobot(src: Path, out: Path, task: str = "land on the pad") -> ExportReport:
    """Write ``out`` (must not exist) from the dataset folder ``src``; atomic as a folder."""
    if not (src / "data").is_dir():
        raise AerolearnError(f"{src} is not a dataset folder (no data/ inside)")
    if out.exists():
        raise AerolearnError(f"--lerobot {out} already exists; give a new folder")
    if not task.strip():
        raise AerolearnError("--task must not be empty")
    names, fps = _source_info(src)
    paths = episode_files(src)
    if not paths:
        raise AerolearnError(f"{src} holds no episodes to export")
    tmp = out.with_name(f".{out.name}.partial")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        report = _write(src, tmp, paths, names, fps, task)
        tmp.replace(out)
    except JournalError as exc:
        raise AerolearnError(str(exc)) from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return ExportReport(out, report.episodes, report.frames, report.intervention_frames, fps)


def _write(src: Path, tmp: Path, paths: dict[int, Path], names: list[str], fps: int,
           task: str) -> ExportReport:
    feats = features(names)
    records: list[EpisodeRecord] = []
    ep_stats: list[dict[str, Any]] = []
    files: list[tuple[int, int]] = []
    parts: list[dict[str, np.ndarray]] = []
    chunk = file = size = frames = interventions = 0
    writer: pq.ParquetWriter | None = None
    try:
        for path in paths.values():
            rec, cols = read_episode_record(path), read_episode(path)
            if len(cols) == 0:
                continue
            arrays = frame_arrays(cols, rec.kind, len(records), frames, fps)
            table = frames_table(arrays)
            if writer is not None and size + table.nbytes > FILE_SIZE_MB * 1024 * 1024:
                writer.close()
                writer, size = None, 0
                chunk, file = (chunk + 1, 0) if file == CHUNKS_SIZE - 1 else (chunk, file + 1)
            if writer is None:
                target = tmp / DATA_PATH.format(chunk_index=chunk, file_index=file)
                target.parent.mkdir(parents=True, exist_ok=True)
                writer = pq.ParquetWriter(target, table.schema)
            writer.write_table(table)
            size += table.nbytes
            records.append(rec)
            files.append((chunk, file))
            ep_stats.append({k: stats_of(v, quantiles=False) for k, v in arrays.items()})
            parts.append(arrays)
            frames += len(cols)
            interventions += int(arrays[INTERVENTION].sum())
    finally:
        if writer is not None:
            writer.close()
    if not records:
        raise AerolearnError(f"{src} holds only empty episodes; nothing to export")
    meta = tmp / "meta"
    (meta / "episodes/chunk-000").mkdir(parents=True, exist_ok=True)
    lengths = [len(p["index"]) for p in parts]
    pq.write_table(_episode_rows(records, lengths, ep_stats, files, task),
                   tmp / EPISODES_PATH.format(chunk_index=0, file_index=0))
    pq.write_table(tasks_table([task]), meta / "tasks.parquet")
    total = {k: stats_of(np.concatenate([p[k] for p in parts])) for k in feats}
    (meta / "stats.json").write_text(json.dumps(total, indent=2))
    info = {
        "codebase_version": CODEBASE_VERSION, "robot_type": "quadrotor",
        "total_episodes": len(records), "total_frames": frames, "total_tasks": 1,
        "chunks_size": CHUNKS_SIZE, "data_files_size_in_mb": FILE_SIZE_MB,
        "video_files_size_in_mb": 200, "fps": fps, "splits": {"train": f"0:{len(records)}"},
        "data_path": DATA_PATH, "video_path": None, "features": feats}
    (meta / "info.json").write_text(json.dumps(info, indent=2))
    return ExportReport(tmp, len(records), frames, interventions, fps)
