"""A real link with a simulated world beside it: the pad camera's truth for the SITL session.

On PX4 SIH (or the project's PX4-like emulation) the pad exists only in the pad camera
component (:mod:`sitl.endpoints.sih_camera`). :class:`PadTruthLink` wraps the real link
(MAVSDK) and adds what the in-process :class:`~aerolearn.links.sim_link.SimLink` gives a
SITL session, through the same duck-typed hooks the daemon already asks every link for:

* ``configure_episode(seed, pad)`` — remembered; once :meth:`start_episode` has the vehicle
  at its start, the camera is told that the episode begins (pad clock, camera noise seed,
  touchdown detector re-armed);
* ``truth()`` — the world truth the simulated pilot watches (``[gamepad] type =
  "sim_pilot"`` on a real link), ``truth_positions()`` for the record;
* ``end_episode()`` — the real link lands and disarms; the outcome recorded is the
  camera's touchdown from truth when it saw one, else whatever the real link returns;
* ``episode_done`` — with ``end_on_touchdown`` the episode ends at the truth touchdown
  (what SimLink does; PX4's land detector does not report ON_GROUND under offboard
  velocity control near the ground) or on the landed flag, not at the real link's own
  earlier end; otherwise the real link's own signal.

Everything else is the wrapped link's (``__getattr__``), so link-specific hooks keep working.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any, Literal

from aerolearn.core.clock import Clock
from aerolearn.core.config import check_choice, check_positive, check_range, check_unit_limit
from aerolearn.core.types import (
    LandingOutcome,
    StartPose,
    TargetState,
    VehicleState,
    VelocityCommand,
)
from aerolearn.links.base import Link
from aerolearn.links.mavlink_target import parse_udp_url
from sitl.endpoints.sih_channel import PadTruthClient
from sitl.state import TruthState

log = logging.getLogger("aerolearn.links.truth")


@dataclass(frozen=True)
class TruthConfig:
    """``[truth]``: where the simulated world's truth comes from on a non-sim link."""

    source: Literal["none", "pad_camera"] = "none"
    url: str = "udpout:127.0.0.1:14591"  # the pad camera's truth channel (--control)
    connect_timeout_s: float = 10.0  # wait this long for the first truth sample
    begin_timeout_s: float = 2.0  # the camera must confirm an episode start within this
    stale_s: float = 0.5  # truth older than this is not shown to the pilot
    outcome_wait_s: float = 1.0  # after landing, wait this long for the touchdown report
    end_on_touchdown: bool = True

    def __post_init__(self) -> None:
        check_choice("source", self.source, ("none", "pad_camera"))
        parse_udp_url(self.url, key="url")
        for key in ("connect_timeout_s", "begin_timeout_s", "stale_s", "outcome_wait_s"):
            check_positive(key, getattr(self, key))
            check_unit_limit(key, getattr(self, key))
        check_range("stale_s", self.stale_s, None, 5.0, "s; older truth is no view of the flight")


class EstimateErrors:
    """How far the flight stack's estimate (what the policy flies on) is from truth, over
    the ticks of one episode: horizontal velocity and heading. Running sums only."""

    def __init__(self) -> None:
        self.n = 0
        self.vel_sum = self.vel_max = self.yaw_sum = self.yaw_max = 0.0

    def add(self, v: VehicleState, truth: TruthState | None) -> None:
        if truth is None:
            return
        dv = math.hypot(v.vel_ned_mps[0] - truth.vel_ned_mps[0],
                        v.vel_ned_mps[1] - truth.vel_ned_mps[1])
        dy = abs(math.remainder(v.yaw_rad - truth.yaw_rad, math.tau))
        self.n += 1
        self.vel_sum, self.vel_max = self.vel_sum + dv, max(self.vel_max, dv)
        self.yaw_sum, self.yaw_max = self.yaw_sum + dy, max(self.yaw_max, dy)

    def __str__(self) -> str:
        n = max(self.n, 1)
        return (f"estimate vs truth over {self.n} ticks: horizontal velocity error mean "
                f"{self.vel_sum / n:.2f} m/s (max {self.vel_max:.2f}), heading error mean "
                f"{math.degrees(self.yaw_sum / n):.1f}° (max {math.degrees(self.yaw_max):.1f}°)")


