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
    meta_to_json,
    outcome_to_json,
)
from aerolearn.data.diskio import DiskIO
from aerolearn.data.faults import register_probe
from aerolearn.data.flightlog import write_flight_log
from aerolearn.data.journal import JournalConfig, JournalStatus, JournalWriter
from aerolearn.data.recovery import Recovery, RecoveryReport

log = logging.getLogger(__name__)

__all__ = ["EpisodeMeta", "Recorder", "RecorderStatus", "RecoveryReport"]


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
                 lockstep: bool = False, flight_logs: bool = False) -> None:
        """Recover ``data_dir`` (see the module docstring) and start the writer thread.

        ``lockstep``: the clock is simulated, so the tick may wait for a lagging journal
        writer (see :mod:`aerolearn.data.journal`). ``flight_logs``: also write each
        ended episode's MCAP flight log (:mod:`aerolearn.data.flightlog`)."""
        names = state_names or tuple(f"state_{i}" for i in range(state_dim))
        if len(names) != state_dim:
            raise ValueError(f"{len(names)} state names for state width {state_dim}")
        self.root = Path(data_dir)
        self._cfg = journal_cfg or JournalConfig()
        self._io = io or DiskIO()
        self._flight_logs = flight_logs
        self._names = names
        try:
            for sub in ("data", "meta", "journal"):
                (self.root / sub).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise JournalError(f"cannot use data directory {self.root}: {exc}") from None
        self._lock_fd = _lock(self.root)
        self._dataset = DatasetWriter(self.root, names, fps, self._io)
        self._buffer = ReplayBuffer(state_dim)
        recovery = Recovery(self.root, self._dataset, self._buffer)
        try:
            self.recovery = recovery.run()
        except BaseException:
            os.close(self._lock_fd)
            raise
        self._next_index = recovery.next_index
        for index in self.recovery.journals_recovered:  # rebuilt from a journal: no log yet
            self._flight_log(self._buffer.episode_arrays(index), self._dataset.records[index])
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
             lockstep: bool = False, flight_logs: bool = False) -> Recorder:
        """Recover ``data_dir`` and start recording into it (same as the constructor)."""
        return cls(data_dir, state_dim, journal_cfg, fps=fps, state_names=state_names, io=io,
                   lockstep=lockstep, flight_logs=flight_logs)

    @property
    def buffer(self) -> ReplayBuffer:
        return self._buffer

    def episode_records(self) -> dict[int, EpisodeRecord]:
        """Episode index → episodes.jsonl record of every episode stored so far (a copy)."""
        return dict(self._dataset.records)

    def unflown_records(self) -> dict[int, EpisodeRecord]:
        """Episode index → record of every episode that ended before its first tick (arm
        refused, start not reached; meta/unflown.jsonl), with its outcome (a copy)."""
        return dict(self._dataset.unflown)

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
        write = functools.partial(self._finish_episode, cols, record)
        self._journal.end_episode(index, payload, write)

    def _finish_episode(self, cols: SampleColumns, record: EpisodeRecord) -> None:
        """Dataset-file thread: the Parquet file and meta/ (an error is retried), then the
        flight log, once, best effort (it is derived from the Parquet file and
        ``dataset export --mcap`` can write it again, so a failure is only logged)."""
        self._dataset.write_episode(cols, record)
        self._flight_log(cols, record)

    def _flight_log(self, cols: SampleColumns, record: EpisodeRecord) -> None:
        if not (self._flight_logs and len(cols)):
            return
        try:
            write_flight_log(self.root, cols, record, self._names, self._io)
        except Exception as exc:  # never retry the episode, never kill the thread
            log.warning("episode %d: flight log not written: %s", record.episode_index, exc)

    def discard_episode(self, index: int, reason: str) -> int:
        """Take a finished episode out of the training data D (the operator's "discard").

        At once: the replay buffer skips it (the trainer never sees it again). On the
        writer threads, after its Parquet file is durable: the file moves to ``deleted/``
        (as ``aerolearn dataset delete`` does, never overwriting an earlier one), meta/ is
        rebuilt without it and ``deleted/discarded.jsonl`` gets its record and ``reason``;
        a restart therefore does not load it. Returns its human samples (0 if unknown)."""
        if self._ep is not None and self._ep[0] == index:
            raise ValueError(f"episode {index} is still open; end it first")
        try:
            human = self._buffer.discard(index)
        except KeyError:  # no ticks recorded: nothing in D, no file
            return 0
        self._journal.after_pending(functools.partial(_move_out, self._dataset, index, reason))
        return human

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
                log.error("recorder closed with data not on disk: %s", final)
            if final.queued_samples:  # in no file at all (journaled ticks are rebuilt)
                self._lost = f"{final.queued_samples} ticks in no file ({final})"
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


def _move_out(dataset: DatasetWriter, index: int, reason: str) -> None:
    """Writer thread: episode ``index``'s file to deleted/, meta/ without it (idempotent,
    so the finalizer may retry it after a disk error)."""
    src = dataset.root / "data" / f"episode_{index:06d}.parquet"
    gone = dataset.root / "deleted"
    record = dataset.records.get(index)
    if src.exists():
        gone.mkdir(exist_ok=True)
        target, n = gone / src.name, 1
        while target.exists():
            target, n = gone / f"{src.stem}.{n}{src.suffix}", n + 1
        line = {**(record.to_json() if record else {"episode_index": index}),
                "discarded": reason, "file": target.name}
        with open(gone / "discarded.jsonl", "a", encoding="utf-8") as f:
            f.write(json.dumps(line) + "\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(src, target)
    flight_log = dataset.root / "flightlogs" / f"episode_{index:06d}.mcap"
    if flight_log.is_file():  # its flight log goes with it, as in `dataset delete`
        gone.mkdir(exist_ok=True)
        os.replace(flight_log, gone / flight_log.name)
    dataset.records.pop(index, None)
    dataset.write_meta()


def _lock(root: Path) -> int:
    fd = os.open(root / ".lock", os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise JournalError(f"{root} is in use by another aerolearn recorder") from None
    return fd
