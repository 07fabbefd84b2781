"""What the SITL's PX4-like autopilot reads: decoded offboard setpoints and its state.

Pure data and conversions, no networking and no flight logic: :func:`decode_setpoint` turns
the fields of one SET_POSITION_TARGET_LOCAL_NED into a :class:`Setpoint` (or says why it
cannot be flown); :class:`Snapshot` is what the autopilot knows at one instant, made from
the simulator (:func:`snapshot_from_sim`) or standing on the floor (:func:`ground_snapshot`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

from aerolearn.links.mavlink_target import euler_from_quat


@dataclass(frozen=True, slots=True)
class Setpoint:
    """One decoded SET_POSITION_TARGET_LOCAL_NED."""

    t_s: float
    kind: Literal["velocity_body", "velocity_ned", "position_ned"]
    xyz: tuple[float, float, float]
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None


_POS, _VEL, _ACC = 0b111, 0b111000, 0b111000000
_YAW, _YAW_RATE = 1024, 2048

# Range limits on what a setpoint may ask for: finite but absurd values (1e30) are refused
# like NaN ("bad") instead of flown. Generous for any multirotor this SITL models.
MAX_POSITION_M = 1000.0  # from the local origin
MAX_SPEED_MPS = 30.0  # per axis
MAX_YAW_RATE_RAD_S = 20.0
MAX_YAW_RAD = 10.0  # a heading beyond ±10 rad (±3 turns) is a unit error, not a heading


def decode_setpoint(
    t_s: float, frame: int, type_mask: int, pos: tuple[float, float, float],
    vel: tuple[float, float, float], yaw: float, yaw_rate: float,
) -> Setpoint | Literal["unsupported", "bad"]:
    """Velocity (frame 1 local NED, 8 BODY_NED) or position (frame 1) only, as PX4 accepts.

    Frame 12 (BODY_FRD) is "unsupported": real PX4 (main, 2026-03) rejects it. Non-finite or
    out-of-range values (``MAX_*`` above) are "bad".
    """
    use_yaw_rate = not type_mask & _YAW_RATE
    use_yaw = not use_yaw_rate and not type_mask & _YAW
    if type_mask & _ACC != _ACC:
        return "unsupported"
    if type_mask & _POS == _POS and not type_mask & _VEL and frame in (1, 8):
        kind: Literal["velocity_body", "velocity_ned", "position_ned"] = (
            "velocity_ned" if frame == 1 else "velocity_body")
        xyz = vel
    elif not type_mask & _POS and type_mask & _VEL == _VEL and frame == 1:
        kind, xyz = "position_ned", pos
    else:
        return "unsupported"
    used = list(xyz) + ([yaw] if use_yaw else []) + ([yaw_rate] if use_yaw_rate else [])
    if not all(math.isfinite(v) for v in used):
        return "bad"
    limit = MAX_POSITION_M if kind == "position_ned" else MAX_SPEED_MPS
    if any(abs(v) > limit for v in xyz) or (use_yaw and abs(yaw) > MAX_YAW_RAD) or (
            use_yaw_rate and abs(yaw_rate) > MAX_YAW_RATE_RAD_S):
        return "bad"
    return Setpoint(t_s, kind, xyz, yaw if use_yaw else None,
                    yaw_rate if use_yaw_rate else None)


@dataclass(frozen=True, slots=True)
class Snapshot:
    """What the autopilot knows at one instant (its estimate, plus the camera's pad)."""

    pos_ned_m: tuple[float, float, float]
    vel_ned_mps: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    rates_frd_rad_s: tuple[float, float, float]
    altitude_m: float  # above the surface below (range finder)
    accel_frd_mps2: tuple[float, float, float]
    pad_rel_heading_m: tuple[float, float, float] | None


def snapshot_from_sim(sim: Any) -> Snapshot:
    """Estimate from ``sim.vehicle_state()``, attitude from the truth, IMU and camera."""
    truth, est, imu = sim.truth(), sim.vehicle_state(), sim.imu()
    roll, pitch, _ = euler_from_quat(truth.quat_wxyz)
    tgt = sim.target_state()
    rel = tgt.pad_rel_heading_m if tgt is not None and tgt.valid else None
    return Snapshot(est.pos_ned_m, est.vel_ned_mps, truth.quat_wxyz, roll, pitch, est.yaw_rad,
                    truth.omega_frd_rad_s, est.altitude_m, imu.accel_frd_mps2, rel)


def ground_snapshot(ned_m: tuple[float, float, float], yaw_rad: float) -> Snapshot:
    """Standing level on the floor before the first take-off (the simulator is idle)."""
    q = (math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2))
    return Snapshot(ned_m, (0.0, 0.0, 0.0), q, 0.0, 0.0, yaw_rad, (0.0, 0.0, 0.0), 0.0,
                    (0.0, 0.0, -9.80665), None)
