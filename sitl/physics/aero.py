"""Aerodynamic wrench on the vehicle: rotor thrust with ground effect, body and rotor drag.

Written once over floats or numpy arrays (``ops`` supplies max/where, see sitl.physics.dynamics)
and shared by the scalar and the batched SITL. Models:

- thrust T_i = k ω_i² × Cheeseman–Bennett ground-effect ratio from the height of rotor i
  above the surface directly under *that* rotor (pad top or floor);
- reaction torque about body z, -spin_i k_Q ω_i² (no ground effect on torque);
- body drag, quadratic per body axis: F = -c |u| u, u the airspeed in body axes;
- rotor drag (induced drag / blade flapping), linear in the in-plane airspeed and in rotor
  speed: F_i = -k ω_i u_⊥ (the form identified by Faessler et al., RA-L 2018), applied at
  each hub, so the hubs' height above the CG gives the classic nose-up moment.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from sitl.world.pad import surface_height

if TYPE_CHECKING:
    from sitl.physics.plant import Plant, State


def ground_effect_ratio(ops: Any, radius_m: float, height_m: Any) -> Any:
    """Cheeseman–Bennett T_IGE/T_OGE = 1/(1-(R/4z)²), with z clipped at R/2 (ratio ≤ 4/3).

    ``height_m`` is the rotor plane's height above the surface directly under that rotor.
    """
    x = radius_m / (4.0 * ops.maximum(height_m, 0.5 * radius_m))
    return 1.0 / (1.0 - x * x)


def body_wrench(
    ops: Any, pl: Plant, s: State, rot: tuple[Any, ...], wind: tuple[Any, Any, Any], pad: Any
) -> tuple[Any, Any, Any, Any, Any, Any]:
    """Non-gravity force (N) and moment (N m) about the CG, both in body FRD.

    ``pad`` = (north, east, half size, top) of the pad, or None when every rotor is known
    to be over the floor (a fast path of the scalar SITL that gives the same result).
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot
    pn, pe, pd = s[0], s[1], s[2]
    dn, de, dd = s[3] - wind[0], s[4] - wind[1], s[5] - wind[2]
    ux = r00 * dn + r10 * de + r20 * dd  # airspeed in body axes = Rᵀ (v - wind)
    uy = r01 * dn + r11 * de + r21 * dd
    uz = r02 * dn + r12 * de + r22 * dd
    cx, cy, cz = pl.body_drag
    fx, fy, fz = -cx * abs(ux) * ux, -cy * abs(uy) * uy, -cz * abs(uz) * uz
    kf, ge, mx_ = pl.k_thrust, pl.ground_effect, ops.maximum
    r4, r2 = 0.25 * pl.radius_m, 0.5 * pl.radius_m  # ground_effect_ratio, written out (hot)
    mx = my = mz = sx = sy = sz = 0.0
    for (x, y, z, yaw_k), w in zip(pl.rotor_table, s[13:17], strict=False):
        ww = w * w
        t = kf * ww
        if ge:
            h = -(pd + r20 * x + r21 * y + r22 * z)
            if pad is not None:
                h = h - surface_height(ops, pn + r00 * x + r01 * y + r02 * z,
                                       pe + r10 * x + r11 * y + r12 * z, pad)
            q = r4 / mx_(h, r2)
            t = t / (1.0 - q * q)
        fz = fz - t
        mx = mx - y * t
        my = my + x * t
        mz = mz + yaw_k * ww
        sx, sy, sz = sx + w * x, sy + w * y, sz + w * z
    k = pl.rotor_drag
    f = -k * (s[13] + s[14] + s[15] + s[16])
    # moment of the hub forces: -k (Σ ω_i r_i) × (ux, uy, 0)
    return (fx + f * ux, fy + f * uy, fz,
            mx + k * sz * uy, my - k * sz * ux, mz - k * (sx * uy - sy * ux))
