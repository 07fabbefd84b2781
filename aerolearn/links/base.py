"""The flight-stack link interface: what the daemon needs from PX4, ArduPilot, ROSFlight or SITL.

Every method that talks to the vehicle has its own timeout; ``send`` never blocks: it only
stores the newest setpoint, which the link's own ``run`` task streams at its rate. The
tick therefore never waits on the network.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Protocol

from aerolearn.core.errors import LinkError
from aerolearn.core.types import (
    LandingOutcome,
    StartPose,
    TargetState,
    VehicleState,
    VelocityCommand,
)


class Link(Protocol):
    """A connection to one vehicle's flight stack."""

    name: str

    async def connect(self) -> None:
        """Open the connection and wait (bounded) until the vehicle is seen and healthy."""
        ...

    async def run(self) -> None:
        """Long-running: telemetry intake and setpoint streaming, until cancelled."""
        ...

    async def start_episode(self, start: StartPose | None) -> None:
        """Arm, take off to (or fly to) ``start`` — or attach if already flying — and enter
        offboard/guided velocity control with a zero setpoint."""
        ...

    def latest_vehicle(self) -> VehicleState | None:
        """Newest vehicle state, or None before the first one."""
        ...

    def latest_target(self) -> TargetState | None:
        """Newest pad measurement, or None if the link does not provide one."""
        ...

    def send(self, cmd: VelocityCommand) -> None:
        """Set the body-velocity setpoint to stream; returns at once."""
        ...

    async def end_episode(self) -> LandingOutcome | None:
        """Finish the episode (land, disarm); the outcome if the link can tell it."""
        ...

    async def hold(self) -> None:
        """Failsafe: stop offboard and make the flight stack hold position (or land)."""
        ...

    async def close(self) -> None:
        """Release the connection; safe to call twice."""
        ...


class TargetSource(Protocol):
    """Where the pad estimate comes from when the link itself does not carry it."""

    name: str

    def latest_target(self) -> TargetState | None:
        """Newest pad measurement, or None."""
        ...


async def wait_for(origin: str, cond: Callable[[], bool], timeout_s: float, what: str,
                   poll_s: float = 0.02, detail: Callable[[], str] | None = None) -> None:
    """Poll ``cond`` until it holds; LinkError("``what`` within ``timeout_s`` s") if not,
    with ``detail()`` (the state that kept ``cond`` false) appended when given."""
    try:
        async with asyncio.timeout(timeout_s):
            while not cond():
                await asyncio.sleep(poll_s)
    except TimeoutError:
        why = f" ({detail()})" if detail is not None else ""
        raise LinkError(origin, f"{what} within {timeout_s} s{why}") from None
