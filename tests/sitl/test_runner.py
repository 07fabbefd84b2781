"""Lockstep episodes, the real-time pacer (with a fake clock: no timed assertions), the demo."""

from __future__ import annotations

import asyncio
import io

import numpy as np
import pytest

from aerolearn.core.errors import ConfigError
from aerolearn.core.types import StartPose, VelocityCommand
from aerolearn.gamepads.mapping import StickShape
from sitl.demo import run_demo
from sitl.pilot import PilotConfig, SimulatedPilot
from sitl.runner import RealTimeRunner, SimLike, fly_episode
from sitl.sim import SimConfig, Simulator

START = StartPose(north_m=-2.0, east_m=0.5, altitude_m=1.5, yaw_rad=0.3)


class FakeClock:
    """Wall clock that only moves when slept on (plus an optional cost per reading)."""

    def __init__(self, cost_s: float = 0.0) -> None:
        self.now_s, self.cost_s, self.slept_s = 0.0, cost_s, 0.0

    def __call__(self) -> float:
        self.now_s += self.cost_s
        return self.now_s

    def sleep(self, s: float) -> None:
        assert s >= 0.0
        self.now_s += s
        self.slept_s += s


def hovering_sim(max_episode_s: float = 60.0) -> Simulator:
    sim = Simulator(SimConfig(max_episode_s=max_episode_s))
    sim.reset(seed=0, start=START)
    return sim


@pytest.mark.parametrize("speed", [1.0, 5.0])
def test_runner_advances_sim_time_by_the_request_and_paces_by_the_factor(speed: float) -> None:
    sim, clock = hovering_sim(), FakeClock()
    stats = RealTimeRunner(sim, step_s=0.02, speed_factor=speed, clock=clock,
                           sleep=clock.sleep).run(2.0)
    assert stats.steps == 100 and not stats.done
    assert stats.sim_s == pytest.approx(2.0, abs=1e-6)
    assert sim.t_s == pytest.approx(2.0, abs=1e-6)
    assert clock.slept_s == pytest.approx(2.0 / speed, abs=1e-6)
    assert stats.overruns == 0


def test_runner_counts_overruns_and_never_skips_sim_time() -> None:
    sim, clock = hovering_sim(), FakeClock(cost_s=0.05)  # each reading costs > a step
    stats = RealTimeRunner(sim, step_s=0.02, clock=clock, sleep=clock.sleep).run(1.0)
    assert stats.steps == 50 and stats.overruns == 50
    assert stats.max_lag_s > 0.0 and clock.slept_s == 0.0
    assert stats.sim_s == pytest.approx(1.0, abs=1e-6)


def test_runner_stops_when_the_episode_is_done() -> None:
    sim, clock = hovering_sim(max_episode_s=0.5), FakeClock()
    stats = RealTimeRunner(sim, step_s=0.02, speed_factor=10.0, clock=clock,
                           sleep=clock.sleep).run()
    assert stats.done and sim.done
    assert stats.sim_s == pytest.approx(0.5, abs=0.021)


def test_runner_calls_the_controller_hook_every_step() -> None:
    sim, clock, calls = hovering_sim(), FakeClock(), []

    def hook(s: SimLike) -> None:
        calls.append(s.t_s)
        s.set_velocity_setpoint(VelocityCommand(forward_mps=0.3))

    RealTimeRunner(sim, on_step=hook, clock=clock, sleep=clock.sleep).run(1.0)
    assert len(calls) == 50
    assert sim.truth().vel_ned_mps[0] > 0.1  # the hook's setpoint was flown


async def test_async_runner_yields_and_paces() -> None:
    sim, clock = hovering_sim(), FakeClock()
    waits: list[float] = []

    async def fake_sleep(s: float) -> None:
        waits.append(s)
        clock.sleep(s)
        await asyncio.sleep(0)

    stats = await RealTimeRunner(sim, speed_factor=2.0, clock=clock).run_async(1.0, fake_sleep)
    assert stats.steps == 50 and len(waits) == 50
    assert sum(waits) == pytest.approx(0.5, abs=1e-6)


def test_runner_rejects_bad_settings() -> None:
    with pytest.raises(ConfigError, match="speed_factor"):
        RealTimeRunner(hovering_sim(), speed_factor=0.0)


def test_fly_episode_records_the_whole_flight() -> None:
    shape = StickShape()
    sim = Simulator(SimConfig())
    res = fly_episode(sim, SimulatedPilot(PilotConfig(), shape), shape, START, seed=4)
    assert res.outcome is not None and res.ticks == len(res.t_s) > 10
    assert res.vehicle_pos_ned_m.shape == (res.ticks, 3) and res.command.shape == (res.ticks, 4)
    assert res.human.all() and res.interventions == 0
    assert np.all(np.diff(res.t_s) > 0)
    assert res.vehicle_pos_ned_m[0] == pytest.approx([-2.0, 0.5, -1.5], abs=0.05)
    assert np.abs(res.command[:, :2]).max() <= shape.max_horizontal_mps + 1e-9


def test_demo_prints_a_row_per_landing_and_a_summary() -> None:
    out = io.StringIO()
    outcomes = run_demo(seed=1, n=2, out=out)
    lines = out.getvalue().splitlines()
    assert len(outcomes) == 4
    assert lines[0].startswith("pad") and "r cm" in lines[0]
    assert sum(line.startswith("static") for line in lines) == 2 + 1  # rows + summary
    assert sum(line.startswith("moving") for line in lines) == 2 + 1
    assert "on the pad" in lines[-1]
