"""Physics checks of the SITL vehicle: each compares against a closed-form expectation."""

from __future__ import annotations

import dataclasses
import math

import pytest

from aerolearn.core.config import from_mapping
from aerolearn.core.errors import ConfigError
from aerolearn.core.types import StartPose, VelocityCommand
from sitl.physics import dynamics as D
from sitl.physics.aero import body_wrench, ground_effect_ratio
from sitl.physics.params import VehicleParams, _values, load_vehicle, resolve_path
from sitl.physics.rotors import lag_factor, motor_lag, thrust_n, yaw_torque_nm
from sitl.sim import SimConfig, Simulator, WindConfig

CALM = WindConfig(mean_speed_mps=0.0, gust_std_mps=0.0, gust_std_vertical_mps=0.0)
VP = load_vehicle(resolve_path("configs/vehicle.toml"))
DT = 0.002
FLOOR_FAR = (100.0, 100.0, 0.5, 0.1)  # a pad far away: every rotor is over the floor


def level_state(alt_m: float, omega: float = 0.0, n: float = 0.0, e: float = 0.0) -> D.State:
    return (n, e, -alt_m, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
            omega, omega, omega, omega)


def no_drag(vp: VehicleParams = VP) -> VehicleParams:
    return dataclasses.replace(vp, body_drag_coeff_kg_m=(0.0, 0.0, 0.0),
                               rotor_drag_coeff_kg_rad=0.0, omega_min_rad_s=0.0)


def test_vehicle_file_has_unit_and_source_on_every_value() -> None:
    import tomllib

    raw = tomllib.loads(resolve_path("configs/vehicle.toml").read_text())
    assert set(raw) == {f.name for f in dataclasses.fields(VehicleParams)}
    for entry in raw.values():
        assert entry["unit"] and entry["source"].strip()
    bad = dict(raw, mass_kg={"value": 1.0, "unit": "g", "source": "x"})
    with pytest.raises(ConfigError, match="mass_kg"):
        _values(bad, "test")
    assert 0.8 < VP.mass_kg < 1.2 and 0.4 < 2 * VP.arm_length_m < 0.6


def test_hover_thrust_equals_weight_at_steady_state() -> None:
    sim = Simulator(SimConfig(wind=CALM))
    sim.reset(seed=0, start=StartPose(3.0, 3.0, 1.5))
    sim.set_velocity_setpoint(VelocityCommand())
    sim.step(5.0)
    s = sim._s
    f = body_wrench(D.SCALAR, sim._plant, s, D.rotation(*s[6:10]), (0.0, 0.0, 0.0),
                    sim._padt)
    weight = VP.mass_kg * D.GRAVITY_MPS2
    assert -f[2] == pytest.approx(weight, rel=1e-3)
    assert math.hypot(*sim.truth().vel_ned_mps) < 1e-3


def test_free_fall_accelerates_at_g_with_rotors_off() -> None:
    pl = D.make_plant(no_drag(), DT)
    s = level_state(100.0)
    n = 500
    for _ in range(n):
        s = D.step(D.SCALAR, pl, s, (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), None)
    t = n * DT
    assert s[5] == pytest.approx(D.GRAVITY_MPS2 * t, rel=1e-12)
    # semi-implicit Euler: fallen distance ½ g t² (1 + 1/n)
    assert s[2] + 100.0 == pytest.approx(0.5 * D.GRAVITY_MPS2 * t * t * (1 + 1 / n), rel=1e-9)


def test_drag_gives_the_expected_terminal_speed() -> None:
    vp = dataclasses.replace(VP, omega_min_rad_s=0.0)
    pl = D.make_plant(vp, DT)
    s = level_state(2000.0)
    for _ in range(int(15.0 / DT)):
        s = D.step(D.SCALAR, pl, s, (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), None)
    v_terminal = math.sqrt(VP.mass_kg * D.GRAVITY_MPS2 / VP.body_drag_coeff_kg_m[2])
    assert s[5] == pytest.approx(v_terminal, rel=2e-3)


