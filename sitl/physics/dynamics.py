"""6-DOF rigid-body quadrotor dynamics in NED (world) / FRD (body), quaternion attitude.

The state is a flat 17-tuple ``(pn, pe, pd, vn, ve, vd, qw, qx, qy, qz, p, q, r, w1..w4)``
(position m, velocity m/s, body→world unit quaternion, body rates rad/s, rotor speeds
rad/s). Its entries are floats in the scalar SITL and (N,) arrays in the batched one:
every equation here is written once, over an :class:`Ops` namespace (``SCALAR`` = math
and conditionals, ``ARRAY`` = numpy), so both share it. The scalar path stays fast
because it never touches numpy.

Integration: semi-implicit (symplectic) Euler for translation and body rates; the
quaternion is advanced by q ⊗ (1, ω dt/2) and renormalised (third-order accurate per step);
rotor speeds by the exact first-order-lag discretisation.
"""

from __future__ import annotations

import math
from typing import Any

from sitl.physics.aero import body_wrench
from sitl.physics.params import ROTOR_SPINS, VehicleParams
from sitl.physics.plant import GRAVITY_MPS2, SCALAR, Plant, State, Vec3
from sitl.physics.rotors import lag_factor
from sitl.world.pad import surface_height


def make_plant(
    vp: VehicleParams,
    dt_s: float,
    mass_delta_kg: float = 0.0,
    cg_offset_frd_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ground_effect: bool = True,
) -> Plant:
    """Plant constants for a payload change: extra mass, CG moved by ``cg_offset_frd_m``.

    Inertia is scaled with the mass (a battery swap keeps the mass distribution roughly
    self-similar); the CG offset moves every rotor and foot relative to the CG.
    """
    mass = vp.mass_kg + mass_delta_kg
    if not mass > 0.1 * vp.mass_kg:
        raise ValueError(f"mass after payload change must stay positive, got {mass} kg")
    scale = mass / vp.mass_kg
    cx, cy, cz = cg_offset_frd_m

    def shift(pts: tuple[Vec3, ...]) -> tuple[Vec3, ...]:
        return tuple((x - cx, y - cy, z - cz) for x, y, z in pts)

    ixx, iyy, izz = (i * scale for i in vp.inertia_kgm2)
    rotors = shift(vp.rotor_positions_frd_m())
    return Plant(
        mass, ixx, iyy, izz, rotors, shift(vp.feet_frd_m()),
        vp.thrust_coeff_n_s2,
        tuple((x, y, z, -sp * vp.torque_coeff_nm_s2)
              for (x, y, z), sp in zip(rotors, ROTOR_SPINS, strict=True)),
        vp.rotor_radius_m, vp.body_drag_coeff_kg_m, vp.rotor_drag_coeff_kg_rad,
        lag_factor(dt_s, vp.motor_tau_s), dt_s, ground_effect,
    )


def rotation(qw: Any, qx: Any, qy: Any, qz: Any) -> tuple[Any, ...]:
    """Row-major body→world rotation matrix (r00, r01, ..., r22) of a unit quaternion."""
    xx, yy, zz = qx * qx, qy * qy, qz * qz
    xy, xz, yz = qx * qy, qx * qz, qy * qz
    wx, wy, wz = qw * qx, qw * qy, qw * qz
    return (
        1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy),
        2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx),
        2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy),
    )


