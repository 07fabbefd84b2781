"""Small pure pieces of the ROSflight link: the attitude as Euler angles, and the mocap view
of the flight that the simulated pilot watches on a ROSflight session."""

from __future__ import annotations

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
