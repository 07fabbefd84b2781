"""Dataset tools: delete one episode, merge two datasets into a new one.

Both take the dataset's ``.lock`` (the recorder's flock), so they refuse a folder a daemon
is recording into, and both refuse a dataset with unrecovered journals (an episode that
exists only there would be silently left out). Nothing is destroyed: ``delete`` moves the
episode file to ``deleted/`` and rebuilds ``meta/`` from the remaining files; ``merge``
writes a new folder (atomically, by rename) and leaves its inputs alone.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

from aerolearn.core.errors import AerolearnError, JournalError
from aerolearn.data.dataset import (
    DatasetWriter,
    EpisodeRecord,
    build_record,
    episode_files,
    read_episode,
    read_episode_record,
)


@contextlib.contextmanager
def locked(root: Path) -> Iterator[None]:
    """Hold ``root/.lock`` like a recorder does; refuse if one already holds it."""
    fd = os.open(root / ".lock", os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise AerolearnError(f"{root} is in use by a running aerolearn daemon; "
                                 "stop it first") from None
        yield
    finally:
        os.close(fd)


def check_dataset(root: Path, what: str = "DATASET") -> tuple[tuple[str, ...], float]:
    """State names and fps of a dataset folder fit to be edited; one-line refusals."""
    if not (root / "data").is_dir():
        raise AerolearnError(f"{what} {root} is not a dataset folder (no data/ inside)")
    journals = list((root / "journal").glob("episode_*.journal"))
    if journals:
        raise AerolearnError(f"{what} {root} has {len(journals)} unrecovered journal(s); "
                             "run the daemon on it once to recover them first")
    try:
        info = json.loads((root / "meta" / "info.json").read_text())
        names = tuple(str(n) for n in info["features"]["observation.state"]["names"])
        return names, float(info["fps"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise AerolearnError(f"{what} {root}: meta/info.json unreadable ({exc})") from None


def _records(root: Path) -> dict[int, EpisodeRecord]:
    try:
        return {i: read_episode_record(p) for i, p in episode_files(root).items()}
    except JournalError as exc:
        raise AerolearnError(str(exc)) from None


def delete_episode(root: Path, episode: int) -> str:
    """Move episode ``episode`` out of ``data/`` into ``deleted/``; rebuild ``meta/``."""
    names, fps = check_dataset(root)
    with locked(root):
        files = episode_files(root)
        if episode not in files:
            have = f"{min(files)}..{max(files)}" if files else "none"
            raise AerolearnError(f"EPISODE {episode} is not in {root} (episodes: {have}; "
                                 "see `aerolearn dataset info`)")
        (root / "deleted").mkdir(exist_ok=True)
        target = root / "deleted" / files[episode].name
        os.replace(files[episode], target)
        log = root / "flightlogs" / f"episode_{episode:06d}.mcap"
        if log.is_file():  # its flight log goes with it
            os.replace(log, root / "deleted" / log.name)
        writer = DatasetWriter(root, names, fps)
        writer.records = _records(root)
        writer.write_meta()
    return (f"episode {episode} removed from {root} (file kept in {target}); "
            f"{len(writer.records)} episodes remain")


def merge_datasets(out: Path, a: Path, b: Path) -> str:
    """A new dataset ``out``: A's episodes, then B's, renumbered 0..N-1 in that order."""
    if out.exists():
        raise AerolearnError(f"OUT {out} already exists; give a new folder")
    if a.resolve() == b.resolve():
        raise AerolearnError(f"A and B are the same dataset ({a}); merging it with itself "
                             "would duplicate every episode")
    names_a, fps_a = check_dataset(a, "A")
    names_b, fps_b = check_dataset(b, "B")
    if names_a != names_b:
        raise AerolearnError(f"A and B record different states ({', '.join(names_a)} vs "
                             f"{', '.join(names_b)}); they cannot be merged")
    if fps_a != fps_b:
        raise AerolearnError(f"A is {fps_a:g} fps and B {fps_b:g} fps; they cannot be merged")
    tmp = out.with_name(f".{out.name}.partial")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        with locked(a), locked(b):
            n, frames = _copy_all(tmp, (a, b), names_a, fps_a)
        tmp.replace(out)
    except JournalError as exc:
        raise AerolearnError(str(exc)) from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return f"merged {a} + {b} into {out}: {n} episodes, {frames:,} frames"


def _copy_all(tmp: Path, sources: tuple[Path, ...], names: tuple[str, ...],
              fps: float) -> tuple[int, int]:
    writer = DatasetWriter(tmp, names, fps)
    index = frames = 0
    for src in sources:
        for old, path in episode_files(src).items():
            rec, cols = read_episode_record(path), read_episode(path)
            cols.episode_index[:] = index
            note = f"merged from {src.name} episode {old}"
            meta = replace(rec.meta, note=f"{rec.meta.note}; {note}" if rec.meta.note else note)
            new = build_record(cols, index, rec.kind, meta, rec.outcome,
                               interrupted=rec.interrupted, dataset_from_index=frames)
            writer.write_episode(cols, new)
            index += 1
            frames += len(cols)
    return index, frames