def step(
    ops: Any, pl: Plant, s: State, omega_cmd: tuple[Any, Any, Any, Any],
    wind: tuple[Any, Any, Any], pad: Any,
) -> State:
    """Advance the state by ``pl.dt_s`` with rotor speed commands held over the step."""
    pn, pe, pd, vn, ve, vd, qw, qx, qy, qz, p, q, r, w1, w2, w3, w4 = s
    rot = rotation(qw, qx, qy, qz)
    fx, fy, fz, mx, my, mz = body_wrench(ops, pl, s, rot, wind, pad)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot
    dt, inv_m = pl.dt_s, 1.0 / pl.mass_kg
    vn = vn + (r00 * fx + r01 * fy + r02 * fz) * inv_m * dt
    ve = ve + (r10 * fx + r11 * fy + r12 * fz) * inv_m * dt
    vd = vd + ((r20 * fx + r21 * fy + r22 * fz) * inv_m + GRAVITY_MPS2) * dt
    ixx, iyy, izz = pl.ixx, pl.iyy, pl.izz
    p, q, r = (p + (mx - (izz - iyy) * q * r) / ixx * dt,
               q + (my - (ixx - izz) * r * p) / iyy * dt,
               r + (mz - (iyy - ixx) * p * q) / izz * dt)
    a, b, c = p * (0.5 * dt), q * (0.5 * dt), r * (0.5 * dt)  # q ⊗ (1, ω dt/2), normalised
    nw = qw - qx * a - qy * b - qz * c
    nx = qx + qw * a + qy * c - qz * b
    ny = qy + qw * b - qx * c + qz * a
    nz = qz + qw * c + qx * b - qy * a
    k = 1.0 / ops.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    a = pl.lag_a  # rotors: sitl.physics.rotors.motor_lag, written out (hot path)
    c1, c2, c3, c4 = omega_cmd
    return (
        pn + vn * dt, pe + ve * dt, pd + vd * dt, vn, ve, vd, nw * k, nx * k, ny * k, nz * k,
        p, q, r,
        c1 + (w1 - c1) * a, c2 + (w2 - c2) * a, c3 + (w3 - c3) * a, c4 + (w4 - c4) * a,
    )


def lowest_foot_height(ops: Any, pl: Plant, s: State, rot: tuple[Any, ...], pad: Any) -> Any:
    """Smallest height of a landing-gear point above the surface directly under it."""
    pn, pe, pd = s[0], s[1], s[2]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot
    low: Any = None
    for x, y, z in pl.feet_frd_m:
        h = -(pd + r20 * x + r21 * y + r22 * z) - surface_height(
            ops, pn + r00 * x + r01 * y + r02 * z, pe + r10 * x + r11 * y + r12 * z, pad)
        low = h if low is None else ops.minimum(low, h)
    return low


def yaw_of(ops: Any, qw: Any, qx: Any, qy: Any, qz: Any) -> Any:
    """Heading (ZYX yaw) of a body→world quaternion, rad in (-π, π]."""
    return ops.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def quat_from_euler(ops: Any, roll: Any, pitch: Any, yaw: Any) -> tuple[Any, Any, Any, Any]:
    """Body→world quaternion of ZYX Euler angles (yaw, then pitch, then roll)."""
    cr, sr = ops.cos(0.5 * roll), ops.sin(0.5 * roll)
    cp, sp = ops.cos(0.5 * pitch), ops.sin(0.5 * pitch)
    cy, sy = ops.cos(0.5 * yaw), ops.sin(0.5 * yaw)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def trimmed_hover(
    pl: Plant, start_n: float, start_e: float, altitude_m: float, yaw_rad: float,
    pad: tuple[float, float, float, float],
) -> tuple[State, tuple[float, float, float, float], float]:
    """Level hover state at a start pose, rotors at the speed that carries the weight.

    Each rotor carries a quarter of the weight including its own ground effect. Returns the
    state, the matching rotor commands and the mean ground-effect ratio.
    """
    q = quat_from_euler(SCALAR, 0.0, 0.0, yaw_rad)
    rot = rotation(*q)
    base = (start_n, start_e, -altitude_m, 0.0, 0.0, 0.0, *q, 0.0, 0.0, 0.0)
    ratios = []
    for i in range(4):  # spin one rotor at ω = 1: its thrust is k × its ground-effect ratio
        unit = tuple(1.0 if j == i else 0.0 for j in range(4))
        fz = body_wrench(SCALAR, pl, base + unit, rot, (0.0, 0.0, 0.0), pad)[2]
        ratios.append(-fz / pl.k_thrust)
    w = tuple(math.sqrt(pl.mass_kg * GRAVITY_MPS2 / (4.0 * pl.k_thrust * r)) for r in ratios)
    return base + w, w, sum(ratios) / 4.0  # type: ignore[return-value]
