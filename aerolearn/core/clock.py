"""One clock for the whole daemon: lockstep with the SITL, or real time on hardware.

Every task asks the clock for the time and sleeps through it, never through ``time`` or
``asyncio.sleep`` directly, so the same daemon runs faster than real time and
deterministically against the SITL, or paced by the wall clock on a vehicle.
"""

from __future__ import annotations

import asyncio
import time
from typing import Protocol


class Clock(Protocol):
    """Time source and pacing for the daemon's tasks."""

    lockstep: bool
    """True when time is simulated: then nothing may depend on the wall clock (the run
    must give the same result on a loaded machine as on a quiet one)."""

    def now(self) -> float:
        """Seconds since the clock started."""
        ...

    async def sleep_until(self, t_s: float) -> None:
        """Return once ``now() >= t_s`` (immediately if already past)."""
        ...


class RealClock:
    """Monotonic wall clock, paced by the event loop."""

    lockstep = False

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0

    async def sleep_until(self, t_s: float) -> None:
        delay = t_s - self.now()
        await asyncio.sleep(max(0.0, delay))


class LockstepClock:
    """Simulated time advanced explicitly by its owner (the SITL session loop).

    ``sleep_until`` does not wait for the wall clock: it yields to the event loop so other
    tasks run, and returns as soon as the owner has advanced time far enough.
    """

    lockstep = True

    def __init__(self, t0_s: float = 0.0) -> None:
        self._t = t0_s
        self._changed = asyncio.Event()

    def now(self) -> float:
        return self._t

    def advance_to(self, t_s: float) -> None:
        if t_s < self._t:
            raise ValueError(f"lockstep clock cannot go back: {t_s} < {self._t}")
        self._t = t_s
        self._changed.set()

    async def sleep_until(self, t_s: float) -> None:
        while self._t < t_s:
            self._changed.clear()
            await self._changed.wait()
