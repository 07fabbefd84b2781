"""Real-time hygiene for the daemon process: scheduling class, CPU placement, and a garbage
collector that does not pause a tick.

* **Priority.** ``[run] realtime_priority = N`` (1–99) puts the daemon's event loop in
  Linux ``SCHED_FIFO`` at priority N, so a busy trainer or logger never delays a tick
  wake-up. ``SCHED_RESET_ON_FORK`` is set with it: threads and processes the daemon starts
  later (executor threads, the trainer worker) fall back to normal scheduling, so only
  the loop is privileged. Needs root or ``CAP_SYS_NICE``; refused → a warning, the
  daemon flies at normal priority (never an error: a companion computer without the
  capability must still fly). 0 (default) leaves the scheduling alone.
* **Placement.** ``[run] cpus = [0]`` pins the event-loop thread (and the threads it
  starts later), ``[trainer] worker_cpus = [1]`` the trainer worker process, so training
  never competes with the tick for a core.
* **Garbage collector.** CPython's full (generation 2) collection walks every tracked
  object; with torch, pyarrow and pygame imported that is ~10⁶ objects and took 155–233 ms
  on the target — ten missed ticks at once (measured with ``gc.callbacks`` in the
  real-time loop). :func:`freeze_heap` moves everything alive into the permanent
  generation (``gc.freeze``), so later collections only walk objects made since.
  The daemon freezes at start and before every episode, i.e. between flights, never on
  the tick. Objects are still freed by reference counting as usual; only reference
  cycles that outlive two young collections *and* an episode boundary wait until the
  daemon stops, when :func:`thaw_heap` hands everything back to the collector.
"""

from __future__ import annotations

import gc
import logging
import os
from collections.abc import Sequence

log = logging.getLogger("aerolearn.realtime")


def set_priority(priority: int) -> str:
    """SCHED_FIFO at ``priority`` for the calling thread (0: leave alone); what was done."""
    if priority <= 0:
        return "normal scheduling"
    fifo = getattr(os, "SCHED_FIFO", None)
    if fifo is None or not hasattr(os, "sched_setscheduler"):
        msg = "SCHED_FIFO is not available on this platform; normal scheduling"
        log.warning(msg)
        return msg
    policy = fifo | getattr(os, "SCHED_RESET_ON_FORK", 0)
    try:
        os.sched_setscheduler(0, policy, os.sched_param(priority))
    except (PermissionError, OSError) as exc:
        msg = f"SCHED_FIFO {priority} refused ({exc}); normal scheduling"
        log.warning(msg)
        return msg
    return f"SCHED_FIFO priority {priority} (reset on fork)"


def set_cpus(cpus: Sequence[int]) -> str:
    """Pin the calling thread (and threads it starts later) to ``cpus`` (empty: leave
    alone); what was done. In a fresh process's main thread that is the whole process."""
    if not cpus:
        return "all CPUs"
    if not hasattr(os, "sched_setaffinity"):
        msg = "CPU affinity is not available on this platform"
        log.warning(msg)
        return msg
    try:
        os.sched_setaffinity(0, set(cpus))
    except OSError as exc:
        msg = f"CPU affinity {list(cpus)} refused ({exc})"
        log.warning(msg)
        return msg
    return f"CPUs {sorted(set(cpus))}"


def freeze_heap() -> int:
    """Move every live object out of the collector's reach; returns the frozen count."""
    gc.freeze()
    return gc.get_freeze_count()


def thaw_heap() -> None:
    """Give frozen objects back to the collector (the daemon's exit path)."""
    gc.unfreeze()


def restore_normal_scheduling() -> None:
    """Back to SCHED_OTHER for the calling thread (tests, and the daemon's exit path)."""
    if hasattr(os, "sched_setscheduler") and hasattr(os, "SCHED_OTHER"):
        try:
            if os.sched_getscheduler(0) != os.SCHED_OTHER:
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except OSError as exc:
            log.warning("could not restore normal scheduling: %s", exc)
