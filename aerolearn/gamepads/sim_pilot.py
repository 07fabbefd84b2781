"""Gamepad backend driven by the simulated pilot (``sitl.pilot``) — for the SITL only.

The pilot watches the simulated world's ground truth (as a person watches the vehicle) —
the in-process simulator's, or the pad camera's beside a real autopilot (PX4 SIH,
:mod:`aerolearn.links.truth_link`) — and the cue the daemon shows, and moves sticks and
the trigger like a person would. The session switches its mode per episode: ``demonstrate``
(fly the whole landing, trigger held), ``supervise`` (watch, intervene when cued or when
the vehicle heads off) or ``off`` (hands off the sticks: pure policy rollouts). With no
fresh truth (the pad camera silent) the pad reads as disconnected and the arbiter holds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Literal

from aerolearn.core.types import CueState, GamepadState
from sitl.pilot import SimulatedPilot
from sitl.state import TruthState

PilotMode = Literal["demonstrate", "supervise", "off"]


class SimPilotGamepad:
    """A :class:`~aerolearn.gamepads.Gamepad` whose hands are :class:`SimulatedPilot`'s."""

    name = "sim_pilot"

    def __init__(
        self,
        cfg: object = None,
        *,
        pilot: SimulatedPilot,
        truth: Callable[[], TruthState | None],
        cue: Callable[[], CueState] = CueState,
    ) -> None:
        self.pilot = pilot
        self._truth = truth
        self._cue = cue
        self.mode: PilotMode = "off"

    def bind_cue(self, cue: Callable[[], CueState]) -> None:
        """Let the pilot watch the cue the daemon shows (set once the daemon exists)."""
        self._cue = cue

    def set_mode(self, mode: PilotMode, seed: int) -> None:
        """Start a new episode with the pilot in ``mode``."""
        self.mode = mode
        if mode != "off":
            self.pilot.reset(seed, mode)

    def start(self) -> None:
        return None

    def read(self, now_s: float) -> GamepadState:
        if self.mode == "off":
            return GamepadState(t_s=now_s)
        truth = self._truth()
        if truth is None:  # the world is out of sight (no fresh truth): hands off, like a
            return GamepadState(t_s=now_s, connected=False)  # lost pad (the arbiter holds)
        return replace(self.pilot.update(truth, self._cue()), t_s=now_s)

    def close(self) -> None:
        return None