class PadTruthLink:
    """``Link`` = a real link + the pad camera's truth (see the module docstring)."""

    def __init__(self, inner: Link, cfg: TruthConfig, clock: Clock) -> None:
        self.inner = inner
        self.cfg = cfg
        self.clock = clock
        self.name = f"{inner.name}+pad_camera"
        self.client = PadTruthClient(parse_udp_url(cfg.url, key="truth.url"), clock,
                                     stale_s=cfg.stale_s)
        self._seed = 0
        self._pad: Any = None
        self._flying = False
        self.truth_outcomes = 0  # episodes whose recorded outcome came from truth
        self.estimate_errors = EstimateErrors()  # the flight stack's estimate vs truth

    def __getattr__(self, name: str) -> Any:  # link-specific hooks of the wrapped link
        return getattr(self.inner, name)

    # -- the Link protocol --------------------------------------------------------------
    async def connect(self) -> None:
        await self.client.open(self.cfg.connect_timeout_s)
        try:
            await self.inner.connect()
        except BaseException:
            self.client.close()
            raise

    async def run(self) -> None:
        await self.inner.run()

    def configure_episode(self, *, seed: int, pad: Any) -> None:
        self._seed, self._pad = seed, pad
        configure = getattr(self.inner, "configure_episode", None)
        if configure is not None:
            configure(seed=seed, pad=pad)

    async def start_episode(self, start: StartPose | None) -> None:
        self._flying = False
        self.estimate_errors = EstimateErrors()
        await self.inner.start_episode(start)
        await self.client.begin(self._seed, self._pad, self.cfg.begin_timeout_s)
        self._flying = True

    def latest_vehicle(self) -> VehicleState | None:
        v = self.inner.latest_vehicle()
        if v is not None and self._flying:
            self.estimate_errors.add(v, self.client.truth())
        return v

    def latest_target(self) -> TargetState | None:
        return self.inner.latest_target()

    def send(self, cmd: VelocityCommand) -> None:
        self.inner.send(cmd)

    async def end_episode(self) -> LandingOutcome | None:
        self._flying = False
        if self.estimate_errors.n:
            log.info("%s: %s", self.name, self.estimate_errors)
        inner = await self.inner.end_episode()
        out = self.client.outcome
        t_end = self.clock.now() + self.cfg.outcome_wait_s
        while out is None and self.clock.now() < t_end:  # landed by the flight stack
            await self.clock.sleep_until(self.clock.now() + 0.05)
            out = self.client.outcome
        if out is None:
            return inner
        self.truth_outcomes += 1
        return out

    async def hold(self) -> None:
        await self.inner.hold()

    async def close(self) -> None:
        self.client.close()
        await self.inner.close()

    # -- the SITL hooks -----------------------------------------------------------------
    def truth(self) -> TruthState | None:
        """What the simulated pilot sees (None: no fresh truth, the pilot is 'blind')."""
        return self.client.truth()

    def truth_positions(self) -> tuple[tuple[float, float, float],
                                       tuple[float, float, float]] | None:
        t = self.client.truth()
        return None if t is None else (t.pos_ned_m, t.pad_pos_ned_m)

    @property
    def episode_done(self) -> bool | None:
        """With ``end_on_touchdown``: True at the truth touchdown, else None (the daemon then
        ends on the flight stack's landed state) — the wrapped link's own earlier end (a
        LAND handed over below some height) would take the touchdown out of the pilot's or
        the policy's hands. Without it: the wrapped link's signal."""
        if self.cfg.end_on_touchdown:
            return True if self._flying and self.client.outcome is not None else None
        inner = getattr(self.inner, "episode_done", None)
        return None if inner is None else bool(inner)

