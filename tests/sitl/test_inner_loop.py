"""The simulated autopilot tracks setpoints like PX4 offboard velocity mode / ROSFlight."""

from __future__ import annotations

import math

import pytest

from aerolearn.core.types import StartPose, VelocityCommand
from sitl.inner_loop import InnerLoopConfig, clamp_attitude, clamp_velocity
from sitl.sim import SimConfig, Simulator, WindConfig

CALM = WindConfig(mean_speed_mps=0.0, gust_std_mps=0.0, gust_std_vertical_mps=0.0)


START = StartPose(3.0, 3.0, 2.0, 0.4)


def calm_sim() -> Simulator:
    sim = Simulator(SimConfig(wind=CALM))
    sim.reset(seed=0, start=START)
    return sim


def heading_velocity(sim: Simulator) -> tuple[float, float]:
    tr = sim.truth()
    c, s = math.cos(tr.yaw_rad), math.sin(tr.yaw_rad)
    vn, ve, _ = tr.vel_ned_mps
    return (c * vn + s * ve, -s * vn + c * ve)


@pytest.mark.parametrize("axis", ["forward", "right"])
def test_one_mps_step_settles_within_two_seconds_with_small_overshoot(axis: str) -> None:
    sim = calm_sim()
    cmd = VelocityCommand(1.0, 0.0) if axis == "forward" else VelocityCommand(0.0, 1.0)
    sim.set_velocity_setpoint(cmd)
    samples = []
    for _ in range(2000):
        sim.step(0.002)
        v = heading_velocity(sim)[0 if axis == "forward" else 1]
        samples.append((sim.t_s, v))
    assert max(v for _, v in samples) < 1.2  # < 20 % overshoot
    assert all(abs(v - 1.0) < 0.05 for t, v in samples if t >= 2.0)  # settled (5 % band)
    assert abs(heading_velocity(sim)[1 if axis == "forward" else 0]) < 0.02  # no cross-talk


def test_altitude_hold_drift_under_five_cm_over_thirty_seconds() -> None:
    sim = calm_sim()
    sim.set_velocity_setpoint(VelocityCommand())
    z0 = sim.truth().pos_ned_m[2]
    worst = 0.0
    for _ in range(300):
        sim.step(0.1)
        worst = max(worst, abs(sim.truth().pos_ned_m[2] - z0))
    assert worst < 0.05


def test_vertical_speed_and_yaw_rate_are_tracked() -> None:
    sim = calm_sim()
    sim.set_velocity_setpoint(VelocityCommand(0.0, 0.0, -0.5, 0.5))
    sim.step(3.0)
    tr = sim.truth()
    assert tr.vel_ned_mps[2] == pytest.approx(-0.5, abs=0.02)
    assert tr.omega_frd_rad_s[2] == pytest.approx(0.5, abs=0.02)
    assert tr.yaw_rad == pytest.approx(0.4 + 1.5, abs=0.1)


def test_setpoints_are_clamped_to_the_configured_limits() -> None:
    cfg = InnerLoopConfig()
    f, r, d, y = clamp_velocity(cfg, 30.0, 40.0, 9.0, -9.0)
    assert math.hypot(f, r) == pytest.approx(cfg.max_speed_xy_mps) and f / r == pytest.approx(0.75)
    assert d == cfg.max_speed_down_mps and y == -cfg.max_yaw_rate_rad_s
    assert clamp_velocity(cfg, math.nan, 0.1, math.inf, 0.2) == (0.0, 0.1, 0.0, 0.2)
    assert clamp_attitude(cfg, 2.0, -2.0, 0.1, 1.5) == (cfg.max_tilt_rad, -cfg.max_tilt_rad,
                                                        0.1, 1.0)
    sim = calm_sim()
    sim.set_velocity_setpoint(VelocityCommand(10.0, 0.0, 0.0, 0.0))
    sim.step(6.0)
    assert heading_velocity(sim)[0] == pytest.approx(cfg.max_speed_xy_mps, abs=0.05)


def test_attitude_mode_tracks_roll_and_holds_with_hover_throttle() -> None:
    sim = calm_sim()
    sim.set_attitude_setpoint(0.0, 0.0, 0.0, sim.hover_throttle)
    sim.step(2.0)
    assert abs(sim.truth().vel_ned_mps[2]) < 0.05
    sim.set_attitude_setpoint(0.1, 0.0, 0.0, sim.hover_throttle / math.cos(0.1))
    sim.step(1.0)
    qw, qx, qy, qz = sim.truth().quat_wxyz
    roll = math.atan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
    assert roll == pytest.approx(0.1, abs=0.01)
    assert heading_velocity(sim)[1] > 0.3  # rolled right → accelerating right


def test_payload_change_is_rejected_by_the_integrators() -> None:
    sim = calm_sim()
    sim.set_velocity_setpoint(VelocityCommand())
    sim.step(1.0)
    sim.set_payload(0.2, (0.02, -0.01, 0.0))
    sim.step(1.0)
    dipped = sim.truth().pos_ned_m[2]
    sim.step(20.0)
    tr = sim.truth()
    # the heavier vehicle sinks until the velocity integrator has learnt the new hover
    # thrust: its final value is g Δm/m_nom, so ∫e dt = g Δm/m_nom / K_i (no position
    # loop in velocity mode)
    assert dipped > -2.0 + 0.1
    sink = 9.80665 * 0.2 / sim.vehicle.mass_kg / sim.cfg.inner_loop.vel_z_i
    assert tr.pos_ned_m[2] == pytest.approx(-2.0 + sink, abs=0.02)
    assert abs(tr.vel_ned_mps[2]) < 0.01 and math.hypot(*tr.omega_frd_rad_s) < 0.01
    assert math.hypot(tr.vel_ned_mps[0], tr.vel_ned_mps[1]) < 0.02


@pytest.mark.parametrize("yaw_rate", [0.3, 1.0])
def test_yaw_rate_step_rises_fast_with_small_overshoot(yaw_rate: float) -> None:
    # the heading setpoint follows a lagged rate reference (yaw_ref_tau_s): before, the
    # heading P term caught up the rate loop's lag as 27 % overshoot
    sim = calm_sim()
    sim.set_velocity_setpoint(VelocityCommand(0.0, 0.0, 0.0, yaw_rate))
    trace = []
    for _ in range(300):
        sim.step(0.01)
        trace.append((sim.t_s, sim.truth().omega_frd_rad_s[2]))
    assert next(t for t, r in trace if r >= 0.9 * yaw_rate) < 0.5
    assert max(r for _, r in trace) < 1.12 * yaw_rate
    assert trace[-1][1] == pytest.approx(yaw_rate, rel=0.02)
