"""Contact and episode-end integrity: side impacts on the pad, the frozen state after an end,
and ``step`` refusing a bad dt without touching the state — scalar and batched alike."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aerolearn.core.types import StartPose, VelocityCommand
from sitl.batched import BatchedSim
from sitl.physics.dynamics import rotation
from sitl.sim import SimConfig, Simulator, WindConfig

CALM = WindConfig(mean_speed_mps=0.0, gust_std_mps=0.0, gust_std_vertical_mps=0.0)
LOW_WEST = StartPose(-1.2, 0.0, 0.16)  # feet 4 cm above the floor, 6 cm below the pad top
INTO_SIDE = VelocityCommand(0.8, 0.0, 0.0, 0.0)


def fly(sim: Simulator, cmd: VelocityCommand, max_s: float = 10.0) -> None:
    sim.set_velocity_setpoint(cmd)
    for _ in range(int(max_s / 0.02)):
        if sim.done:
            return
        sim.step(0.02)


def test_running_into_the_pad_side_is_a_collision_not_a_landing() -> None:
    sim = Simulator(SimConfig(wind=CALM))
    sim.reset(seed=0, start=LOW_WEST)
    fly(sim, INTO_SIDE)
    out, tr = sim.outcome, sim.truth()
    assert out is not None and out.reason == "pad_side_collision"
    assert not out.landed and not tr.landed and not sim.vehicle_state().landed
    # the front feet are inside the pad square, below its top: they hit its west face
    half, top = 0.5 * sim.cfg.pad.size_m, sim.cfg.pad.height_m
    rot = rotation(*tr.quat_wxyz)
    front = [(tr.pos_ned_m[0] + rot[0] * x + rot[1] * y + rot[2] * z,
              -(tr.pos_ned_m[2] + rot[6] * x + rot[7] * y + rot[8] * z))
             for x, y, z in sim._plant.feet_frd_m if x > 0]
    assert all(-half <= n < -half + 0.05 and h < top for n, h in front)
    assert out.touchdown_speed_mps == pytest.approx(0.8, abs=0.1)  # the impact speed


def test_coming_down_onto_the_pad_edge_is_still_a_touchdown() -> None:
    sim = Simulator(SimConfig(wind=CALM))
    sim.reset(seed=0, start=StartPose(-0.45, 0.0, 1.0))  # CG just inside the west edge
    fly(sim, VelocityCommand(0.0, 0.0, 0.5, 0.0))
    out = sim.outcome
    assert out is not None and out.reason == "touchdown" and out.landed and out.on_pad


def test_after_a_crash_the_frozen_vehicle_is_at_rest() -> None:
    sim = Simulator(SimConfig(wind=CALM))
    sim.reset(seed=0, start=StartPose(3.0, 3.0, 2.0))
    sim.set_attitude_setpoint(0.0, 0.0, 0.0, 0.0)  # motors to idle: it falls
    for _ in range(200):
        if sim.done:
            break
        sim.step(0.02)
    out = sim.outcome
    assert out is not None and out.reason == "crash" and out.touchdown_speed_mps > 2.5
    for _ in range(3):  # the outcome stays, the state stays at rest
        tr = sim.truth()
        assert tr.vel_ned_mps == (0.0, 0.0, 0.0) and tr.omega_frd_rad_s == (0.0, 0.0, 0.0)
        sim.step(0.5)
    assert sim.truth().pos_ned_m == tr.pos_ned_m
    accel = sim.imu().accel_frd_mps2  # resting on the floor: the reaction to gravity
    assert math.hypot(*accel) == pytest.approx(9.80665, abs=0.1)


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan, -0.02, "0.02", None])
def test_step_refuses_a_bad_dt_before_touching_the_state(bad: object) -> None:
    sim = Simulator(SimConfig(wind=CALM))
    sim.reset(seed=0, start=StartPose(0.0, 0.0, 1.0))
    sim.step(0.1)
    before, t0 = sim.truth(), sim.t_s
    with pytest.raises(ValueError, match="dt_s"):
        sim.step(bad)  # type: ignore[arg-type]
    assert sim.truth() == before and sim.t_s == t0
    sim.step(0.02)  # and the simulator works on
    assert sim.t_s == pytest.approx(t0 + 0.02)
    sim.step(0.0)  # zero is a no-op
    assert sim.t_s == pytest.approx(t0 + 0.02)
    batch = BatchedSim(SimConfig(wind=CALM), n=2)
    batch.step(0.02)
    state = batch.state.copy()
    with pytest.raises(ValueError, match="dt_s"):
        batch.step(bad)  # type: ignore[arg-type]
    np.testing.assert_array_equal(batch.state, state)
    batch.step(0.02)
    assert batch.t_s == pytest.approx(0.04)


def test_batched_classifies_side_impacts_and_crash_rest_like_the_scalar_sim() -> None:
    cfg = SimConfig(wind=CALM)
    starts = [LOW_WEST, StartPose(0.1, 0.0, 1.0), StartPose(3.0, 3.0, 2.0)]
    cmds = [(0.8, 0.0, 0.0, 0.0), (0.0, 0.0, 0.5, 0.0), (0.0, 0.0, 0.0, 0.0)]
    batch = BatchedSim(cfg, n=3)
    batch.reset(seed=0, starts=starts)
    batch.set_velocity_setpoints(np.array(cmds))
    sims = []
    for st, c in zip(starts, cmds, strict=True):
        sim = Simulator(cfg)
        sim.reset(seed=0, start=st)
        sim.set_velocity_setpoint(VelocityCommand(*c))
        sims.append(sim)
    for _ in range(250):
        batch.step(0.02)
        for sim in sims:
            sim.step(0.02)
    reasons = [o.reason if o else None for o in batch.outcomes()]
    assert reasons == [s.outcome.reason if s.outcome else None for s in sims]
    assert reasons[:2] == ["pad_side_collision", "touchdown"]
    np.testing.assert_allclose(batch.state, np.array([s._s for s in sims]), atol=1e-9)
    assert np.all(batch.state[:2, 3:6] == 0.0) and np.all(batch.state[:2, 10:13] == 0.0)
