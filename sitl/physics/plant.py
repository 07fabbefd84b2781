"""The numeric kernel the physics modules share: gravity, the state tuple, the scalar/array
operation sets and the :class:`Plant` constants. Below :mod:`sitl.physics.dynamics` and
:mod:`sitl.physics.aero`, so neither imports the other for these names."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

GRAVITY_MPS2 = 9.80665  # standard gravity

State = tuple[Any, ...]  # the 17-tuple described above
Vec3 = tuple[float, float, float]


# Scalar forms are conditionals: builtin min/max cost ~130 ns a call, these ~40 ns.
def _where_scalar(c: bool, a: float, b: float) -> float:
    return a if c else b


def _max_scalar(a: float, b: float) -> float:
    return a if a > b else b


def _min_scalar(a: float, b: float) -> float:
    return a if a < b else b


def _clip_scalar(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)


def _clip_array(x: Any, lo: Any, hi: Any) -> Any:
    return np.minimum(np.maximum(x, lo), hi)


@dataclass(frozen=True, slots=True)
class Ops:
    """The few non-arithmetic functions the shared equations need."""

    sqrt: Callable[[Any], Any]
    sin: Callable[[Any], Any]
    cos: Callable[[Any], Any]
    atan2: Callable[[Any, Any], Any]
    maximum: Callable[[Any, Any], Any]
    minimum: Callable[[Any, Any], Any]
    where: Callable[[Any, Any, Any], Any]
    copysign: Callable[[Any, Any], Any]
    clip: Callable[[Any, Any, Any], Any]  # clip(x, lo, hi), lo <= hi
    all: Callable[[Any], bool]  # every entry true: for fast paths that give the same result


SCALAR = Ops(math.sqrt, math.sin, math.cos, math.atan2, _max_scalar, _min_scalar, _where_scalar,
             math.copysign, _clip_scalar, bool)
ARRAY = Ops(np.sqrt, np.sin, np.cos, np.arctan2, np.maximum, np.minimum, np.where, np.copysign,
            _clip_array, np.all)


class Plant(NamedTuple):
    """Constants of the true vehicle for one physics step size (payload included)."""

    mass_kg: float
    ixx: float
    iyy: float
    izz: float
    inv_inertia_dt: tuple[float, float, float]  # dt/Ixx, dt/Iyy, dt/Izz
    gyro_dt: tuple[float, float, float]  # dt (Iyy-Izz)/Ixx, dt (Izz-Ixx)/Iyy, dt (Ixx-Iyy)/Izz
    tan_c: float  # dt³/24: the x²/3 term of tan(x)/x at x = |ω| dt/2, times dt/2
    dt_per_kg: float  # dt/m: velocity change per newton over a step
    rotors_frd_m: tuple[tuple[float, float, float], ...]  # hubs relative to the true CG
    feet_frd_m: tuple[tuple[float, float, float], ...]  # gear points relative to the true CG
    k_thrust: float
    rotor_table: tuple[tuple[float, float, float, float, float], ...]  # (x, y, z,
    #   -spin k_torque, x² + y²) per rotor
    rotor_z_m: float  # the rotor plane's z below the CG (all hubs share it; negative = above)
    rotor_reach_m: float  # largest distance of a rotor hub from the CG
    radius_m: float
    body_drag: tuple[float, float, float]
    rotor_drag: float
    lag_a: float  # exp(-dt/τ)
    dt_s: float
    ground_effect: bool
    ground_effect_gain: float = 1.0  # × the (R/4z)² term of Cheeseman–Bennett (1 = the model)
