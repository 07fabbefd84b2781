"""Ground-truth and sensor sample types of the SITL (frames as in aerolearn.core.types)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class TruthState:
    """Exact state of vehicle and pad at ``t_s`` — what the simulated pilot 'sees'."""

    t_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_mps: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    omega_frd_rad_s: tuple[float, float, float]
    yaw_rad: float
    altitude_m: float  # CG height above the surface directly below (pad top or floor)
    pad_pos_ned_m: tuple[float, float, float]  # centre of the pad's top surface
    pad_vel_ned_mps: tuple[float, float, float]
    # pad centre − vehicle, heading frame (x fwd, y right, z down)
    pad_rel_heading_m: tuple[float, float, float]
    rotor_speed_rad_s: tuple[float, float, float, float]
    landed: bool


@dataclass(frozen=True, slots=True)
class ImuSample:
    """Accelerometer (specific force) and gyro in the body FRD frame."""

    t_s: float
    accel_frd_mps2: tuple[float, float, float]
    gyro_frd_rad_s: tuple[float, float, float]