def test_ground_effect_ratio_formula_and_clip() -> None:
    r = VP.rotor_radius_m
    assert ground_effect_ratio(D.SCALAR, r, r) == pytest.approx(16.0 / 15.0, rel=1e-12)
    assert ground_effect_ratio(D.SCALAR, r, 0.1 * r) == pytest.approx(4.0 / 3.0, rel=1e-12)
    assert ground_effect_ratio(D.SCALAR, r, 50.0 * r) < 1.0 + 1e-4


@pytest.mark.parametrize("pad", [None, FLOOR_FAR])
def test_rotor_thrust_at_one_radius_above_floor_matches_cheeseman_bennett(pad: object) -> None:
    pl = D.make_plant(no_drag(), DT)
    w = 400.0
    cg_alt = VP.rotor_radius_m - VP.rotor_height_m  # rotor plane exactly R above the floor
    s = level_state(cg_alt, w)
    fz = body_wrench(D.SCALAR, pl, s, D.rotation(1.0, 0.0, 0.0, 0.0), (0, 0, 0), pad)[2]
    assert -fz / (4 * thrust_n(VP.thrust_coeff_n_s2, w)) == pytest.approx(16.0 / 15.0, rel=1e-12)


@pytest.mark.parametrize("pad", [None, FLOOR_FAR])
def test_rotor_thrust_below_half_a_radius_is_clipped_at_four_thirds(pad: object) -> None:
    pl = D.make_plant(no_drag(), DT)
    s = level_state(0.1 * VP.rotor_radius_m - VP.rotor_height_m, 400.0)  # rotor plane 0.1 R up
    fz = body_wrench(D.SCALAR, pl, s, D.rotation(1.0, 0.0, 0.0, 0.0), (0, 0, 0), pad)[2]
    assert -fz / (4 * thrust_n(VP.thrust_coeff_n_s2, 400.0)) == pytest.approx(4.0 / 3.0,
                                                                               rel=1e-12)


def test_ground_effect_is_measured_from_the_surface_under_each_rotor() -> None:
    pl = D.make_plant(no_drag(), DT)
    r, top = VP.rotor_radius_m, 0.1
    # the pad's west edge runs under the CG: rotors 1 and 4 (east side) are over the pad
    pad = (0.0, 0.5, 0.5, top)
    cg_alt = top + r - VP.rotor_height_m
    _, _, ratio_mean = D.trimmed_hover(pl, 0.0, 0.0, cg_alt, 0.0, pad)
    s = level_state(cg_alt, 1.0)
    per_rotor = []
    for i in range(4):
        w = tuple(1.0 if j == i else 0.0 for j in range(4))
        si = s[:13] + w
        per_rotor.append(-body_wrench(D.SCALAR, pl, si, D.rotation(1, 0, 0, 0), (0, 0, 0),
                                      pad)[2] / VP.thrust_coeff_n_s2)
    over_pad = ground_effect_ratio(D.SCALAR, r, r)
    over_floor = ground_effect_ratio(D.SCALAR, r, r + top)
    assert per_rotor[0] == pytest.approx(over_pad) and per_rotor[3] == pytest.approx(over_pad)
    assert per_rotor[1] == pytest.approx(over_floor)
    assert per_rotor[2] == pytest.approx(over_floor)
    assert ratio_mean == pytest.approx(sum(per_rotor) / 4)


def test_motor_step_response_has_the_configured_time_constant() -> None:
    pl = D.make_plant(VP, DT)
    w0, w1 = 200.0, 600.0
    s = level_state(100.0, w0)
    steps = round(VP.motor_tau_s / DT)
    assert steps * DT == pytest.approx(VP.motor_tau_s)
    for _ in range(steps):
        s = D.step(D.SCALAR, pl, s, (w1, w1, w1, w1), (0, 0, 0), None)
    assert (s[13] - w0) / (w1 - w0) == pytest.approx(1.0 - math.exp(-1.0), rel=1e-12)
    # the written-out lag in dynamics.step is sitl.physics.rotors.motor_lag
    one = D.step(D.SCALAR, pl, s, (w0, w1, w0, w1), (0, 0, 0), None)
    assert one[13] == motor_lag(s[13], w0, lag_factor(DT, VP.motor_tau_s))
    assert one[14] == motor_lag(s[14], w1, lag_factor(DT, VP.motor_tau_s))


