"""Aerodynamic wrench on the vehicle: rotor thrust with ground effect, body and rotor drag.

Written once over floats or numpy arrays (``ops`` supplies max/where, see sitl.physics.dynamics)
and shared by the scalar and the batched SITL. Models:

- thrust T_i = k ω_i² × Cheeseman–Bennett ground-effect ratio from the height of rotor i
  above the surface directly under *that* rotor (pad top or floor);
- reaction torque about body z, -spin_i k_Q ω_i² (no ground effect on torque);
- body drag, quadratic per body axis: F = -c |u| u, u the airspeed in body axes;
- rotor drag (induced drag / blade flapping), linear in the in-plane airspeed and in rotor
  speed: F_i = -k ω_i u_⊥,i (the form identified by Faessler et al., RA-L 2018), applied at
  each hub, so the hubs' height above the CG gives the classic nose-up moment. u_i is the
  hub's own airspeed, body airspeed + ω × r_i, so body rotation is damped too (yaw above
  all: the hubs sweep sideways at r·|r_i|).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from sitl.world.pad import surface_height

if TYPE_CHECKING:
    from sitl.physics.plant import Plant, State


def ground_effect_ratio(ops: Any, radius_m: float, height_m: Any, gain: float = 1.0) -> Any:
    """Cheeseman–Bennett T_IGE/T_OGE = 1/(1-k(R/4z)²), with z clipped at R/2 (ratio ≤ 4/3
    at the model's k = 1; ``gain`` k scales the effect, ratio ≤ 1/(1-k/4) at the clip).

    ``height_m`` is the rotor plane's height above the surface directly under that rotor.
    """
    x = radius_m / (4.0 * ops.maximum(height_m, 0.5 * radius_m))
    return 1.0 / (1.0 - gain * x * x)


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
    # ground_effect_ratio, written out (hot): the gain k folded into R/4 as sqrt(k)
    r4, r2 = 0.25 * pl.radius_m * math.sqrt(pl.ground_effect_gain), 0.5 * pl.radius_m
    mx = my = mz = sx = sy = sr = 0.0
    # every rotor higher than R/2 above any surface: the clip at R/2 cannot act (same result)
    clip = ge and not ops.all(-pd - pl.rotor_reach_m - (0.0 if pad is None else pad[3]) > r2)
    for (x, y, z, yaw_k, rho2), w in zip(pl.rotor_table, s[13:17], strict=False):
        ww = w * w
        t = kf * ww
        if ge:
            h = -(pd + r20 * x + r21 * y + r22 * z)
            if pad is not None:
                h = h - surface_height(ops, pn + r00 * x + r01 * y + r02 * z,
                                       pe + r10 * x + r11 * y + r12 * z, pad)
            q = r4 / mx_(h, r2) if clip else r4 / h
            t = t / (1.0 - q * q)
        fz = fz - t
        mx = mx - y * t
        my = my + x * t
        mz = mz + yaw_k * ww
        sx, sy, sr = sx + w * x, sy + w * y, sr + w * rho2
    # Rotor drag at hub i: -k ω_i (a - r y_i, b + r x_i), where (a, b) is the in-plane
    # airspeed of the rotor-plane point over the CG (all hubs at z = z0, see make_plant).
    # Summed: force -k (W a - r Σω y, W b + r Σω x), moment (-z0 Fy, z0 Fx, Mz).
    k, z0, r, w = pl.rotor_drag, pl.rotor_z_m, s[12], s[13] + s[14] + s[15] + s[16]
    a, b = ux + z0 * s[11], uy - z0 * s[10]
    dfx, dfy = -k * (w * a - r * sy), -k * (w * b + r * sx)
    return (fx + dfx, fy + dfy, fz,
            mx - z0 * dfy, my + z0 * dfx, mz - k * (sx * b - sy * a + r * sr))
