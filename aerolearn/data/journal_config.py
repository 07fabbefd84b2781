"""The journal's settings and its status snapshot (kept apart from the writer thread in
:mod:`aerolearn.data.journal`, which re-exports both)."""

from __future__ import annotations

from dataclasses import dataclass

from aerolearn.core.config import check_positive, check_range
from aerolearn.core.errors import ConfigError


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
