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
``retry_interval_s``. Work for a finished episode (its Parquet file and ``meta/``) runs
in order on a thread of its own (:mod:`aerolearn.data.finalizer`), so it never holds back
the next episode's ticks; the journal is deleted only after that work succeeds.

The bounds hold in episode time too: the tick wakes the writer every ``batch_interval_s``
worth of ticks and the writer fsyncs at least every ``fsync_interval_s`` worth (at ``fps``),
so a lockstep run flying ten times faster than the wall clock loses no more flight than a
real-time one. With ``lockstep=True`` the tick also waits (at most 1 s of wall time) when
the writer is more than half a second of ticks behind: a lockstep run has no deadline, so
it pays for the guarantee with a pause rather than with data. Never in real time.
"""

from __future__ import annotations

import collections
import dataclasses
import errno
import functools
import logging
import queue
import struct
import threading
import time
from collections.abc import Callable
from pathlib import Path

from aerolearn.core.errors import JournalError
from aerolearn.core.types import Sample
from aerolearn.data.diskio import DiskIO
from aerolearn.data.finalizer import Finalizer
from aerolearn.data.journal_config import JournalConfig, JournalStatus, fsync_due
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


# ---- writer thread -----------------------------------------------------------------------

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
                 io: DiskIO | None = None, *, fps: float = 50.0, lockstep: bool = False) -> None:
        self._dir = Path(journal_dir)
        self._batch_ticks = max(1, int(cfg.batch_interval_s * fps))
        self._fsync_ticks = max(1, int(cfg.fsync_interval_s * fps))
        self._lag_limit = max(self._batch_ticks, self._fsync_ticks // 2) if lockstep else 0
        self._wake_at = self._batch_ticks  # recording thread: wake the writer at this count
        self._lag_wait_from = 0.0  # recording thread: no lag waits before (after a stall)
        self._published = threading.Event()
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
        self._written = self._written_bytes = self._errors = 0
        self._dropped = 0
        self._unsynced_ticks = 0  # samples written since the last fsync
        self._err_lock = threading.Lock()  # the finalizer thread reports errors too
        self._fin_failing = False
        self._fin = Finalizer(self._io, cfg.retry_interval_s, self._finalize_failed,
                              self._finalize_done)
        self._last_error = ""
        self._failing = False
        self._retry_at = 0.0
        self._dirty_since: float | None = None
        self._snapshot = JournalStatus(0, 0, 0, 0, 0.0, 0, "", False, 0, 0, False)

    # -- recording thread (the event loop): enqueue only -----------------------------------

    def start(self) -> None:
        self._fin.start()
        self._thread.start()

    def begin_episode(self, episode_index: int, meta_json: bytes) -> None:
        self._q.put(_Begin(episode_index, meta_json))

    def append(self, sample: Sample) -> None:
        """Tick path: hand one sample to the writer thread (no disk, no lock held)."""
        self._enqueued += 1
        self._q.put(sample)
        if self._enqueued >= self._wake_at:  # the bound in ticks (episode time)
            self._wake_at = self._enqueued + self._batch_ticks
            self._wake.set()
        if self._lag_limit:
            snap = self._snapshot
            if self._enqueued - snap.written_samples - snap.dropped_samples > self._lag_limit:
                self._catch_up()

    def _catch_up(self) -> None:
        """Lockstep only: wait (≤ 1 s) for the writer to write what is queued."""
        now = time.monotonic()
        if now < self._lag_wait_from:
            return
        deadline = now + 1.0
        self._wake.set()
        while time.monotonic() < deadline:
            snap = self._snapshot
            if snap.failing or not self._thread.is_alive():
                return  # a disk error: the data waits in memory, the flight goes on
            if self._enqueued - snap.written_samples - snap.dropped_samples <= self._batch_ticks:
                return
            self._published.wait(0.02)
            self._published.clear()
        log.warning("journal: writer still %d ticks behind after 1 s; not waiting for it "
                    "for 5 s", self._enqueued - self._snapshot.written_samples)
        self._lag_wait_from = time.monotonic() + 5.0

    def end_episode(self, episode_index: int, payload: bytes,
                    finalize: Callable[[], None]) -> None:
        """Close the episode's journal; run ``finalize`` on the writer thread, retried until it
        returns without raising, then delete the journal file."""
        self._q.put(_End(episode_index, payload, finalize))

    def after_pending(self, job: Callable[[], None]) -> None:
        """Run ``job`` on the finalizer thread once every episode ended so far is
        finalized (its Parquet file durable); retried like them until it does not raise."""
        self._q.put(_End(-1, b"", job))  # -1: no journal of its own
        self._wake.set()

    def flush(self, timeout_s: float) -> bool:
        """Block until what was enqueued so far had one forced write/fsync/finalize attempt;
        True if everything is then durable."""
        if not self._thread.is_alive():
            return False
        req = _Flush(stop=False)
        self._q.put(req)
        self._wake.set()
        t0 = time.monotonic()
        req.done.wait(timeout_s)
        fin_ok = self._fin.attempt_all(max(0.0, timeout_s - (time.monotonic() - t0)))
        st = self.status()
        return req.done.is_set() and fin_ok and st.queued_samples == 0 and st.fsync_age_s == 0.0 \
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
        return dataclasses.replace(
            snap, queued_samples=queued, fsync_age_s=age, running=alive,
            pending_episodes=snap.pending_episodes + self._fin.pending,
            finalized_episodes=self._fin.finalized)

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
        self._fin.stop(max(0.0, stop_at - time.monotonic()) if stop_at is not None else 0.0)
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
        ticks_due = self._unsynced_ticks + self._batch_ticks > self._fsync_ticks
        if force or ticks_due or self._jobs or fsync_due(time.monotonic(), self._dirty_since,
                                                         self._cfg):
            ok = self._attempt(self._fsync_all) and ok
        self._hand_over()
        if ok and self._failing and not self._fin_failing:
            log.warning("journal: disk writes work again (%d errors so far)", self._errors)
            self._failing = False
        if self._journal_idle():
            self._dirty_since = None

    def _attempt(self, step: Callable[[], None]) -> bool:
        try:
            step()
        except Exception as exc:  # disk errors above all; never let the thread die
            self._note_error(exc)
            return False
        return True

    def _note_error(self, exc: BaseException, disk: bool = True) -> None:
        with self._err_lock:
            self._errors += 1
            self._last_error = f"{type(exc).__name__}: {exc}"
            if not disk:
                log.error("journal: sample not journaled (kept in memory): %s",
                          self._last_error)
                return
            if not self._failing:
                log.error("journal: write failed, keeping data in memory: %s",
                          self._last_error)
            self._failing = True
            self._retry_at = time.monotonic() + self._cfg.retry_interval_s

    def _finalize_failed(self, exc: BaseException) -> None:  # finalizer thread
        self._fin_failing = True
        self._note_error(exc)
        self._wake.set()  # publish the error now

    def _finalize_done(self) -> None:  # finalizer thread
        self._fin_failing = False
        self._wake.set()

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
            self._unsynced_ticks += j.pending_n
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
        self._unsynced_ticks = 0

    def _hand_over(self) -> None:
        """Ended episodes whose journal is durable go to the finalizer thread, in order."""
        while self._jobs:
            job = self._jobs[0]
            j = self._journals.get(job.index)
            if j is not None and (j.pending or j.unsynced or (j.fd is not None
                                                              and not j.dir_synced)):
                return  # its journal first: the journal is the copy until the file is durable
            self._jobs.popleft()
            if j is not None:
                del self._journals[job.index]
                self._close_fd(j)
            self._fin.submit(job.finalize, None if j is None else j.path)

    def _close_fd(self, j: _OpenJournal) -> None:
        if j.fd is not None:
            fd, j.fd = j.fd, None
            try:
                self._io.close(fd)
            except OSError as exc:
                self._note_error(exc)

    def _idle(self) -> bool:
        return not self._fin.pending and self._journal_idle()

    def _journal_idle(self) -> bool:
        """Every journal byte durable and every ended episode handed to the finalizer."""
        return not self._jobs and all(not j.pending and not j.unsynced and
                                      (j.dir_synced or j.fd is None)
                                      for j in self._journals.values())

    def _publish(self) -> None:
        # status() recomputes the age from _dirty_since; one reference swap, no lock.
        self._snapshot = JournalStatus(
            0, self._written, self._written_bytes, self._dropped, 0.0, self._errors,
            self._last_error, self._failing, len(self._jobs), 0, True,
        )
        self._published.set()
