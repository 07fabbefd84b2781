"""Crash-safe journal: every sample on disk within a second, written off the tick.

One append-only file per episode; the record format and the reader are in
:mod:`aerolearn.data.journal_format` (re-exported here). This module is the writing side.

The tick only enqueues (:meth:`JournalWriter.append` is a ``SimpleQueue.put``). A
dedicated thread wakes every ``batch_interval_s``, encodes what arrived, writes it with
``os.pwrite`` at the offset it tracks (a short or failed write is simply redone at the
same offset, so nothing already written is ever overwritten or truncated) and fsyncs so
that no data waits more than ``fsync_interval_s`` for durability. kill -9 loses at most
one batch (the page cache survives the process); power loss at most ~``fsync_interval_s``.
Written-but-unsynced bytes are kept until their fsync succeeds, and rewritten if it fails
(after a failed fsync the kernel may have dropped them). On any write error the thread
keeps everything in memory, counts and reports the error, and retries every
``retry_interval_s``. Work for a finished episode (its Parquet file) runs on this thread
too, in order; the journal is deleted only after that work succeeds.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import errno
import functools
import logging
import queue
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from aerolearn.core.config import check_positive, check_range
from aerolearn.core.errors import ConfigError, JournalError
from aerolearn.core.types import Sample
from aerolearn.data.diskio import DiskIO
from aerolearn.data.journal_format import (
    END_MAGIC,
    FILE_MAGIC,
    FORMAT_VERSION,
    MAX_PAYLOAD_BYTES,
    SAMPLE_MAGIC,
    JournalContents,
    RecordCodec,
    encode_end,
    encode_header,
    journal_path,
    read_journal,
    recover_journal,
)

__all__ = [  # public API, with the format names re-exported from aerolearn.data.journal_format
    "END_MAGIC", "FILE_MAGIC", "FORMAT_VERSION", "MAX_PAYLOAD_BYTES", "SAMPLE_MAGIC",
    "JournalConfig", "JournalContents", "JournalStatus", "JournalWriter",
    "RecordCodec", "encode_end", "encode_header", "fsync_due", "journal_path", "read_journal",
    "recover_journal",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class JournalConfig:
    """Journal pacing. ``batch_interval_s`` ≤ ``fsync_interval_s``."""

    fsync_interval_s: float = 1.0  # max age of data not yet fsynced (power-loss window)
    batch_interval_s: float = 0.1  # writer wake-up period (kill -9 window)
    retry_interval_s: float = 1.0  # after a disk error, wait this long before retrying
    close_timeout_s: float = 10.0  # how long close() keeps trying to flush

    def __post_init__(self) -> None:
        for key in ("fsync_interval_s", "batch_interval_s", "retry_interval_s", "close_timeout_s"):
            check_positive(key, getattr(self, key))
        check_range("fsync_interval_s", self.fsync_interval_s, None, 1.0,
                    "s; the journal promises to lose at most 1 s of flight data")
        check_range("retry_interval_s", self.retry_interval_s, None, 60.0, "s")
        check_range("close_timeout_s", self.close_timeout_s, None, 600.0, "s")
        if self.batch_interval_s > self.fsync_interval_s:
            raise ConfigError(
                "batch_interval_s",
                f"got {self.batch_interval_s!r}; must be <= fsync_interval_s "
                f"({self.fsync_interval_s!r})",
                value=self.batch_interval_s,
            )


def fsync_due(now_s: float, dirty_since_s: float | None, cfg: JournalConfig) -> bool:
    """Whether to fsync now so that no data waits longer than ``fsync_interval_s``.

    ``dirty_since_s`` is when the oldest not-yet-durable data may have been enqueued; the
    next chance comes one batch later, so fsync when that would be too late.
    """
    if dirty_since_s is None:
        return False
    return now_s - dirty_since_s >= cfg.fsync_interval_s - cfg.batch_interval_s


# ---- writer thread -----------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class JournalStatus:
    """What the daemon shows about the journal (a snapshot; counts are cumulative)."""

    queued_samples: int  # handed to the journal, not yet written to the file
    written_samples: int  # written to journal files (page cache or disk)
    written_bytes: int
    dropped_samples: int  # could not be encoded (out-of-range field); still in the buffer
    fsync_age_s: float  # age of the oldest data not yet fsynced; 0.0 when all is durable
    error_count: int
    last_error: str
    failing: bool  # the last disk operation failed; data waits in memory
    pending_episodes: int  # ended episodes whose dataset file is not yet durable
    finalized_episodes: int
    running: bool

    def __str__(self) -> str:
        state = "FAILING" if self.failing else "ok"
        err = f", last error: {self.last_error}" if self.error_count else ""
        if self.dropped_samples:
            err += f", {self.dropped_samples} samples not journaled"
        return (f"journal {state}: {self.queued_samples} queued, {self.written_samples} written,"
                f" unsynced {self.fsync_age_s:.2f} s, {self.pending_episodes} episodes pending,"
                f" {self.error_count} errors{err}")


class _Begin:
    __slots__ = ("index", "meta")

    def __init__(self, index: int, meta: bytes) -> None:
        self.index, self.meta = index, meta


class _End:
    __slots__ = ("index", "payload", "finalize")

    def __init__(self, index: int, payload: bytes, finalize: Callable[[], None]) -> None:
        self.index, self.payload, self.finalize = index, payload, finalize


class _Flush:
    __slots__ = ("done", "stop")

    def __init__(self, stop: bool) -> None:
        self.done, self.stop = threading.Event(), stop


class _OpenJournal:
    """One episode's file as the writer thread sees it (internal, mutable)."""

    __slots__ = ("index", "path", "fd", "pending", "pending_n", "unsynced", "unsynced_n",
                 "synced_off", "dir_synced")

    def __init__(self, index: int, path: Path, header: bytes) -> None:
        self.index, self.path = index, path
        self.fd: int | None = None
        self.pending = bytearray(header)  # not yet written
        self.pending_n = 0  # samples in ``pending``
        self.unsynced = bytearray()  # written, not yet fsynced (kept to redo a failed fsync)
        self.unsynced_n = 0
        self.synced_off = 0  # bytes durable on disk
        self.dir_synced = False  # the file's directory entry is durable too


