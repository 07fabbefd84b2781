"""Simulator contract: reset/step/outcome, pad and contact, sensors, determinism."""

from __future__ import annotations

import math
import statistics

import pytest

from aerolearn.core.types import StartPose, VelocityCommand
from sitl.sim import PadConfig, SensorConfig, SimConfig, Simulator, WindConfig

CALM = WindConfig(mean_speed_mps=0.0, gust_std_mps=0.0, gust_std_vertical_mps=0.0)
DESCEND = VelocityCommand(0.0, 0.0, 0.5, 0.0)


def fly(sim: Simulator, cmd: VelocityCommand, max_s: float = 30.0, dt: float = 0.02) -> None:
    sim.set_velocity_setpoint(cmd)
    for _ in range(int(max_s / dt)):
        if sim.done:
            return
        sim.step(dt)


def test_reset_is_a_trimmed_hover() -> None:
    sim = Simulator(SimConfig(wind=CALM))
    tr = sim.reset(seed=1, start=StartPose(1.0, -2.0, 1.5, 0.7))
    assert tr.pos_ned_m == (1.0, -2.0, -1.5) and tr.vel_ned_mps == (0.0, 0.0, 0.0)
    assert tr.yaw_rad == pytest.approx(0.7) and tr.altitude_m == pytest.approx(1.5)
    assert tr.rotor_speed_rad_s[0] == pytest.approx(sim.vehicle.hover_omega_rad_s, rel=1e-3)
    assert not sim.done and sim.t_s == 0.0 and sim.outcome is None
    sim.step(1.0)
    assert math.dist(sim.truth().pos_ned_m, tr.pos_ned_m) < 1e-3


def test_step_uses_whole_physics_steps_and_carries_the_remainder() -> None:
    sim = Simulator()
    for _ in range(3):
        sim.step(0.0015)  # less than one 2 ms step each
    assert sim.t_s == pytest.approx(0.004)
    with pytest.raises(ValueError):
        sim.step(-1.0)


def test_touchdown_on_the_pad() -> None:
    sim = Simulator(SimConfig(wind=CALM))
    sim.reset(seed=0, start=StartPose(0.1, -0.05, 1.5))
    fly(sim, DESCEND)
    out = sim.outcome
    assert out is not None and out.reason == "touchdown" and out.landed
    assert out.on_pad and out.in_base_square
    assert out.x_m == pytest.approx(0.1, abs=0.01) and out.y_m == pytest.approx(-0.05, abs=0.01)
    assert out.r_m == pytest.approx(math.hypot(out.x_m, out.y_m))
    assert out.touchdown_speed_mps == pytest.approx(0.5, abs=0.05)
    tr = sim.truth()
    # landing gear rests on the pad top: CG = gear depth above it
    assert tr.altitude_m == pytest.approx(sim.vehicle.gear_depth_m, abs=0.01)
    assert tr.landed and sim.vehicle_state().landed


def test_touchdown_on_the_floor_next_to_the_pad() -> None:
    sim = Simulator(SimConfig(wind=CALM))
    sim.reset(seed=0, start=StartPose(1.5, 0.0, 1.5))
    fly(sim, DESCEND)
    out = sim.outcome
    assert out is not None and out.reason == "touchdown" and out.landed and not out.on_pad
    assert out.x_m == pytest.approx(1.5, abs=0.01)
    assert sim.truth().pos_ned_m[2] == pytest.approx(-sim.vehicle.gear_depth_m, abs=0.01)


def test_fast_touchdown_is_a_crash() -> None:
    sim = Simulator(SimConfig(wind=CALM))
    sim.reset(seed=0, start=StartPose(0.0, 0.0, 3.0))
    sim.set_attitude_setpoint(0.0, 0.0, 0.0, 0.0)  # cut the throttle
    sim.step(5.0)
    out = sim.outcome
    assert out is not None and out.reason == "crash" and not out.landed
    assert out.touchdown_speed_mps > 2.5


def test_moving_pad_carries_the_landed_vehicle() -> None:
    pad = PadConfig(motion="line", speed_mps=0.25, heading_rad=math.pi / 2)
    sim = Simulator(SimConfig(wind=CALM, pad=pad))
    sim.reset(seed=0, start=StartPose(0.0, 0.0, 0.8))
    fly(sim, VelocityCommand(0.0, 0.25, 0.5, 0.0))
    assert sim.outcome is not None and sim.outcome.on_pad and sim.outcome.landed
    before, outcome = sim.truth(), sim.outcome
    sim.step(2.0)
    after = sim.truth()
    assert after.pos_ned_m[1] - before.pos_ned_m[1] == pytest.approx(0.5, abs=1e-6)
    assert after.vel_ned_mps[1] == pytest.approx(0.25) and after.landed
    assert after.pad_pos_ned_m[1] - after.pos_ned_m[1] == pytest.approx(
        before.pad_pos_ned_m[1] - before.pos_ned_m[1])
    assert sim.outcome is outcome  # frozen after the end


def test_waypoint_pad_follows_its_path() -> None:
    pad = PadConfig(motion="waypoints", speed_mps=1.0, waypoints_ne_m=((2.0, 0.0), (2.0, 2.0)))
    sim = Simulator(SimConfig(wind=CALM, pad=pad))
    sim.reset(seed=0, start=StartPose(-3.0, -3.0, 2.0))
    sim.step(3.0)
    assert sim.truth().pad_pos_ned_m[:2] == pytest.approx((2.0, 1.0))
    assert sim.truth().pad_vel_ned_mps[:2] == pytest.approx((0.0, 1.0))
    sim.step(3.0)
    assert sim.truth().pad_pos_ned_m[:2] == pytest.approx((2.0, 2.0))  # stopped at the end


