"""Rotation physics: the attitude integrator keeps the rigid-body invariants, and rotor drag
at each hub (body airspeed + ω × r) damps rotation — each checked against closed form."""

from __future__ import annotations

import dataclasses
import math

import pytest

from sitl.physics import dynamics as D
from sitl.physics.aero import body_wrench
from sitl.physics.params import VehicleParams, load_vehicle, resolve_path

VP = load_vehicle(resolve_path("configs/vehicle.toml"))
OFF = (0.0, 0.0, 0.0, 0.0)
CALM = (0.0, 0.0, 0.0)


def no_drag(vp: VehicleParams = VP) -> VehicleParams:
    return dataclasses.replace(vp, body_drag_coeff_kg_m=(0.0, 0.0, 0.0),
                               rotor_drag_coeff_kg_rad=0.0, omega_min_rad_s=0.0)


def invariants(pl: D.Plant, s: D.State) -> tuple[float, tuple[float, float, float]]:
    """Rotational energy and the angular momentum in world axes, R I ω."""
    p, q, r = s[10], s[11], s[12]
    lb = (pl.ixx * p, pl.iyy * q, pl.izz * r)
    rot = D.rotation(*s[6:10])
    lw = tuple(rot[3 * i] * lb[0] + rot[3 * i + 1] * lb[1] + rot[3 * i + 2] * lb[2]
               for i in range(3))
    return 0.5 * (pl.ixx * p * p + pl.iyy * q * q + pl.izz * r * r), lw  # type: ignore[return-value]


def tumble(hz: float, seconds: float = 20.0) -> tuple[float, float, float]:
    """Motors off, rates (2, 1, 3) rad/s: worst relative drift of energy, |L| and L (vector)."""
    pl = D.make_plant(no_drag(), 1.0 / hz)
    s = (0.0, 0.0, -1000.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 2.0, 1.0, 3.0, *OFF)
    e0, l0 = invariants(pl, s)
    n0 = math.hypot(*l0)
    worst = [0.0, 0.0, 0.0]
    for _ in range(int(seconds * hz)):
        s = D.step(D.SCALAR, pl, s, OFF, CALM, None)
        e, lw = invariants(pl, s)
        worst = [max(worst[0], abs(e / e0 - 1.0)), max(worst[1], abs(math.hypot(*lw) / n0 - 1.0)),
                 max(worst[2], math.dist(lw, l0) / n0)]
    return worst[0], worst[1], worst[2]


def test_tumbling_probe_keeps_energy_and_angular_momentum_at_500_hz() -> None:
    energy, l_mag, l_vec = tumble(500.0)
    # the explicit Euler step this replaced: +8.7 % energy, 2.5 % |L| in the same probe
    assert energy < 0.005 and l_mag < 0.005 and l_vec < 0.005
    assert energy < 1e-5 and l_mag < 1e-5 and l_vec < 1e-5  # what the midpoint step gives


def test_rotation_step_is_second_order() -> None:
    coarse, fine = tumble(125.0, 8.0), tumble(250.0, 8.0)
    for c, f in zip(coarse, fine, strict=True):
        assert c / f > 3.0  # halving dt at least quarters the drift (first order: halves)


def test_constant_spin_turns_by_exactly_omega_t() -> None:
    # a spin about a principal axis is a steady solution of Euler's equations, so the
    # attitude is exactly a rotation by ω t: the quaternion update is the exponential map
    pl = D.make_plant(no_drag(), 0.002)
    w = 7.0
    s = (0.0, 0.0, -1000.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, w, *OFF)
    n = 1000
    for _ in range(n):
        s = D.step(D.SCALAR, pl, s, OFF, CALM, None)
    angle = w * n * 0.002
    assert s[12] == w and s[10] == 0.0 and s[11] == 0.0
    # exp map to O((ω dt)⁵) per step; q ⊗ (1, ω dt/2) would be ~1e-4 off here
    assert s[6] == pytest.approx(math.cos(angle / 2), abs=1e-8)
    assert s[9] == pytest.approx(math.sin(angle / 2), abs=1e-8)


def spinning(r: float, vp: VehicleParams = VP) -> tuple[D.Plant, D.State]:
    """Level at altitude, every rotor at hover speed (no yaw torque), yaw rate ``r``."""
    pl = D.make_plant(dataclasses.replace(vp, body_drag_coeff_kg_m=(0.0, 0.0, 0.0)), 0.002)
    w = vp.hover_omega_rad_s
    return pl, (0.0, 0.0, -500.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, r, w, w, w, w)


def test_rotor_drag_at_the_hubs_gives_the_closed_form_yaw_damping_moment() -> None:
    pl, s = spinning(2.0)
    f = body_wrench(D.SCALAR, pl, s, D.rotation(*s[6:10]), CALM, None)
    # each hub moves at r × (its distance from the CG) in the rotor plane: drag -k ω_i v_i
    damping = VP.rotor_drag_coeff_kg_rad * 4 * VP.hover_omega_rad_s * VP.arm_length_m ** 2
    assert f[5] == pytest.approx(-damping * 2.0, rel=1e-12)
    assert abs(f[0]) < 1e-12 and abs(f[1]) < 1e-12  # the hub forces cancel
    # a translating hub still feels the body airspeed: forward flight, no rotation
    s2 = s[:3] + (2.0, 0.0, 0.0) + s[6:12] + (0.0,) + s[13:]
    f2 = body_wrench(D.SCALAR, pl, s2, D.rotation(*s2[6:10]), CALM, None)
    assert f2[0] == pytest.approx(-VP.rotor_drag_coeff_kg_rad * 4 * VP.hover_omega_rad_s * 2.0)


def test_yaw_spin_decays_exponentially_with_rotor_drag_and_not_without() -> None:
    r0, seconds = 2.0, 1.0
    pl, s = spinning(r0)
    pl0, s0 = spinning(r0, dataclasses.replace(VP, rotor_drag_coeff_kg_rad=0.0))
    for _ in range(int(seconds / 0.002)):
        s = D.step(D.SCALAR, pl, s, s[13:], CALM, None)
        s0 = D.step(D.SCALAR, pl0, s0, s0[13:], CALM, None)
    tau = VP.inertia_kgm2[2] / (VP.rotor_drag_coeff_kg_rad * 4 * VP.hover_omega_rad_s
                                * VP.arm_length_m ** 2)
    # the wrench is held over a step: (1 - dt/τ)ⁿ vs e^(-t/τ), 9e-4 apart after 1 s
    assert s[12] == pytest.approx(r0 * math.exp(-seconds / tau), rel=2e-3)
    assert s[12] < 0.5 * r0
    assert s0[12] == pytest.approx(r0, rel=1e-12)  # nothing else damps yaw here
