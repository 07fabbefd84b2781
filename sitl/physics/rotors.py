"""Rotor model: first-order speed lag (exact discretisation), thrust and torque ∝ ω².

The functions use only arithmetic, so they accept floats (scalar SITL) and numpy arrays
(batched SITL) alike: the two share these equations instead of copying them.
"""

from __future__ import annotations

import math
from typing import Any


def lag_factor(dt_s: float, tau_s: float) -> float:
    """exp(-dt/τ): the exact zero-order-hold discretisation of dω/dt = (ω_cmd - ω)/τ."""
    return math.exp(-dt_s / tau_s)


def motor_lag(omega: Any, omega_cmd: Any, a: float) -> Any:
    """Rotor speed after one step of length dt with ``a = lag_factor(dt, tau)``."""
    return omega_cmd + (omega - omega_cmd) * a


def thrust_n(k_thrust: float, omega: Any) -> Any:
    """Out-of-ground-effect thrust of one rotor, T = k ω²."""
    return k_thrust * omega * omega


def yaw_torque_nm(k_torque: float, spin: float, omega: Any) -> Any:
    """Reaction torque about body +z (down) of a rotor spinning ``spin`` (+1 = CW from above).

    The air is pushed the way the rotor turns, so the body is turned the other way: a CW
    rotor yaws the vehicle CCW (negative yaw rate in NED).
    """
    return -spin * k_torque * omega * omega