def test_geofence_and_timeout_end_the_episode() -> None:
    sim = Simulator(SimConfig(wind=CALM, geofence_half_m=2.0))
    sim.reset(seed=0, start=StartPose(0.0, 0.0, 2.0))
    fly(sim, VelocityCommand(2.0, 0.0, 0.0, 0.0))
    assert sim.outcome is not None and sim.outcome.reason == "geofence"
    assert not sim.outcome.landed and math.isnan(sim.outcome.touchdown_speed_mps)
    sim = Simulator(SimConfig(wind=CALM, max_episode_s=1.0))
    sim.reset(seed=0, start=StartPose(0.0, 0.0, 2.0))
    sim.step(5.0)
    assert sim.outcome is not None and sim.outcome.reason == "timeout"
    assert sim.outcome.duration_s == pytest.approx(1.0)


def test_start_inside_the_surface_is_refused() -> None:
    with pytest.raises(ValueError, match="landing gear"):
        Simulator().reset(seed=0, start=StartPose(0.0, 0.0, 0.15))


def test_surface_height_is_pad_top_inside_the_square() -> None:
    sim = Simulator(SimConfig(pad=PadConfig(start_ne_m=(1.0, 1.0), size_m=1.0, height_m=0.2)))
    sim.reset(seed=0, start=StartPose(0.0, 0.0, 1.0))
    assert sim.surface_height_m(1.4, 0.6) == 0.2
    assert sim.surface_height_m(1.6, 1.0) == 0.0
    assert sim.truth().pad_rel_heading_m == pytest.approx((1.0, 1.0, 0.8))


def run_trace(seed: int, read_sensors: bool) -> list[tuple[float, ...]]:
    sim = Simulator()
    sim.reset(seed=seed, start=StartPose(-1.0, 2.0, 1.5, 0.3))
    sim.set_velocity_setpoint(VelocityCommand(0.3, -0.2, 0.1, 0.2))
    out: list[tuple[float, ...]] = []
    for _ in range(100):
        sim.step(0.02)
        if read_sensors:
            sim.vehicle_state(), sim.target_state(), sim.imu()
        out.append(sim.truth().pos_ned_m + sim.vehicle_state().pos_ned_m)
    return out


def test_same_seed_same_trajectory_different_seed_differs() -> None:
    a = run_trace(7, read_sensors=True)
    assert a == run_trace(7, read_sensors=False)  # reading sensors never changes anything
    assert a != run_trace(8, read_sensors=True)


def test_target_measurement_latency() -> None:
    sim = Simulator(SimConfig(sensors=SensorConfig(target_dropout_prob=0.0)))
    sim.reset(seed=2, start=StartPose(1.0, 1.0, 1.5))
    assert sim.target_state() is None  # first frame still in flight
    sim.step(0.048)
    assert sim.target_state() is None
    sim.step(0.002)
    first = sim.target_state()
    assert first is not None and first.t_s == 0.0 and first.valid
    sim.step(0.5)
    ts = sim.target_state()
    assert ts is not None and 0.05 <= sim.t_s - ts.t_s <= 0.05 + 1 / 30 + 0.002


def test_target_measurement_staleness_dropouts_and_noise() -> None:
    sensors = SensorConfig(target_dropout_prob=0.3, target_latency_s=0.05, target_hz=30.0)
    sim = Simulator(SimConfig(sensors=sensors))
    sim.reset(seed=2, start=StartPose(1.0, 1.0, 1.5))
    sim.step(0.2)
    captures = set()
    for _ in range(3000):
        sim.step(0.01)
        ts = sim.target_state()
        assert ts is not None and sim.t_s - ts.t_s >= 0.05 - 1e-9
        captures.add(ts.t_s)
    frames = sim.t_s * 30.0
    assert len(captures) / frames == pytest.approx(0.7, abs=0.05)
    truth, last = sim.truth().pad_rel_heading_m, sim.target_state()
    assert last is not None and last.pad_rel_heading_m == pytest.approx(truth, abs=0.15)


def test_vehicle_state_is_mocap_with_small_noise() -> None:
    sim = Simulator(SimConfig(wind=CALM))
    sim.reset(seed=4, start=StartPose(0.0, 3.0, 1.2))
    errs, alt_errs, ups = [], [], []
    for _ in range(400):
        sim.step(0.01)
        vs, tr = sim.vehicle_state(), sim.truth()
        assert tr.t_s - vs.t_s < 0.0101
        errs.append(vs.pos_ned_m[0] - tr.pos_ned_m[0])
        alt_errs.append(vs.altitude_m - tr.altitude_m)
        ups.append(vs.accel_up_mps2)
    c = sim.cfg.sensors
    assert statistics.pstdev(errs) == pytest.approx(c.mocap_pos_noise_m, rel=0.25)
    assert statistics.pstdev(alt_errs) == pytest.approx(c.altitude_noise_m, rel=0.3)
    assert abs(statistics.fmean(ups)) < 0.05  # hovering: no vertical acceleration


def test_imu_reads_specific_force_and_rates() -> None:
    quiet = SensorConfig(imu_accel_noise_mps2=0.0, imu_gyro_noise_rad_s=0.0,
                         imu_accel_bias_mps2=0.0, imu_gyro_bias_rad_s=0.0)
    sim = Simulator(SimConfig(wind=CALM, sensors=quiet))
    sim.reset(seed=0, start=StartPose(2.0, 2.0, 2.0))
    imu = sim.imu()
    assert imu.accel_frd_mps2 == pytest.approx((0.0, 0.0, -9.80665), abs=1e-6)
    sim.set_velocity_setpoint(VelocityCommand(0.0, 0.0, 0.0, 0.8))
    sim.step(2.0)
    assert sim.imu().gyro_frd_rad_s[2] == pytest.approx(0.8, abs=0.02)
