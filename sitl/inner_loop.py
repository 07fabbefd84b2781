"""Onboard inner loop of the simulated autopilot (PX4-offboard / ROSFlight style).

Cascade, as in PX4's multicopter stack: body-velocity setpoint (heading frame) → NED
velocity PI → acceleration → thrust vector (tilt-limited) → attitude setpoint (quaternion)
→ attitude P → body-rate setpoint → rate PID → angular acceleration → torque (nominal
inertia) → desaturating mixer (nominal geometry) → rotor speed commands. The
attitude/throttle mode (ROSFlight's ROLL_PITCH_YAWRATE_THROTTLE) enters at the attitude
setpoint; throttle is collective thrust as a fraction of the vehicle's full thrust (linear
in thrust).

Rates like a real autopilot: the velocity loop runs at ``velocity_loop_hz`` (50 Hz, PX4's
position-control rate with a 50 Hz estimator) and the attitude + rate loops at
``rate_loop_hz`` (250 Hz); the physics runs at a multiple of both. The loop uses the true
state (an EKF-quality estimate) and knows only the *nominal* mass and geometry, so a payload
change is rejected by its integrators, as on a real vehicle.

All loop functions use only arithmetic and ``ops`` (see sitl.physics.dynamics) and are shared by
the scalar and batched SITL. Controller state lives in plain tuples (documented per
function) so the scalar path stays fast.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from aerolearn.core.config import check_positive, check_range
from sitl.physics.dynamics import quat_from_euler
from sitl.physics.params import ROTOR_SPINS, VehicleParams
from sitl.physics.plant import GRAVITY_MPS2

INNER_LOOP_LIMITS: dict[str, tuple[float, float]] = {
    "max_speed_xy_mps": (0.1, 20.0), "max_speed_up_mps": (0.1, 10.0),
    "max_speed_down_mps": (0.1, 5.0), "max_yaw_rate_rad_s": (0.1, 6.3),
    "max_rate_rad_s": (0.5, 31.4),  # PX4 MC_*RATE_MAX goes to 1800°/s
    "vel_xy_p": (0.1, 20.0), "vel_xy_i": (0.0, 20.0), "vel_xy_i_max_mps2": (0.0, 20.0),
    "vel_z_p": (0.1, 40.0), "vel_z_i": (0.0, 40.0), "vel_z_i_max_mps2": (0.0, 20.0),
    "att_p": (0.5, 50.0), "att_yaw_p": (0.1, 30.0),
    "rate_p": (1.0, 200.0), "rate_i": (0.0, 400.0), "rate_d": (0.0, 5.0),
    "rate_i_max_rad_s2": (0.0, 500.0), "yaw_rate_p": (0.5, 100.0), "yaw_rate_i": (0.0, 100.0),
    "yaw_ref_tau_s": (0.0, 2.0),  # 0: no lag on the yaw-rate reference
}
"""Bounds of the inner-loop limits and gains (lo, hi); defaults sit well inside."""


@dataclass(frozen=True)
class InnerLoopConfig:
    """Limits and gains of the simulated autopilot (PX4 defaults where they exist)."""

    rate_loop_hz: float = 250.0
    velocity_loop_hz: float = 50.0
    max_speed_xy_mps: float = 2.0
    max_speed_up_mps: float = 1.0
    max_speed_down_mps: float = 1.0
    max_yaw_rate_rad_s: float = 1.5
    max_tilt_rad: float = 0.6  # ~35°
    vel_xy_p: float = 2.2  # (m/s²)/(m/s); PX4 MPC_XY_VEL_P_ACC 1.8
    vel_xy_i: float = 0.6  # (m/s²)/m; PX4 MPC_XY_VEL_I_ACC 0.4
    vel_xy_i_max_mps2: float = 2.0
    vel_z_p: float = 4.0  # PX4 MPC_Z_VEL_P_ACC
    vel_z_i: float = 2.0  # PX4 MPC_Z_VEL_I_ACC
    vel_z_i_max_mps2: float = 4.0
    att_p: float = 6.5  # 1/s; PX4 MC_ROLL_P / MC_PITCH_P
    att_yaw_p: float = 2.8  # PX4 MC_YAW_P
    yaw_ref_tau_s: float = 0.15  # velocity mode: yaw-rate setpoint through this lag (0: none)
    max_rate_rad_s: float = 3.5  # roll/pitch rate limit (PX4 MC_ROLLRATE_MAX 220°/s)
    rate_p: float = 18.0  # (rad/s²)/(rad/s)
    rate_i: float = 20.0
    rate_d: float = 0.25  # on measurement
    rate_i_max_rad_s2: float = 40.0  # ~ PX4 MC_*R_INT_LIM 0.3 of full torque
    yaw_rate_p: float = 8.0
    yaw_rate_i: float = 2.0
    thrust_min_frac: float = 0.08  # of full thrust; PX4 MPC_THR_MIN 0.12

    def __post_init__(self) -> None:
        for name in ("rate_loop_hz", "velocity_loop_hz", "max_speed_xy_mps", "max_speed_up_mps",
                     "max_speed_down_mps", "max_yaw_rate_rad_s", "max_rate_rad_s"):
            check_positive(name, getattr(self, name))
        check_range("max_tilt_rad", self.max_tilt_rad, 0.05, 1.2)
        check_range("thrust_min_frac", self.thrust_min_frac, 0.0, 0.5)
        gain = ("a P gain of 0 leaves the axis uncontrolled; the top is ~10x the PX4-like "
                "default, past which the discrete loop goes unstable")
        for name, (lo, hi) in INNER_LOOP_LIMITS.items():
            why = "a speed or rate a multirotor autopilot allows" if name.startswith("max_") \
                else gain
            check_range(name, getattr(self, name), lo, hi, why)


class Gains(NamedTuple):
    """Inner-loop constants: config plus what the autopilot believes about the vehicle."""

    cfg: InnerLoopConfig
    mass_kg: float  # nominal
    inertia: tuple[float, float, float]
    mix_w2: tuple[tuple[float, float, float, float], ...]  # ω_i² = mix_w2 @ (T, Mx, My, Mz)
    omega2_min: float
    omega2_max: float
    thrust_min_n: float
    thrust_max_n: float
    tan_tilt: float
    rate_k: tuple[float, ...]  # rate_loop's config constants, unpacked once per call
    yaw_ref_a: float  # exp(-dt/τ) of the yaw-rate reference at the velocity-loop rate


def make_gains(cfg: InnerLoopConfig, vp: VehicleParams) -> Gains:
    """Derive the inner-loop constants from the nominal vehicle."""
    kf = vp.thrust_coeff_n_s2
    alloc = [[1.0] * 4, [], [], []]
    for (x, y, _), spin in zip(vp.rotor_positions_frd_m(), ROTOR_SPINS, strict=True):
        alloc[1].append(-y)
        alloc[2].append(x)
        alloc[3].append(-spin * vp.torque_coeff_nm_s2 / kf)
    inv = np.linalg.inv(np.array(alloc))
    r = [[float(v) / kf for v in row] for row in inv]
    r1, r2, r3, r4 = r  # the desaturating mixer relies on this quad-X structure
    want = (r1[0], -r1[1], -r1[2], r1[3]), (r1[0], r3[1], r3[2], -r1[3]), (
        r1[0], -r3[1], -r3[2], -r1[3])
    scale = max(abs(v) for v in r1 + r3)
    if any(abs(u - v) > 1e-9 * scale for w, row in zip(want, (r2, r3, r4), strict=True)
           for u, v in zip(w, row, strict=True)):
        raise ValueError("the mixer needs a quad X: uniform thrust, rotor pairs (1, 2) and "
                         "(3, 4) with opposite roll/pitch and equal yaw parts")
    mix = tuple((a, b, c, d) for a, b, c, d in r)
    tmax = vp.max_thrust_n
    return Gains(cfg, vp.mass_kg, vp.inertia_kgm2, mix, vp.omega_min_rad_s**2,
                 vp.omega_max_rad_s**2, cfg.thrust_min_frac * tmax, tmax,
                 math.tan(cfg.max_tilt_rad),
                 (cfg.att_p, cfg.max_rate_rad_s, cfg.max_yaw_rate_rad_s, cfg.rate_i_max_rad_s2,
                  cfg.rate_i, cfg.yaw_rate_i, cfg.rate_d, cfg.rate_p, cfg.yaw_rate_p),
                 math.exp(-1.0 / (cfg.velocity_loop_hz * cfg.yaw_ref_tau_s))
                 if cfg.yaw_ref_tau_s > 0.0 else 0.0)


def clamp_velocity(cfg: InnerLoopConfig, f: float, r: float, d: float, yr: float
                   ) -> tuple[float, float, float, float]:
    """Clamp a body-velocity setpoint to the limits; non-finite entries become 0 (hold)."""
    f, r, d, yr = (v if math.isfinite(v) else 0.0 for v in (f, r, d, yr))
    h = math.hypot(f, r)
    if h > cfg.max_speed_xy_mps:
        f, r = f * cfg.max_speed_xy_mps / h, r * cfg.max_speed_xy_mps / h
    d = min(max(d, -cfg.max_speed_up_mps), cfg.max_speed_down_mps)
    yr = min(max(yr, -cfg.max_yaw_rate_rad_s), cfg.max_yaw_rate_rad_s)
    return (f, r, d, yr)


def clamp_attitude(cfg: InnerLoopConfig, roll: float, pitch: float, yr: float, thr: float
                   ) -> tuple[float, float, float, float]:
    """Clamp an attitude setpoint; non-finite entries become level / zero rate / hover-safe 0."""
    roll, pitch, yr, thr = (v if math.isfinite(v) else 0.0 for v in (roll, pitch, yr, thr))
    lim = cfg.max_tilt_rad
    return (min(max(roll, -lim), lim), min(max(pitch, -lim), lim),
            min(max(yr, -cfg.max_yaw_rate_rad_s), cfg.max_yaw_rate_rad_s),
            min(max(thr, 0.0), 1.0))


def _clip(ops: Any, x: Any, lim: float) -> Any:
    return ops.clip(x, -lim, lim)


def _wrap(ops: Any, a: Any) -> Any:
    return ops.atan2(ops.sin(a), ops.cos(a))


def velocity_loop(
    ops: Any, g: Gains, s: tuple[Any, ...], yaw: Any, sp: tuple[Any, Any, Any, Any],
    integ: tuple[Any, Any, Any, Any, Any], dt: float,
) -> tuple[tuple[Any, ...], tuple[Any, Any, Any, Any, Any]]:
    """Velocity PI → tilt-limited thrust vector → attitude setpoint.

    ``sp`` = (forward, right, down, yaw rate) in the heading frame; ``integ`` =
    (NED acceleration integrators ×3, yaw setpoint, yaw-rate reference). Returns the
    attitude command (qw, qx, qy, qz, thrust N, yaw-rate feed-forward, yaw gain) and the
    new ``integ``. The yaw setpoint advances by a reference that follows the commanded rate
    through a first-order lag (``yaw_ref_tau_s``, about the rate loop's own response): a
    heading running ahead of what the rate loop can follow would be caught up by the
    heading P term as overshoot (18 % on a 0.5 rad/s step without it, 10 % with 0.15 s).
    """
    c = g.cfg
    cy, sy = ops.cos(yaw), ops.sin(yaw)
    en = cy * sp[0] - sy * sp[1] - s[3]
    ee = sy * sp[0] + cy * sp[1] - s[4]
    ed = sp[2] - s[5]
    i_n = _clip(ops, integ[0] + c.vel_xy_i * en * dt, c.vel_xy_i_max_mps2)
    i_e = _clip(ops, integ[1] + c.vel_xy_i * ee * dt, c.vel_xy_i_max_mps2)
    i_d = _clip(ops, integ[2] + c.vel_z_i * ed * dt, c.vel_z_i_max_mps2)
    an, ae, ad = c.vel_xy_p * en + i_n, c.vel_xy_p * ee + i_e, c.vel_z_p * ed + i_d
    yr = sp[3] + (integ[4] - sp[3]) * g.yaw_ref_a
    err = _clip(ops, _wrap(ops, integ[3] + yr * dt - yaw), 0.5)
    yaw_sp = _wrap(ops, yaw + err)
    cs, ss = ops.cos(yaw_sp), ops.sin(yaw_sp)
    af, ar = cs * an + ss * ae, -ss * an + cs * ae
    up = ops.maximum(GRAVITY_MPS2 - ad, g.thrust_min_n / g.mass_kg)
    ah = ops.sqrt(af * af + ar * ar)
    k = ops.minimum(1.0, up * g.tan_tilt / ops.maximum(ah, 1e-9))
    af, ar = af * k, ar * k
    pitch = ops.atan2(-af, up)
    roll = ops.atan2(ar * ops.cos(pitch), up)
    thrust = ops.minimum(g.mass_kg * ops.sqrt(af * af + ar * ar + up * up), g.thrust_max_n)
    q = quat_from_euler(ops, roll, pitch, yaw_sp)
    return (q[0], q[1], q[2], q[3], thrust, yr, c.att_yaw_p), (i_n, i_e, i_d, yaw_sp, yr)


def attitude_command(
    ops: Any, g: Gains, yaw: Any, sp: tuple[Any, Any, Any, Any]
) -> tuple[Any, ...]:
    """Attitude command of the attitude/throttle mode: (roll, pitch, yaw rate, throttle).

    The heading is not held (yaw gain 0): yaw follows the yaw-rate setpoint alone.
    """
    q = quat_from_euler(ops, sp[0], sp[1], yaw)
    return (q[0], q[1], q[2], q[3], sp[3] * g.thrust_max_n, sp[2], 0.0)


def rate_loop(
    ops: Any, g: Gains, s: tuple[Any, ...], att: tuple[Any, ...],
    rl: tuple[Any, ...], dt: float,
) -> tuple[tuple[Any, Any, Any, Any], tuple[Any, ...]]:
    """Attitude P + rate PID + mixer → rotor speed commands.

    ``att`` is an attitude command (see :func:`velocity_loop`); ``rl`` = (rate integrators
    ×3, previous body rates ×3). Returns rotor speed commands and the new ``rl``.
    """
    clip = ops.clip
    att_p, lr, ly, li, ki, kyi, kd, kp, kyp = g.rate_k
    qw, qx, qy, qz = s[6], s[7], s[8], s[9]
    tw, tx, ty, tz = att[0], att[1], att[2], att[3]
    ew = qw * tw + qx * tx + qy * ty + qz * tz  # conj(q) ⊗ q_sp
    ex = qw * tx - qx * tw - qy * tz + qz * ty
    ey = qw * ty + qx * tz - qy * tw - qz * tx
    ez = qw * tz - qx * ty + qy * tx - qz * tw
    sg, yr = 2.0 * ops.copysign(1.0, ew), att[5]
    # attitude P plus the yaw-rate feed-forward mapped into body axes (third row of R)
    p_sp = clip(sg * att_p * ex + yr * 2.0 * (qx * qz - qw * qy), -lr, lr)
    q_sp = clip(sg * att_p * ey + yr * 2.0 * (qy * qz + qw * qx), -lr, lr)
    r_sp = clip(sg * att[6] * ez + yr * (1.0 - 2.0 * (qx * qx + qy * qy)), -ly, ly)
    p, q, r = s[10], s[11], s[12]
    ep, eq, er = p_sp - p, q_sp - q, r_sp - r
    ip = clip(rl[0] + ki * ep * dt, -li, li)
    iq = clip(rl[1] + ki * eq * dt, -li, li)
    ir = clip(rl[2] + kyi * er * dt, -li, li)
    kd = kd / dt
    ixx, iyy, izz = g.inertia
    mx = ixx * (kp * ep + ip - kd * (p - rl[3]))
    my = iyy * (kp * eq + iq - kd * (q - rl[4]))
    mz = izz * (kyp * er + ir)
    return mixer(ops, g, att[4], mx, my, mz), (ip, iq, ir, p, q, r)


#: share of the collective the mixer may give up to make room for yaw (as PX4's mixer)
YAW_THRUST_SHARE = 0.15


def mixer(ops: Any, g: Gains, thrust: Any, mx: Any, my: Any, mz: Any
          ) -> tuple[Any, Any, Any, Any]:
    """Allocate collective thrust and moments to rotors with PX4-style desaturation.

    ``g.mix_w2`` is the inverse allocation divided by the thrust coefficient, so each row
    gives ω² directly. Priorities when a motor saturates (airmode off, as PX4's default):
    roll/pitch first — squeezed only if their spread alone exceeds the motor range; then the
    collective gives way (lowered until the highest rotor fits, never raised); at a low
    collective roll/pitch are squeezed until the lowest rotor fits; yaw last — the collective
    may give up another ``YAW_THRUST_SHARE``, then yaw is scaled to what is left. Scaling,
    never clipping one rotor, keeps the direction of the roll/pitch torque, and every ω²
    ends in [ω²_min, ω²_max] by construction.

    Written for the quad-X structure make_gains checks: uniform thrust column, roll/pitch
    parts e1 (rotor 1) = -rotor 2 and e3 (rotor 3) = -rotor 4, yaw +y on rotors 1, 2 and
    -y on 3, 4.
    """
    lo, hi, sq = g.omega2_min, g.omega2_max, ops.sqrt
    mn, mxm = ops.minimum, ops.maximum
    a, _, c, _ = g.mix_w2
    e1, e3, y = a[1] * mx + a[2] * my, c[1] * mx + c[2] * my, a[3] * mz
    t = ops.clip(a[0] * thrust, lo, hi)
    m = mxm(abs(e1), abs(e3))  # the roll/pitch parts span [-m, m]
    spread = m + abs(y)
    if not ops.all((t - spread >= lo) & (t + spread <= hi)):  # else nothing saturates and
        k = mn(1.0, (hi - lo) / (2.0 * m + 1e-12))  # the steps below change nothing
        t = mn(t, hi - k * m)
        k = mn(k, (t - lo) / (m + 1e-12))
        e1, e3 = k * e1, k * e3
        f1, f3 = abs(e1), abs(e3)
        down = mxm(0.0, mn(mxm(f1 + y, f3 - y) + t - hi,
                           mn(YAW_THRUST_SHARE * t, t - k * m - lo)))
        t = t - down
        room = ops.where(y >= 0.0, mn(hi - t - f1, t - f3 - lo), mn(hi - t - f3, t - f1 - lo))
        y = y * mn(1.0, room / (abs(y) + 1e-12))
    # abs: a rounding-level negative ω² when ω_min = 0
    return sq(abs(t + e1 + y)), sq(abs(t - e1 + y)), sq(abs(t + e3 - y)), sq(abs(t - e3 - y))
