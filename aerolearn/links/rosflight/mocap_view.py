"""Small pure pieces of the ROSflight link: the attitude as Euler angles, and the mocap view
of the flight that the simulated pilot watches on a ROSflight session."""

from __future__ import annotations

import math
from typing import NamedTuple


class MocapView(NamedTuple):
    """``sitl.state.TruthState``'s fields, as the ROSflight link's mocap sees them."""

    t_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_mps: tuple[float, float, float]
    quat_wxyz: tuple[float, ...]
    omega_frd_rad_s: tuple[float, ...]
    yaw_rad: float
    altitude_m: float
    pad_pos_ned_m: tuple[float, ...]
    pad_vel_ned_mps: tuple[float, float, float]
    pad_rel_heading_m: tuple[float, float, float]
    rotor_speed_rad_s: tuple[float, float, float, float]
    landed: bool



def euler_from_quat(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw
