"""The recorder: replay buffer + journal + episode dataset, and recovery on restart.

Per tick the daemon calls :meth:`Recorder.record` (buffer append and a queue put: no disk,
no lock). :meth:`Recorder.end_episode` hands a copy of the episode to the journal's writer
thread, which writes the Parquet file and deletes the journal only once that file is
durable. :meth:`Recorder.open` first recovers the directory: every Parquet episode goes
back into the buffer, every leftover journal becomes a Parquet episode (flagged
``interrupted`` unless its end record made it to disk), and numbering continues after the
highest index seen. Every file that cannot be used (a journal without a readable header,
an unreadable Parquet file, one whose sha256 differs from episodes.jsonl) is logged as a
WARNING and listed in :attr:`Recorder.recovery`; ``aerolearn dataset info`` counts them.
An episode without ticks leaves no file. One process at a time may record into a
directory (an flock on ``.lock``, released by the kernel even after kill -9).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import fcntl
import functools
import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

from aerolearn.core.errors import JournalError
from aerolearn.core.types import EpisodeKind, LandingOutcome, Sample
from aerolearn.data.buffer import ReplayBuffer, SampleColumns
from aerolearn.data.dataset import (
    DatasetWriter,
    EpisodeMeta,
    EpisodeRecord,
    build_record,
    episode_files,
    file_sha256,
    meta_from_json,
    meta_to_json,
    outcome_from_json,
    outcome_to_json,
    read_episode,
    read_episode_record,
    read_episodes_jsonl,
)
from aerolearn.data.diskio import DiskIO
from aerolearn.data.faults import register_probe
from aerolearn.data.journal import JournalConfig, JournalStatus, JournalWriter
from aerolearn.data.journal_format import read_journal

log = logging.getLogger(__name__)

__all__ = ["EpisodeMeta", "Recorder", "RecorderStatus", "RecoveryReport"]


@dataclass(frozen=True, slots=True)
class RecoveryReport:
    """What :meth:`Recorder.open` found and did."""

    episodes_loaded: int
    samples_loaded: int  # including the recovered ones
    journals_recovered: tuple[int, ...]  # episode indices rebuilt from journals
    samples_recovered: int
    journals_discarded: tuple[str, ...]  # already in data/, empty, or unreadable (set aside)
    journals_lost: tuple[str, ...]  # discarded with data in them (set aside as .corrupt)
    meta_rebuilt: bool
    errors: tuple[str, ...]  # files left untouched because they could not be read or written

    def __str__(self) -> str:
        s = (f"recovered {self.episodes_loaded} episodes, {self.samples_loaded} samples; "
             f"{len(self.journals_recovered)} journals -> {self.samples_recovered} samples")
        if self.journals_lost:
            s += f"; {len(self.journals_lost)} journals discarded: " + "; ".join(
                self.journals_lost)
        if self.errors:
            s += f"; {len(self.errors)} problems: " + "; ".join(self.errors)
        return s


@dataclass(frozen=True, slots=True)
class RecorderStatus:
    """Snapshot for the daemon's status line."""

    journal: JournalStatus
    buffer_samples: int
    human_samples: int
    episode_open: int | None

    def __str__(self) -> str:
        ep = "none" if self.episode_open is None else str(self.episode_open)
        return (f"buffer {self.buffer_samples} samples ({self.human_samples} human), "
                f"episode {ep}; {self.journal}")


