"""Scripted gamepad: plays back a list of ``(t_s, GamepadState)`` steps (tests, replays).

``read(now_s)`` returns the last step at or before ``now_s`` — before the first step the pad
reads as disconnected. By default the returned state is re-stamped with ``now_s`` (a live
pad); with ``stamp_now=False`` it keeps the step's own ``t_s``, which lets a test play a
pad that stops updating (staleness).
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from aerolearn.core.types import GamepadState


class ScriptedGamepad:
    """Deterministic playback of operator input."""

    def __init__(
        self,
        cfg: Any = None,
        *,
        script: Sequence[tuple[float, GamepadState]] = (),
        stamp_now: bool = True,
    ) -> None:
        times = [float(t) for t, _ in script]
        if any(b < a for a, b in zip(times[:-1], times[1:], strict=True)):
            raise ValueError(f"script times must be non-decreasing, got {times}")
        self._times = times
        self._states = [s for _, s in script]
        self._stamp_now = stamp_now
        self.started = False
        self.closed = False

    def start(self) -> None:
        self.started = True

    def read(self, now_s: float) -> GamepadState:
        i = bisect.bisect_right(self._times, now_s) - 1
        if i < 0 or self.closed:
            return GamepadState(t_s=now_s, connected=False)
        state = self._states[i]
        return replace(state, t_s=now_s) if self._stamp_now else state

    def close(self) -> None:
        self.closed = True
