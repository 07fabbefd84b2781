"""The in-process SITL link in lockstep: a daemon slow to send stalls the step, never the run."""

from __future__ import annotations

import asyncio
import logging
from typing import Any

import pytest

from aerolearn.core.clock import LockstepClock
from aerolearn.core.errors import ConfigError, LinkError
from aerolearn.core.types import StartPose, VelocityCommand
from aerolearn.links.sim_link import SimLink, SimLinkConfig

START = StartPose(north_m=1.0, east_m=0.5, altitude_m=1.2)


async def _linked(cfg: SimLinkConfig) -> tuple[SimLink, LockstepClock, asyncio.Task[None]]:
    clock = LockstepClock()
    link = SimLink(cfg, clock, tick_hz=50.0, seed=3)
    await link.start_episode(START)
    return link, clock, asyncio.ensure_future(link.run())


async def test_a_stalled_daemon_is_a_warning_with_the_task_stacks_then_the_step(
        caplog: Any) -> None:
    link, clock, task = await _linked(SimLinkConfig(stall_warn_s=0.1))
    try:
        with caplog.at_level(logging.WARNING, logger="aerolearn.sim_link"):
            await asyncio.sleep(0.35)  # no setpoint for 3+ warning periods: still running
        assert not task.done()
        warnings = [r.getMessage() for r in caplog.records]
        assert len(warnings) >= 2 and all("no setpoint for" in w for w in warnings)
        # the stacks of the other tasks: here the "daemon" is this test, asleep
        assert "Stack for" in warnings[0] and "await asyncio.sleep(0.35)" in warnings[0]
        assert clock.now() == 0.0 and link.steps == 0  # time did not move without the daemon
        link.send(VelocityCommand(0.2, 0.0, 0.0, 0.0))
        await clock.sleep_until(0.02)
        assert link.steps == 1
    finally:
        task.cancel()


async def test_stall_limit_is_the_only_wall_clock_end_and_is_off_by_default() -> None:
    assert SimLinkConfig().stall_limit_s == 0.0
    link, _, task = await _linked(SimLinkConfig(stall_warn_s=0.1, stall_limit_s=0.2))
    with pytest.raises(LinkError, match="stall_limit_s"):
        await asyncio.wait_for(task, 5.0)
    assert link.steps == 0


def test_stall_settings_are_checked() -> None:
    with pytest.raises(ConfigError, match="stall_warn_s"):
        SimLinkConfig(stall_warn_s=0.0)
    with pytest.raises(ConfigError, match="stall_limit_s"):
        SimLinkConfig(stall_limit_s=-1.0)
