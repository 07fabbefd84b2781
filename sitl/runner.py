"""Run the SITL: lockstep episodes with the simulated pilot, or paced against the wall clock.

:func:`fly_episode` is the lockstep loop used by tests, the demo and the paper scripts:
each tick the pilot looks at the truth and moves the sticks, the sticks become a velocity
setpoint (or, in supervise mode without the trigger, an autonomous controller's command),
and the simulator advances one control period.

:class:`RealTimeRunner` paces ``sim.step`` so that simulated time runs at ``speed_factor``
× wall time (``time.monotonic``), for a viewer or hardware-in-the-loop style use. It never
skips simulated time: when a step finishes late it is counted as an overrun and the runner
catches up without sleeping. Clock and sleep are injectable, so it is tested without
timing assertions.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from aerolearn.core.config import check_positive
from aerolearn.core.types import HOLD, CueState, LandingOutcome, StartPose, VelocityCommand
from aerolearn.gamepads.mapping import StickShape, sticks_to_command
from sitl.pilot.pilot import Mode, SimulatedPilot
from sitl.state import TruthState


class SimLike(Protocol):
    """The part of :class:`sitl.sim.Simulator` the runners use."""

    @property
    def t_s(self) -> float: ...
    @property
    def done(self) -> bool: ...
    @property
    def outcome(self) -> LandingOutcome | None: ...
    def reset(self, *, seed: int, start: StartPose, pad: Any = ...) -> Any: ...
    def set_velocity_setpoint(self, cmd: VelocityCommand) -> None: ...
    def step(self, dt_s: float) -> Any: ...
    def truth(self) -> TruthState: ...


Autonomy = Callable[[TruthState], VelocityCommand]
CueFn = Callable[[float], CueState]


@dataclass(frozen=True, slots=True, eq=False)
class EpisodeResult:
    """One flown episode: outcome and per-tick trajectories (row i = before tick i's step)."""

    outcome: LandingOutcome | None
    ticks: int
    t_s: np.ndarray  # (N,)
    vehicle_pos_ned_m: np.ndarray  # (N, 3)
    pad_pos_ned_m: np.ndarray  # (N, 3)
    command: np.ndarray  # (N, 4) executed: forward, right, down m/s, yaw rate rad/s
    human: np.ndarray  # (N,) bool: trigger held
    interventions: int
    intervention_durations_s: tuple[float, ...]


def fly_episode(
    sim: SimLike,
    pilot: SimulatedPilot,
    shape: StickShape,
    start: StartPose,
    *,
    seed: int,
    pad: Any = None,
    tick_hz: float = 50.0,
    mode: Mode = "demonstrate",
    autonomy: Autonomy | None = None,
    cue: CueFn | None = None,
    max_ticks: int = 1_000_000,
) -> EpisodeResult:
    """Reset sim and pilot, then tick in lockstep until the simulator reports done.

    In ``supervise`` mode the vehicle flies ``autonomy(truth)`` (default: hold) whenever the
    pilot does not hold the trigger, and ``cue(t_s)`` is what the pilot is shown.
    """
    check_positive("tick_hz", tick_hz)
    sim.reset(seed=seed, start=start, pad=pad)
    pilot.reset(seed, mode)
    dt = 1.0 / tick_hz
    rows: list[tuple[float, ...]] = []
    human: list[bool] = []
    while not sim.done and len(rows) < max_ticks:
        truth = sim.truth()
        pad_in = pilot.update(truth, cue(truth.t_s) if cue else CueState())
        if pad_in.trigger:
            cmd = sticks_to_command(pad_in, shape)
        else:
            cmd = autonomy(truth) if autonomy else HOLD
        sim.set_velocity_setpoint(cmd)
        sim.step(dt)
        rows.append((truth.t_s, *truth.pos_ned_m, *truth.pad_pos_ned_m, *cmd.as_tuple()))
        human.append(pad_in.trigger)
    arr = np.asarray(rows, dtype=float).reshape(-1, 11)
    return EpisodeResult(
        outcome=sim.outcome, ticks=len(rows), t_s=arr[:, 0], vehicle_pos_ned_m=arr[:, 1:4],
        pad_pos_ned_m=arr[:, 4:7], command=arr[:, 7:11], human=np.asarray(human, dtype=bool),
        interventions=pilot.interventions,
        intervention_durations_s=pilot.intervention_durations_s,
    )


@dataclass(frozen=True, slots=True)
class RunStats:
    """What a paced run did: simulated and wall time, steps, late steps."""

    sim_s: float
    wall_s: float
    steps: int
    overruns: int  # steps that finished after their wall-clock deadline
    max_lag_s: float  # worst lateness (wall seconds)
    done: bool  # the simulator finished the episode


class RealTimeRunner:
    """Paces ``sim.step(step_s)`` at ``speed_factor`` × real time (``math.inf``: unpaced)."""

    def __init__(
        self,
        sim: SimLike,
        *,
        step_s: float = 0.02,
        speed_factor: float = 1.0,
        on_step: Callable[[SimLike], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        check_positive("step_s", step_s)
        check_positive("speed_factor", speed_factor)
        self.sim, self.step_s, self.speed_factor = sim, step_s, speed_factor
        self.on_step, self._clock, self._sleep = on_step, clock, sleep

    def _steps_for(self, duration_s: float | None) -> int:
        if duration_s is None:
            return 2**62
        check_positive("duration_s", duration_s)
        return max(1, round(duration_s / self.step_s))

    def _tick(self, i: int, wall0: float) -> float:
        """Advance one step; return how long to wait (< 0: late by that much)."""
        if self.on_step is not None:
            self.on_step(self.sim)
        self.sim.step(self.step_s)
        if not math.isfinite(self.speed_factor):
            return 0.0
        deadline = wall0 + (i + 1) * self.step_s / self.speed_factor
        return deadline - self._clock()

    def run(self, duration_s: float | None = None) -> RunStats:
        """Step for ``duration_s`` of simulated time (None: until done), sleeping to pace."""
        n, wall0, sim0 = self._steps_for(duration_s), self._clock(), self.sim.t_s
        steps = overruns = 0
        max_lag = 0.0
        while steps < n and not self.sim.done:
            wait = self._tick(steps, wall0)
            steps += 1
            if wait < 0.0:
                overruns, max_lag = overruns + 1, max(max_lag, -wait)
            elif math.isfinite(self.speed_factor):
                self._sleep(wait)
        return RunStats(self.sim.t_s - sim0, self._clock() - wall0, steps, overruns, max_lag,
                        self.sim.done)

    async def run_async(
        self, duration_s: float | None = None,
        sleep: Callable[[float], Awaitable[None]] = asyncio.sleep,
    ) -> RunStats:
        """As :meth:`run`, but yields to the event loop between steps."""
        n, wall0, sim0 = self._steps_for(duration_s), self._clock(), self.sim.t_s
        steps = overruns = 0
        max_lag = 0.0
        while steps < n and not self.sim.done:
            wait = self._tick(steps, wall0)
            steps += 1
            if wait < 0.0:
                overruns, max_lag = overruns + 1, max(max_lag, -wait)
            await sleep(max(0.0, wait) if math.isfinite(self.speed_factor) else 0.0)
        return RunStats(self.sim.t_s - sim0, self._clock() - wall0, steps, overruns, max_lag,
                        self.sim.done)
