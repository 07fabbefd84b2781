"""6-DOF rigid-body quadrotor dynamics in NED (world) / FRD (body), quaternion attitude.

The state is a flat 17-tuple ``(pn, pe, pd, vn, ve, vd, qw, qx, qy, qz, p, q, r, w1..w4)``
(position m, velocity m/s, body→world unit quaternion, body rates rad/s, rotor speeds
rad/s). Its entries are floats in the scalar SITL and (N,) arrays in the batched one:
every equation here is written once, over an :class:`Ops` namespace (``SCALAR`` = math
and conditionals, ``ARRAY`` = numpy), so both share it. The scalar path stays fast
because it never touches numpy.

Integration, with the wrench held over the step: semi-implicit (symplectic) Euler for
translation; the explicit midpoint rule (second order) for Euler's equations
I ω̇ = M − ω × Iω, so the torque-free invariants (energy, |L|) drift as dt², not dt (the
explicit Euler it replaces gained 8.7 % energy in 20 s of tumbling at 500 Hz, this 6e-7);
the quaternion by q ⊗ exp(ω_½ dt/2) with the midpoint rate ω_½ — the exponential taken as
(1, tan(x) n) renormalised, x = |ω_½| dt/2 and tan(x) ≈ x + x³/3, so the step rotates by
2x to within 4x⁵/15 (2e-13 rad at 3.7 rad/s and 500 Hz) without trigonometry; rotor
speeds by the exact first-order-lag discretisation.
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
    ground_effect_gain: float = 1.0,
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
    z0 = rotors[0][2]
    if any(abs(z - z0) > 1e-12 for _, _, z in rotors):  # aero.body_wrench relies on it
        raise ValueError("the rotor hubs must lie in one plane parallel to body x-y")
    return Plant(
        mass, ixx, iyy, izz, (dt_s / ixx, dt_s / iyy, dt_s / izz),
        ((iyy - izz) / ixx * dt_s, (izz - ixx) / iyy * dt_s, (ixx - iyy) / izz * dt_s),
        dt_s**3 / 24.0, dt_s / mass,
        rotors, shift(vp.feet_frd_m()), vp.thrust_coeff_n_s2,
        tuple((x, y, z, -sp * vp.torque_coeff_nm_s2, x * x + y * y)
              for (x, y, z), sp in zip(rotors, ROTOR_SPINS, strict=True)),
        z0, max(math.sqrt(x * x + y * y + z * z) for x, y, z in rotors),
        vp.rotor_radius_m, vp.body_drag_coeff_kg_m, vp.rotor_drag_coeff_kg_rad,
        lag_factor(dt_s, vp.motor_tau_s), dt_s, ground_effect and ground_effect_gain > 0.0,
        float(ground_effect_gain),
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
    dt, kv = pl.dt_s, pl.dt_per_kg
    vn = vn + (r00 * fx + r01 * fy + r02 * fz) * kv
    ve = ve + (r10 * fx + r11 * fy + r12 * fz) * kv
    vd = vd + (r20 * fx + r21 * fy + r22 * fz) * kv + GRAVITY_MPS2 * dt
    ix, iy, iz = pl.inv_inertia_dt
    gx, gy, gz = pl.gyro_dt
    ax, ay, az = mx * ix, my * iy, mz * iz  # explicit midpoint for Euler's equations
    pm, qm, rm = p + 0.5 * (ax + gx * q * r), q + 0.5 * (ay + gy * r * p), r + 0.5 * (
        az + gz * p * q)
    p, q, r = p + ax + gx * qm * rm, q + ay + gy * rm * pm, r + az + gz * pm * qm
    # q ⊗ exp(ω_½ dt/2) = q ⊗ (1, tan(x) n) renormalised, x = |ω_½| dt/2, tan(x)/x ≈ 1 + x²/3
    h = 0.5 * dt
    f = h + (pm * pm + qm * qm + rm * rm) * pl.tan_c
    a, b, c = pm * f, qm * f, rm * f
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


def pad_side_impact(ops: Any, pl: Plant, s: State, prev: State, pad: Any) -> Any:
    """Whether a gear point entered the pad's box through its side during the last step.

    True when a foot is now inside the pad square at or below its top and was already below
    the top a step earlier: it came in sideways (a collision), not down onto the top (a
    touchdown). ``pad`` = (north, east, half size, top).
    """
    pn, pe, half, top = pad
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation(s[6], s[7], s[8], s[9])
    p20, p21, p22 = rotation(prev[6], prev[7], prev[8], prev[9])[6:]
    hit: Any = False
    for x, y, z in pl.feet_frd_m:
        inside = ((abs(s[0] + r00 * x + r01 * y + r02 * z - pn) <= half)
                  & (abs(s[1] + r10 * x + r11 * y + r12 * z - pe) <= half))
        below = -(s[2] + r20 * x + r21 * y + r22 * z) <= top
        was_below = -(prev[2] + p20 * x + p21 * y + p22 * z) < top
        hit = hit | (inside & below & was_below)
    return hit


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