class Recorder:
    """Owns the replay buffer, the journal writer thread and the dataset files."""

    def __init__(self, data_dir: str | Path, state_dim: int,
                 journal_cfg: JournalConfig | None = None, *, fps: float = 50.0,
                 state_names: tuple[str, ...] | None = None, io: DiskIO | None = None,
                 lockstep: bool = False) -> None:
        """Recover ``data_dir`` (see the module docstring) and start the writer thread.

        ``lockstep``: the clock is simulated, so the tick may wait for a lagging journal
        writer (see :mod:`aerolearn.data.journal`)."""
        names = state_names or tuple(f"state_{i}" for i in range(state_dim))
        if len(names) != state_dim:
            raise ValueError(f"{len(names)} state names for state width {state_dim}")
        self.root = Path(data_dir)
        self._cfg = journal_cfg or JournalConfig()
        self._io = io or DiskIO()
        try:
            for sub in ("data", "meta", "journal"):
                (self.root / sub).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise JournalError(f"cannot use data directory {self.root}: {exc}") from None
        self._lock_fd = _lock(self.root)
        self._dataset = DatasetWriter(self.root, names, fps, self._io)
        self._buffer = ReplayBuffer(state_dim)
        recovery = _Recovery(self.root, self._dataset, self._buffer)
        try:
            self.recovery = recovery.run()
        except BaseException:
            os.close(self._lock_fd)
            raise
        self._next_index = recovery.next_index
        self._next_global = recovery.next_global
        self._journal = JournalWriter(self.root / "journal", state_dim, self._cfg, self._io,
                                      fps=fps, lockstep=lockstep)
        self._journal.start()
        self._ep: tuple[int, EpisodeKind, EpisodeMeta] | None = None
        self._next_frame = 0
        self._closed = False
        self._lost = ""
        register_probe("recorder", self._probe)
        log.info("recorder %s: %s", self.root, self.recovery)
        for lost in self.recovery.journals_lost:
            log.warning("dataset %s: journal discarded, its episode is lost: %s", self.root, lost)
        for err in self.recovery.errors:
            log.warning("dataset %s: %s", self.root, err)

    def _probe(self) -> dict[str, int | None]:
        """For the fault-injection report: the open episode, its ticks so far, and every
        tick recorded since this recorder opened."""
        ep, frames = self._ep, self._next_frame
        return {"episode": None if ep is None else ep[0], "frames": frames,
                "recorded": len(self._buffer) - self.recovery.samples_loaded}

    @classmethod
    def open(cls, data_dir: str | Path, state_dim: int,
             journal_cfg: JournalConfig | None = None, *, fps: float = 50.0,
             state_names: tuple[str, ...] | None = None, io: DiskIO | None = None,
             lockstep: bool = False) -> Recorder:
        """Recover ``data_dir`` and start recording into it (same as the constructor)."""
        return cls(data_dir, state_dim, journal_cfg, fps=fps, state_names=state_names, io=io,
                   lockstep=lockstep)

    @property
    def buffer(self) -> ReplayBuffer:
        return self._buffer

    def episode_records(self) -> dict[int, EpisodeRecord]:
        """Episode index → episodes.jsonl record of every episode stored so far (a copy)."""
        return dict(self._dataset.records)

    @property
    def current_episode(self) -> int | None:
        return None if self._ep is None else self._ep[0]

    @property
    def next_frame_index(self) -> int:
        return self._next_frame

    def begin_episode(self, kind: EpisodeKind, meta: EpisodeMeta | None = None) -> int:
        """Start the next episode; returns its index (frames then count from 0)."""
        if self._closed:
            raise JournalError("recorder is closed")
        if self._ep is not None:
            raise ValueError(f"episode {self._ep[0]} is still open; end it first")
        meta = meta or EpisodeMeta()
        index = self._next_index
        self._next_index += 1
        self._ep = (index, EpisodeKind(kind), meta)
        self._next_frame = 0
        header = json.dumps({"kind": EpisodeKind(kind).name, **meta_to_json(meta)})
        self._journal.begin_episode(index, header.encode())
        return index

    def record(self, sample: Sample) -> None:
        """Tick path: keep ``sample`` in memory and queue it for the journal (non-blocking).

        It must belong to the open episode, with that episode's kind and the next frame
        index (:attr:`next_frame_index`); ValueError otherwise.
        """
        ep = self._ep
        if ep is None:
            raise ValueError("no episode open: call begin_episode() first")
        if (sample.episode_index, sample.frame_index, sample.kind) != (ep[0], self._next_frame,
                                                                       ep[1]):
            raise ValueError(
                f"sample (episode {sample.episode_index}, frame {sample.frame_index}, "
                f"{sample.kind!r}) does not continue episode {ep[0]} at frame "
                f"{self._next_frame} ({ep[1]!r})")
        self._buffer.append(sample)
        self._journal.append(sample)
        self._next_frame += 1

    def end_episode(self, outcome: LandingOutcome | None, *, interrupted: bool = False) -> None:
        """Close the open episode; its Parquet file is written on the writer thread.

        An episode without ticks leaves no file (its journal is deleted)."""
        if self._ep is None:
            raise ValueError("no episode open")
        index, kind, meta = self._ep
        self._ep = None
        if self._next_frame:
            cols = self._buffer.episode_arrays(index)
        else:
            cols = SampleColumns.empty(0, self._buffer.state_dim)
            level = logging.INFO if outcome is None else logging.WARNING
            log.log(level, "episode %d ended with no ticks recorded (%s): no file written",
                    index, "interrupted" if outcome is None else f"outcome {outcome}")
        record = build_record(cols, index, kind, meta, outcome, interrupted=interrupted,
                              dataset_from_index=self._next_global)
        self._next_global += len(cols)
        payload = json.dumps({"outcome": outcome_to_json(outcome)}).encode()
        write = functools.partial(self._dataset.write_episode, cols, record)
        self._journal.end_episode(index, payload, write)

    def flush(self, timeout_s: float = 5.0) -> bool:
        """Block until what was recorded so far is durable (True) or ``timeout_s`` passes.

        Blocking: for tests, tools and shutdown, not for the tick.
        """
        return self._journal.flush(timeout_s)

    def status(self) -> RecorderStatus:
        return RecorderStatus(self._journal.status(), len(self._buffer),
                              self._buffer.human_count, self.current_episode)

    def close(self) -> RecorderStatus:
        """End an open episode as interrupted, flush everything, stop the writer thread.

        Keeps retrying failed writes for ``journal_cfg.close_timeout_s``; whatever is still
        not durable then stays in the journal files for the next start. Idempotent.
        """
        if not self._closed:
            self._closed = True
            if self._ep is not None:
                self.end_episode(None, interrupted=True)
            final = self._journal.close()
            if final.pending_episodes or final.queued_samples:
                self._lost = (f"{final.queued_samples} ticks not journaled, "
                              f"{final.pending_episodes} ended episodes not written ({final})")
                log.error("recorder closed with data not on disk: %s", final)
            os.close(self._lock_fd)
        return self.status()

    @property
    def data_lost(self) -> str:
        """After :meth:`close`: what flight data never reached the disk ("" if none).

        Ticks that are in a journal file but not yet in a Parquet file are not lost (the
        next start rebuilds them); ticks in neither are."""
        return self._lost

    async def aclose(self) -> RecorderStatus:
        """:meth:`close` from the event loop (the blocking flush runs in a thread)."""
        return await asyncio.to_thread(self.close)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def _lock(root: Path) -> int:
    fd = os.open(root / ".lock", os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise JournalError(f"{root} is in use by another aerolearn recorder") from None
    return fd


class _Recovery:
    """Brings a data directory back to a consistent state and fills the buffer."""

    def __init__(self, root: Path, dataset: DatasetWriter, buffer: ReplayBuffer) -> None:
        self.root, self.dataset, self.buffer = root, dataset, buffer
        self.state_dim = buffer.state_dim
        self.parts: list[SampleColumns] = []
        self.seen: set[int] = set()
        self.seen_files: set[int] = set()
        self.recovered: list[int] = []
        self.samples_recovered = 0
        self.discarded: list[str] = []
        self.lost: list[str] = []
        self.errors: list[str] = []
        self.next_index = 0  # first free episode index (after run())
        self.next_global = 0  # first free global frame ``index``

    def run(self) -> RecoveryReport:
        self._check_info()
        for sub in ("data", "meta"):
            for tmp in (self.root / sub).glob(".*.tmp"):
                tmp.unlink()  # an incomplete atomic write, never a finished file
        listed, dropped = read_episodes_jsonl(self.root / "meta" / "episodes.jsonl")
        self._load_parquet({r.episode_index: r for r in listed})
        records = self.dataset.records
        on_disk = {i: r.to_json() for i, r in {**self.dataset.refused, **records}.items()}
        stale = dropped > 0 or {r.episode_index: r.to_json() for r in listed} != on_disk
        self._recover_journals()
        if stale or self.recovered:
            try:
                self.dataset.write_meta()
            except OSError as exc:
                self.errors.append(f"meta/: {exc}")
        self.parts.sort(key=lambda c: int(c.episode_index[0]))
        for part in self.parts:
            self.buffer.load_episodes(part)
        self.next_index = max(self.seen, default=-1) + 1
        ends = [r.dataset_from_index + r.length for r in records.values()]
        self.next_global = max([len(self.buffer), *ends])
        return RecoveryReport(len(records), len(self.buffer), tuple(self.recovered),
                              self.samples_recovered, tuple(self.discarded), tuple(self.lost),
                              stale, tuple(self.errors))

    def _check_info(self) -> None:
        try:
            info = json.loads((self.root / "meta" / "info.json").read_text())
            width = int(info["state_dim"])
        except (OSError, ValueError, KeyError, TypeError):
            return  # absent or torn: rewritten from data/
        if width != self.state_dim:
            raise JournalError(f"{self.root} holds samples of state width {width}, configured "
                               f"{self.state_dim}; use another data directory")

    def _load_parquet(self, listed: dict[int, EpisodeRecord]) -> None:
        """Every Parquet file, checked against its episodes.jsonl sha256 where listed."""
        files = episode_files(self.root)
        self.seen_files = set(files)
        for index, path in files.items():
            self.seen.add(index)
            line = listed.get(index)
            want = line.sha256 if line is not None else ""
            try:
                cols = read_episode(path, want)
                record = read_episode_record(path)
                sha = want or file_sha256(path)
            except (JournalError, OSError) as exc:
                self.errors.append(f"{exc} (not used)")
                if line is not None:
                    self.dataset.refused[index] = line
                continue
            if cols.state_dim != self.state_dim or record.episode_index != index:
                self.errors.append(f"{path}: state width {cols.state_dim} or index mismatch")
                continue
            if len(cols):
                self.parts.append(cols)
                self.dataset.records[index] = dataclasses.replace(record, sha256=sha)
            else:  # a 0-row file of an older aerolearn: an episode without ticks has none
                path.unlink()
                self.discarded.append(f"{path.name} (no ticks, removed)")

    def _recover_journals(self) -> None:
        for path in sorted((self.root / "journal").glob("episode_*.journal")):
            stem = path.stem.removeprefix("episode_")
            if not stem.isdigit():
                continue
            index = int(stem)
            self.seen.add(index)
            if index in self.dataset.records:
                path.unlink()  # its Parquet file is already durable
                self.discarded.append(f"{path.name} (already in data/)")
                continue
            if index in self.seen_files:  # an unreadable Parquet file: touch neither
                self.errors.append(f"{path}: kept, its Parquet file is unreadable")
                continue
            try:
                self._recover_one(index, path)
            except (JournalError, OSError) as exc:
                self.errors.append(f"{path}: {exc}")

    def _recover_one(self, index: int, path: Path) -> None:
        j = read_journal(path)
        if j.episode_index is None:
            note = f"{path.name} (no readable header, {j.file_bytes} bytes)"
            if j.file_bytes:
                path.rename(path.with_suffix(".journal.corrupt"))
                self.lost.append(f"{note}, set aside as {path.name}.corrupt")
            else:
                path.unlink()
            self.discarded.append(note)
            return
        if j.state_dim != self.state_dim or j.episode_index != index:
            raise JournalError(f"state width {j.state_dim} / episode {j.episode_index} "
                               "does not match; left untouched")
        cols = SampleColumns.from_samples(j.samples, self.state_dim)
        kind, meta = _header_meta(j.meta_json, j.samples)
        outcome = None
        if j.end_json is not None:
            with contextlib.suppress(ValueError, KeyError, TypeError):
                outcome = outcome_from_json(json.loads(j.end_json)["outcome"])
        before = sum(r.length for i, r in self.dataset.records.items() if i < index)
        record = build_record(cols, index, kind, meta, outcome,
                              interrupted=j.end_json is None, dataset_from_index=before)
        if not len(cols):  # begun, no tick reached the disk: nothing to keep
            path.unlink()
            self.discarded.append(f"{path.name} (no ticks)")
            return
        self.parts.append(cols)  # in the buffer even if writing it fails below
        self.dataset.write_episode(cols, record)  # OSError: journal kept for next time
        path.unlink()
        self.recovered.append(index)
        self.samples_recovered += len(cols)


def _header_meta(raw: bytes, samples: tuple[Sample, ...]) -> tuple[EpisodeKind, EpisodeMeta]:
    try:
        d = json.loads(raw)
        return EpisodeKind[d["kind"]], meta_from_json(d)
    except (ValueError, KeyError, TypeError):
        kind = samples[0].kind if samples else EpisodeKind.DEMONSTRATION
        return kind, EpisodeMeta()