class JournalWriter:
    """Owns the journal files and the writer thread; see the module docstring."""

    def __init__(self, journal_dir: Path, state_dim: int, cfg: JournalConfig,
                 io: DiskIO | None = None) -> None:
        self._dir = Path(journal_dir)
        self._state_dim = state_dim
        self._codec = RecordCodec(state_dim)
        self._cfg = cfg
        self._io = io or DiskIO()
        self._q: queue.SimpleQueue[object] = queue.SimpleQueue()
        self._wake = threading.Event()
        self._thread = threading.Thread(target=self._run, name="aerolearn-journal", daemon=True)
        self._enqueued = 0  # touched by the recording thread only
        # writer-thread state
        self._journals: dict[int, _OpenJournal] = {}
        self._jobs: collections.deque[_End] = collections.deque()
        self._written = self._written_bytes = self._errors = self._finalized = 0
        self._dropped = 0
        self._last_error = ""
        self._failing = False
        self._retry_at = 0.0
        self._dirty_since: float | None = None
        self._snapshot = JournalStatus(0, 0, 0, 0, 0.0, 0, "", False, 0, 0, False)

    # -- recording thread (the event loop): enqueue only -----------------------------------

    def start(self) -> None:
        self._thread.start()

    def begin_episode(self, episode_index: int, meta_json: bytes) -> None:
        self._q.put(_Begin(episode_index, meta_json))

    def append(self, sample: Sample) -> None:
        """Tick path: hand one sample to the writer thread (no disk, no lock held)."""
        self._enqueued += 1
        self._q.put(sample)

    def end_episode(self, episode_index: int, payload: bytes,
                    finalize: Callable[[], None]) -> None:
        """Close the episode's journal; run ``finalize`` on the writer thread, retried until it
        returns without raising, then delete the journal file."""
        self._q.put(_End(episode_index, payload, finalize))

    def flush(self, timeout_s: float) -> bool:
        """Block until what was enqueued so far had one forced write/fsync/finalize attempt;
        True if everything is then durable."""
        if not self._thread.is_alive():
            return False
        req = _Flush(stop=False)
        self._q.put(req)
        self._wake.set()
        req.done.wait(timeout_s)
        st = self.status()
        return req.done.is_set() and st.queued_samples == 0 and st.fsync_age_s == 0.0 \
            and st.pending_episodes == 0

    def close(self) -> JournalStatus:
        """Flush, keep retrying failed writes for up to ``close_timeout_s``, stop the thread."""
        if self._thread.is_alive():
            self._q.put(_Flush(stop=True))
            self._wake.set()
            self._thread.join(self._cfg.close_timeout_s + 2.0)
        return self.status()

    def status(self) -> JournalStatus:
        snap = self._snapshot
        queued = self._enqueued - snap.written_samples - snap.dropped_samples
        age = snap.fsync_age_s
        dirty = self._dirty_since
        if dirty is not None:
            age = max(0.0, time.monotonic() - dirty)
        alive = self._thread.is_alive()
        return dataclasses.replace(snap, queued_samples=queued, fsync_age_s=age, running=alive)

    # -- writer thread ---------------------------------------------------------------------

    def _run(self) -> None:
        stop_at: float | None = None
        while True:
            self._wake.wait(self._cfg.batch_interval_s)
            self._wake.clear()
            flushes = self._drain()
            if stop_at is None and any(f.stop for f in flushes):
                stop_at = time.monotonic() + self._cfg.close_timeout_s
            force = bool(flushes) or stop_at is not None
            self._attempt(functools.partial(self._cycle, force))
            self._publish()
            for f in flushes:
                f.done.set()
            if stop_at is not None and (self._idle() or time.monotonic() >= stop_at):
                break
        for j in self._journals.values():
            self._close_fd(j)
        self._publish()

    def _drain(self) -> list[_Flush]:
        flushes: list[_Flush] = []
        arrived = False
        while True:
            try:
                item = self._q.get_nowait()
            except queue.Empty:
                break
            arrived = True
            if isinstance(item, _Flush):
                flushes.append(item)
            else:
                self._attempt(functools.partial(self._take, item))
        if arrived and self._dirty_since is None:
            self._dirty_since = time.monotonic() - self._cfg.batch_interval_s
        return flushes

    def _take(self, item: object) -> None:
        if type(item) is Sample:
            j = self._journals.get(item.episode_index)
            try:
                if j is None:
                    raise JournalError(f"sample for episode {item.episode_index} before begin")
                j.pending += self._codec.encode(item)
            except (struct.error, ValueError, OverflowError, JournalError) as exc:
                self._dropped += 1  # still in the replay buffer; counted and reported
                self._note_error(exc, disk=False)
                return
            j.pending_n += 1
        elif isinstance(item, _Begin):
            header = encode_header(item.index, self._state_dim, item.meta)
            path = journal_path(self._dir, item.index)
            self._journals[item.index] = _OpenJournal(item.index, path, header)
        elif isinstance(item, _End):
            j = self._journals.get(item.index)
            if j is not None:
                j.pending += encode_end(item.payload)
            self._jobs.append(item)

    def _cycle(self, force: bool) -> None:
        if self._failing and not force and time.monotonic() < self._retry_at:
            return
        ok = self._attempt(self._write_all_pending)
        if force or fsync_due(time.monotonic(), self._dirty_since, self._cfg):
            ok = self._attempt(self._fsync_all) and ok
        ok = self._attempt(self._run_jobs) and ok
        if ok and self._failing:
            log.warning("journal: disk writes work again (%d errors so far)", self._errors)
            self._failing = False
        if self._idle():
            self._dirty_since = None

    def _attempt(self, step: Callable[[], None]) -> bool:
        try:
            step()
        except Exception as exc:  # disk errors above all; never let the thread die
            self._note_error(exc)
            return False
        return True

    def _note_error(self, exc: BaseException, disk: bool = True) -> None:
        self._errors += 1
        self._last_error = f"{type(exc).__name__}: {exc}"
        if not disk:
            log.error("journal: sample not journaled (kept in memory): %s", self._last_error)
            return
        if not self._failing:
            log.error("journal: write failed, keeping data in memory: %s", self._last_error)
        self._failing = True
        self._retry_at = time.monotonic() + self._cfg.retry_interval_s

    def _write_all_pending(self) -> None:
        for j in self._journals.values():
            if not j.pending:
                continue
            if j.fd is None:
                j.fd = self._io.create(j.path, exclusive=True)
            while j.pending:
                n = self._io.pwrite(j.fd, j.pending, j.synced_off + len(j.unsynced))
                if n <= 0:
                    raise OSError(errno.EIO, f"write to {j.path} returned {n}")
                j.unsynced += j.pending[:n]
                del j.pending[:n]
                self._written_bytes += n
            self._written += j.pending_n
            j.unsynced_n += j.pending_n
            j.pending_n = 0

    def _fsync_all(self) -> None:
        if any(j.fd is not None and not j.dir_synced for j in self._journals.values()):
            self._io.fsync_dir(self._dir)  # a new file survives power loss only with this
            for j in self._journals.values():
                j.dir_synced = j.fd is not None
        for j in self._journals.values():
            if j.fd is None or not j.unsynced:
                continue
            try:
                self._io.fsync(j.fd)
            except OSError:
                # The kernel may have dropped the dirty pages: write them again.
                j.pending[:0] = j.unsynced
                j.pending_n += j.unsynced_n
                self._written -= j.unsynced_n
                j.unsynced.clear()
                j.unsynced_n = 0
                raise
            j.synced_off += len(j.unsynced)
            j.unsynced.clear()
            j.unsynced_n = 0

    def _run_jobs(self) -> None:
        while self._jobs:
            job = self._jobs[0]
            job.finalize()
            self._jobs.popleft()
            self._finalized += 1
            j = self._journals.pop(job.index, None)
            if j is not None:
                self._close_fd(j)
                with contextlib.suppress(FileNotFoundError):
                    self._io.unlink(j.path)

    def _close_fd(self, j: _OpenJournal) -> None:
        if j.fd is not None:
            fd, j.fd = j.fd, None
            try:
                self._io.close(fd)
            except OSError as exc:
                self._note_error(exc)

    def _idle(self) -> bool:
        return not self._jobs and all(not j.pending and not j.unsynced and
                                      (j.dir_synced or j.fd is None)
                                      for j in self._journals.values())

    def _publish(self) -> None:
        # status() recomputes the age from _dirty_since; one reference swap, no lock.
        self._snapshot = JournalStatus(
            0, self._written, self._written_bytes, self._dropped, 0.0, self._errors,
            self._last_error, self._failing, len(self._jobs), self._finalized, True,
        )
