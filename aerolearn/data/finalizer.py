"""The dataset-file thread: ended episodes' Parquet and metadata writes, in order, off the
journal thread.

Why a thread of its own: a Parquet file and the rewrite of ``meta/`` take tens of
milliseconds, in lockstep SITL that is a second or more of episode time. Run on the journal
thread, the next episode's ticks waited behind that work in memory, and kill -9 lost them
(73 ticks, 1.46 s of flight). Here the journal thread keeps writing ticks while this one
works; each job's journal file is deleted only after its ``finalize`` succeeded, so a
crash at any point leaves the journal to rebuild the episode from.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable
from pathlib import Path

from aerolearn.data.diskio import DiskIO


class Finalizer:
    """Runs ``finalize`` jobs in order, retried after a failure, then deletes the journal."""

    def __init__(self, io: DiskIO, retry_interval_s: float,
                 on_error: Callable[[BaseException], None],
                 on_success: Callable[[], None]) -> None:
        self._io = io
        self._retry_s = retry_interval_s
        self._on_error, self._on_success = on_error, on_success
        self._cv = threading.Condition()
        self._jobs: collections.deque[tuple[Callable[[], None], Path | None]] = (
            collections.deque())
        self._failures = 0  # failed attempts so far
        self._kick = False  # retry now (a flush asked for it)
        self._stop_at: float | None = None
        self.finalized = 0
        self._thread = threading.Thread(target=self._run, name="aerolearn-finalize",
                                        daemon=True)

    def start(self) -> None:
        self._thread.start()

    @property
    def pending(self) -> int:
        """Jobs submitted and not yet done (the one running included)."""
        return len(self._jobs)

    def submit(self, finalize: Callable[[], None], journal: Path | None) -> None:
        with self._cv:
            self._jobs.append((finalize, journal))
            self._cv.notify_all()

    def attempt_all(self, timeout_s: float) -> bool:
        """Wait until every job submitted so far is done (True) or one attempt failed."""
        deadline = time.monotonic() + timeout_s
        with self._cv:
            failures = self._failures
            self._kick = True
            self._cv.notify_all()
            while self._jobs and self._failures == failures and self._thread.is_alive():
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cv.wait(left)
            return not self._jobs

    def stop(self, timeout_s: float) -> None:
        """Keep retrying for up to ``timeout_s``, then end the thread (jobs left stay on
        disk as journals for the next start)."""
        with self._cv:
            self._stop_at = time.monotonic() + timeout_s
            self._kick = True
            self._cv.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout_s + 2.0)

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._jobs and self._stop_at is None:
                    self._cv.wait()
                if not self._jobs or (self._stop_at is not None
                                      and time.monotonic() >= self._stop_at):
                    return
                finalize, journal = self._jobs[0]
            try:
                finalize()
            except Exception as exc:  # disk errors above all; never let the thread die
                self._on_error(exc)
                with self._cv:
                    self._failures += 1
                    self._cv.notify_all()
                    if not self._kick:
                        self._cv.wait(self._retry_s)
                    self._kick = False
                continue
            if journal is not None:
                try:
                    self._io.unlink(journal)
                except FileNotFoundError:
                    pass
                except OSError as exc:  # the next start deletes it (its Parquet is durable)
                    self._on_error(exc)
            with self._cv:
                self._jobs.popleft()
                self.finalized += 1
                self._cv.notify_all()
            self._on_success()