def test_yaw_torque_sign_ccw_rotors_yaw_the_vehicle_right() -> None:
    assert yaw_torque_nm(1e-7, -1.0, 500.0) > 0  # CCW rotor (seen from above) → +z torque
    pl = D.make_plant(no_drag(), DT)
    s = (0.0, 0.0, -50.0, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 450.0, 450.0, 400.0, 400.0)
    mz = body_wrench(D.SCALAR, pl, s, D.rotation(1, 0, 0, 0), (0, 0, 0), None)[5]
    expected = VP.torque_coeff_nm_s2 * 2 * (450.0**2 - 400.0**2)
    assert mz == pytest.approx(expected, rel=1e-12)
    for _ in range(100):
        s = D.step(D.SCALAR, pl, s, s[13:], (0, 0, 0), None)
    assert s[12] > 0 and D.yaw_of(D.SCALAR, *s[6:10]) > 0  # yawing clockwise from above


def test_rotational_energy_and_attitude_norm_bounded_torque_free() -> None:
    pl = D.make_plant(no_drag(), DT)
    s = (0.0, 0.0, -100.0, 0, 0, 0, 1.0, 0, 0, 0, 0.3, 0.2, 1.5, 0.0, 0.0, 0.0, 0.0)

    def energy(x: D.State) -> float:
        return float(0.5 * (pl.ixx * x[10] ** 2 + pl.iyy * x[11] ** 2 + pl.izz * x[12] ** 2))

    e0 = energy(s)
    for _ in range(int(20.0 / DT)):
        s = D.step(D.SCALAR, pl, s, (0, 0, 0, 0), (0, 0, 0), None)
        assert abs(energy(s) / e0 - 1.0) < 0.01
    assert math.sqrt(sum(v * v for v in s[6:10])) == pytest.approx(1.0, abs=1e-12)


def test_long_hover_with_every_effect_stays_bounded() -> None:
    sim = Simulator()
    sim.reset(seed=3, start=StartPose(2.0, -2.0, 1.5))
    sim.set_velocity_setpoint(VelocityCommand())
    worst_tilt = worst_speed = 0.0
    for _ in range(60):
        sim.step(1.0)
        tr = sim.truth()
        qw, qx, qy, qz = tr.quat_wxyz
        worst_tilt = max(worst_tilt, math.acos(1.0 - 2.0 * (qx * qx + qy * qy)))
        worst_speed = max(worst_speed, math.hypot(*tr.vel_ned_mps))
    assert sim.outcome is not None and sim.outcome.reason == "timeout"
    assert worst_tilt < math.radians(5.0) and worst_speed < 0.5


def test_rotor_drag_pitches_the_nose_up_in_forward_airspeed() -> None:
    pl = D.make_plant(VP, DT)
    s = (0.0, 0.0, -50.0, 2.0, 0.0, 0.0, 1.0, 0, 0, 0, 0, 0, 0, *(VP.hover_omega_rad_s,) * 4)
    f = body_wrench(D.SCALAR, pl, s, D.rotation(1, 0, 0, 0), (0, 0, 0), None)
    assert f[0] < 0 and f[4] > 0  # drag backwards, pitching moment nose-up


def test_sim_config_loads_from_a_toml_table_and_checks_rates() -> None:
    cfg = from_mapping(SimConfig, {"physics_hz": 1000, "wind": {"mean_speed_mps": 1},
                                   "pad": {"motion": "line", "speed_mps": 0.25}})
    assert cfg.physics_hz == 1000.0 and cfg.wind.mean_speed_mps == 1.0
    assert cfg.pad.motion == "line"
    with pytest.raises(ConfigError, match="inner_loop.rate_loop_hz"):
        from_mapping(SimConfig, {"physics_hz": 300})
    with pytest.raises(ConfigError, match="pad.motion"):
        from_mapping(SimConfig, {"pad": {"motion": "circle"}})
