"""REEF velocity/altitude layer: output mapping and loops (pure) and tracking in the real SITL."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pytest

from aerolearn.control import ControlInput
from aerolearn.control.pidcore import PidGains
from aerolearn.control.reef import (
    AdaptiveAugment,
    MracAxisModel,
    ReefConfig,
    ReefVelocityController,
    hover_throttle_for,
)
from aerolearn.core.errors import ConfigError
from aerolearn.core.types import StartPose, VelocityCommand
from sitl.sim import PadConfig, SimConfig, Simulator

HOLD = VelocityCommand()


def test_defaults_are_the_design_gains() -> None:
    c = ReefConfig()
    assert (c.u.kp, c.u.ki, c.u.kd) == (0.3, 0.025, 0.0)
    assert (c.v.kp, c.v.ki, c.v.kd) == (0.34, 0.03, 0.005)
    assert (c.w.kp, c.w.ki, c.w.kd) == (0.6, 0.2, 0.0)
    assert (c.altitude.kp, c.altitude.ki, c.altitude.kd) == (0.75, 0.05, 0.0)
    assert (c.yaw.kp, c.yaw.ki, c.yaw.kd) == (0.7, 0.08, 0.01)
    assert all(g.tau_s == 0.15 for g in (c.u, c.v, c.w, c.altitude, c.yaw))
    assert c.max_roll_rad == c.max_pitch_rad == 0.25


def test_at_rest_on_setpoint_it_commands_level_hover_throttle() -> None:
    ctrl = ReefVelocityController(ReefConfig(hover_throttle=0.37))
    out = ctrl.update(HOLD, (0.0, 0.0, 0.0), 1.5, 0.01)
    assert (out.roll_rad, out.pitch_rad, out.yaw_rate_rad_s) == (0.0, 0.0, 0.0)
    assert out.throttle == pytest.approx(0.37)


def test_signs_forward_is_nose_down_right_is_roll_right_down_is_less_throttle() -> None:
    ctrl = ReefVelocityController(ReefConfig(hover_throttle=0.4))
    out = ctrl.update(VelocityCommand(0.2, 0.2, 0.2, 0.0), (0.0, 0.0, 0.0), 1.5, 0.01)
    assert out.pitch_rad < 0.0 and out.roll_rad > 0.0 and out.throttle < 0.4


def test_tilt_and_throttle_are_clamped() -> None:
    ctrl = ReefVelocityController(ReefConfig(hover_throttle=0.4))
    out = ctrl.update(VelocityCommand(5.0, -5.0, -5.0, 0.0), (0.0, 0.0, 2.0), 1.5, 0.01)
    assert out.pitch_rad == -0.25 and out.roll_rad == -0.25
    assert out.throttle == 1.0  # climbing hard while sinking fast
    out = ctrl.update(VelocityCommand(0.0, 0.0, 5.0, 0.0), (0.0, 0.0, -3.0), 1.5, 0.01)
    assert out.throttle == 0.0


def test_yaw_loop_holds_heading_across_the_wrap() -> None:
    ctrl = ReefVelocityController()
    ctrl.update(HOLD, (0.0, 0.0, 0.0), 1.0, 0.01, yaw_rad=math.pi - 0.02)
    out = ctrl.update(HOLD, (0.0, 0.0, 0.0), 1.0, 0.01, yaw_rad=-math.pi + 0.08)  # +0.1 rad
    assert -0.1 < out.yaw_rate_rad_s < -0.05  # kp * error plus a small derivative term
    no_yaw = ReefVelocityController().update(VelocityCommand(0, 0, 0, 0.3), (0, 0, 0), 1.0, 0.01)
    assert no_yaw.yaw_rate_rad_s == 0.3  # passes through without a yaw measurement


def test_altitude_setpoint_integrates_the_vertical_command() -> None:
    ctrl = ReefVelocityController()
    for _ in range(100):  # 1 s at 0.3 m/s down, vehicle not moving
        ctrl.update(VelocityCommand(0.0, 0.0, 0.3, 0.0), (0.0, 0.0, 0.0), 2.0, 0.01)
    assert ctrl.alt_sp_m == pytest.approx(1.7, abs=1e-6)
    for _ in range(500):  # the reference cannot run away from the vehicle
        ctrl.update(VelocityCommand(0.0, 0.0, 0.3, 0.0), (0.0, 0.0, 0.0), 2.0, 0.01)
    assert ctrl.alt_sp_m == pytest.approx(2.0 - ReefConfig().altitude_lead_m)


@pytest.mark.parametrize("model", [MracAxisModel((0.35, 5.5), (0.33,)),
                                   MracAxisModel((0.09, 2.5, 8.0), (0.085, 6.0)),
                                   MracAxisModel((2.0,), ())])
def test_reference_model_has_unity_dc_gain(model: MracAxisModel) -> None:
    ad = AdaptiveAugment(MracAxisModel(model.poles_rad_s, model.zeros_rad_s, gamma=0.0))
    ad.output(0.0, 0.0)
    for _ in range(20000):
        ad.adapt(1.0, 0.0, 0.0, 0.01)
    assert float(ad._cm @ ad.x_m) == pytest.approx(1.0, abs=1e-3)


def test_adaptive_term_is_clamped_and_theta_projected() -> None:
    ad = AdaptiveAugment(MracAxisModel((1.0, 5.0), (2.0,), gamma=100.0, theta_limit=0.3))
    ad.output(0.0, 0.0)
    for _ in range(1000):  # large persistent error
        ad.adapt(1.0, -1.0, 0.0, 0.01)
    assert np.all(np.abs(ad.theta) <= 0.3)
    assert abs(ad.output(1.0, -1.0)) <= 0.5


def test_config_errors_name_the_key() -> None:
    with pytest.raises(ConfigError) as err:
        ReefConfig(hover_throttle=1.2)
    assert err.value.key == "hover_throttle"
    with pytest.raises(ConfigError) as err:
        MracAxisModel((1.0, 2.0), ())
    assert err.value.key == "zeros_rad_s"
    with pytest.raises(ConfigError):
        ReefConfig(u=PidGains(-0.3))


def test_hover_throttle_from_vehicle_numbers() -> None:
    assert hover_throttle_for(1.0, 2.0 * 9.80665) == pytest.approx(0.5)
    assert hover_throttle_for(1.0, 4.0 * 9.80665, quadratic=True) == pytest.approx(0.5)


# ---- in the real SITL, attitude/throttle mode ---------------------------------------------

@dataclass(frozen=True)
class Flight:
    t_s: np.ndarray
    vel_heading_mps: np.ndarray  # (N, 3) truth: forward, right, down
    altitude_m: np.ndarray  # truth


def fly_attitude(cfg: ReefConfig | None, setpoint: VelocityCommand, t_end_s: float, *,
                 dt_s: float = 0.01, payload_at_s: float | None = None) -> Flight:
    """Hover start at 1.5 m; the REEF layer closes the loop on the sensed states."""
    sim = Simulator(SimConfig())
    sim.reset(seed=5, start=StartPose(-3.0, -3.0, 1.5, 0.3), pad=PadConfig(motion="static"))
    base = cfg or ReefConfig()
    ctrl = ReefVelocityController(dataclasses.replace(base, hover_throttle=sim.hover_throttle))
    rows = []
    while sim.t_s < t_end_s - 1e-9 and not sim.done:
        if payload_at_s is not None and abs(sim.t_s - payload_at_s) < 0.5 * dt_s:
            sim.set_payload(0.15, (0.0, 0.0, 0.0))
        vs = sim.vehicle_state()
        vel = ControlInput.from_states(vs, None).vel_heading_mps
        assert vel is not None
        out = ctrl.update(setpoint, vel, vs.altitude_m, dt_s, yaw_rad=vs.yaw_rad)
        sim.set_attitude_setpoint(out.roll_rad, out.pitch_rad, out.yaw_rate_rad_s, out.throttle)
        sim.step(dt_s)
        tr = sim.truth()
        c, s = math.cos(tr.yaw_rad), math.sin(tr.yaw_rad)
        vn, ve, vd = tr.vel_ned_mps
        rows.append((sim.t_s, c * vn + s * ve, -s * vn + c * ve, vd, tr.altitude_m))
    assert not sim.done, sim.outcome
    a = np.array(rows)
    return Flight(a[:, 0], a[:, 1:4], a[:, 4])


@pytest.mark.parametrize(("dt_s", "mrac"), [(0.01, False), (0.02, False), (0.01, True)])
def test_forward_velocity_is_tracked(dt_s: float, mrac: bool) -> None:
    f = fly_attitude(ReefConfig(mrac=mrac), VelocityCommand(0.5, 0.0, 0.0, 0.0), 20.0, dt_s=dt_s)
    steady = f.t_s > 10.0
    assert np.abs(f.vel_heading_mps[steady, 0] - 0.5).max() < 0.1
    assert np.abs(f.vel_heading_mps[steady, 1]).max() < 0.1  # no sideways drift
    assert np.ptp(f.altitude_m) < 0.1  # altitude held while flying forward


def test_hover_holds_altitude() -> None:
    f = fly_attitude(None, VelocityCommand(), 20.0)
    assert np.abs(f.altitude_m - 1.5).max() < 0.1
    assert np.abs(f.vel_heading_mps[:, :2]).max() < 0.1


def test_descent_setpoint_is_tracked() -> None:
    f = fly_attitude(None, VelocityCommand(0.0, 0.0, 0.2, 0.0), 4.0)
    late = f.t_s > 2.0
    assert np.abs(f.vel_heading_mps[late, 2] - 0.2).max() < 0.05
    assert f.altitude_m[-1] < 1.5 - 0.5


def test_mrac_keeps_hover_better_than_pid_after_a_mass_change() -> None:
    errs = {}
    for mrac in (False, True):
        f = fly_attitude(ReefConfig(mrac=mrac), VelocityCommand(), 25.0, payload_at_s=5.0)
        after = f.t_s > 5.0
        errs[mrac] = np.abs(f.altitude_m[after] - 1.5)
        assert errs[mrac][-1] < 0.05  # both recover in the end (the PID by its integrators)
    assert errs[True].max() < 0.7 * errs[False].max()
    assert np.sqrt(np.mean(errs[True] ** 2)) < 0.5 * np.sqrt(np.mean(errs[False] ** 2))
