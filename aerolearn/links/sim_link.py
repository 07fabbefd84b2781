"""In-process SITL link: the daemon flies :class:`sitl.sim.Simulator` directly.

Two pacings, one code path:

* **lockstep** — the simulator advances one control tick each time the daemon has sent the
  setpoint for the current tick, then moves the shared :class:`LockstepClock` forward. The
  whole session is deterministic by seed and runs as fast as the CPU allows. Nothing here
  depends on the wall clock: a daemon that is slow to send (a loaded machine, a training
  run beside it) only delays the step. A stall of ``stall_warn_s`` of wall time is logged
  with the stack of every task; only ``stall_limit_s`` (0 = never) ends the run.
* **realtime** — the simulator is stepped against the wall clock (``RealClock``) and the
  daemon's tick samples whatever telemetry is newest, as on hardware.
"""

from __future__ import annotations

import asyncio
import io
import logging
from dataclasses import dataclass, field, replace
from typing import Literal

from aerolearn.core.clock import Clock, LockstepClock
from aerolearn.core.config import check_positive, check_range
from aerolearn.core.errors import LinkError
from aerolearn.core.types import (
    HOLD,
    LandingOutcome,
    StartPose,
    TargetState,
    VehicleState,
    VelocityCommand,
)
from sitl.sim import PadConfig, SimConfig, Simulator

log = logging.getLogger("aerolearn.sim_link")


@dataclass(frozen=True)
class SimLinkConfig:
    """``[link]`` table for ``type = "sim"``."""

    pacing: Literal["lockstep", "realtime"] = "lockstep"
    stall_warn_s: float = 30.0  # lockstep: no setpoint this long (wall) → warning + task stacks
    stall_limit_s: float = 0.0  # lockstep: no setpoint this long (wall) → LinkError; 0 = never
    realtime_step_s: float = 0.004  # simulator step in realtime pacing
    warmup_s: float = 0.2  # hover this long after reset so every sensor has delivered once
    sim: SimConfig = field(default_factory=SimConfig)

    def __post_init__(self) -> None:
        check_range("stall_warn_s", self.stall_warn_s, 0.1, 3600.0, "s of wall time")
        check_range("stall_limit_s", self.stall_limit_s, 0.0, 86400.0, "s of wall time; 0: never")
        check_positive("realtime_step_s", self.realtime_step_s)
        check_range("realtime_step_s", self.realtime_step_s, None, 0.1,
                    "s; coarser steps make the paced SITL jumpy")
        check_range("warmup_s", self.warmup_s, 0.0, 5.0)


class SimLink:
    """Link to an in-process Simulator (see module docstring)."""

    name = "sim"

    def __init__(self, cfg: SimLinkConfig, clock: Clock, *, tick_hz: float, seed: int) -> None:
        self.cfg = cfg
        self.clock = clock
        self.sim = Simulator(cfg.sim)
        self._dt_s = 1.0 / tick_hz
        self._seed = seed
        self._episode_seed = seed
        self._pad: PadConfig | None = None
        self._active = False
        self._sent = asyncio.Event()
        self._setpoint: VelocityCommand = HOLD
        self._t_offset_s = 0.0  # sim time restarts each episode; the link clock does not
        self.steps = 0

    # -- episode control -----------------------------------------------------------------
    def configure_episode(self, *, seed: int, pad: PadConfig | None) -> None:
        """Seed and pad of the next :meth:`start_episode` (SITL only)."""
        self._episode_seed = seed
        self._pad = pad

    async def connect(self) -> None:
        return None

    async def start_episode(self, start: StartPose | None) -> None:
        if start is None:
            raise LinkError(self.name, "the SITL link needs a start pose for every episode")
        self.sim.reset(seed=self._episode_seed, start=start, pad=self._pad)
        self.sim.set_velocity_setpoint(HOLD)
        self.sim.step(self.cfg.warmup_s)  # like a vehicle already hovering at the start
        self._t_offset_s = self.clock.now() - self.sim.t_s
        self._setpoint = HOLD
        self._sent.clear()
        self._active = True

    async def end_episode(self) -> LandingOutcome | None:
        self._active = False
        return self.sim.outcome

    async def hold(self) -> None:
        self._setpoint = HOLD

    async def close(self) -> None:
        self._active = False

    # -- data path -------------------------------------------------------------------------
    def send(self, cmd: VelocityCommand) -> None:
        self._setpoint = cmd
        self._sent.set()

    def latest_vehicle(self) -> VehicleState | None:
        if not self._active and self.sim.outcome is None:
            return None
        v = self.sim.vehicle_state()
        return replace(v, t_s=v.t_s + self._t_offset_s)

    def latest_target(self) -> TargetState | None:
        tgt = self.sim.target_state()
        if tgt is None:
            return None
        return TargetState(tgt.t_s + self._t_offset_s, tgt.pad_rel_heading_m, tgt.valid)

    def truth_positions(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Ground truth for the record: vehicle and pad-centre positions, NED metres."""
        t = self.sim.truth()
        return t.pos_ned_m, t.pad_pos_ned_m

    @property
    def episode_done(self) -> bool:
        return self.sim.done

    async def run(self) -> None:
        """Step the simulator, lockstep or paced, until cancelled."""
        if self.cfg.pacing == "lockstep":
            await self._run_lockstep()
        else:
            await self._run_realtime()

    async def _run_lockstep(self) -> None:
        clock = self.clock
        if not isinstance(clock, LockstepClock):
            raise LinkError(self.name, "lockstep pacing needs a LockstepClock")
        while True:
            self._sent.clear()
            await self._await_setpoint()
            if self._active and not self.sim.done:
                self.sim.set_velocity_setpoint(self._setpoint)
                self.sim.step(self._dt_s)
                self.steps += 1
            clock.advance_to(clock.now() + self._dt_s)

    async def _await_setpoint(self) -> None:
        """Wait for the daemon's next setpoint however long it takes (the wall clock has no
        say in lockstep); a long stall while an episode is active is logged, not fatal."""
        stalled_s = 0.0
        while True:
            try:
                async with asyncio.timeout(self.cfg.stall_warn_s):
                    await self._sent.wait()
                return
            except TimeoutError:
                if not self._active:
                    stalled_s = 0.0
                    continue
                stalled_s += self.cfg.stall_warn_s
                limit = self.cfg.stall_limit_s
                if limit and stalled_s >= limit:
                    raise LinkError(self.name, f"lockstep: no setpoint for {stalled_s:.0f} s "
                                    f"of wall time (stall_limit_s = {limit})") from None
                log.warning("lockstep: no setpoint for %.1f s of wall time at t = %.3f s; "
                            "still waiting. Tasks:\n%s", stalled_s, self.clock.now(),
                            task_stacks())

    async def _run_realtime(self) -> None:
        step = self.cfg.realtime_step_s
        t_next = self.clock.now()
        while True:
            t_next += step
            await self.clock.sleep_until(t_next)
            if self._active and not self.sim.done:
                self.sim.set_velocity_setpoint(self._setpoint)
                self.sim.step(step)
                self.steps += 1


def task_stacks() -> str:
    """The stack of every other task of the running loop (what a stalled lockstep run is
    waiting on: which task holds the loop, or which await never returns)."""
    out = io.StringIO()
    me = asyncio.current_task()
    for task in asyncio.all_tasks():
        if task is not me:
            task.print_stack(limit=8, file=out)
    return out.getvalue()
