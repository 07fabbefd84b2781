"""Vehicle parameters: a frozen dataclass loaded from ``configs/vehicle.toml``.

Every entry of the TOML file is a table ``[name] value=... unit="..." source="..."``; the
loader checks that the unit is the one this module expects and that a source is given, so a
parameter can never silently change its meaning. Geometry is a PX4-numbered quad X:
rotor 1 front-right (CCW seen from above), 2 rear-left (CCW), 3 front-left (CW),
4 rear-right (CW).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aerolearn.core.config import check_positive, check_range, from_mapping, load_toml
from aerolearn.core.errors import ConfigError
from sitl.physics.plant import GRAVITY_MPS2

#: field name -> unit that the TOML entry must declare
UNITS: dict[str, str] = {
    "mass_kg": "kg",
    "inertia_kgm2": "kg m^2",
    "arm_length_m": "m",
    "rotor_height_m": "m",
    "rotor_radius_m": "m",
    "thrust_coeff_n_s2": "N/(rad/s)^2",
    "torque_coeff_nm_s2": "N m/(rad/s)^2",
    "motor_tau_s": "s",
    "omega_min_rad_s": "rad/s",
    "omega_max_rad_s": "rad/s",
    "body_drag_coeff_kg_m": "kg/m",
    "rotor_drag_coeff_kg_rad": "N/((m/s)(rad/s))",
    "gear_half_width_m": "m",
    "gear_depth_m": "m",
}

#: spin direction of rotor i about body +z (down): +1 = clockwise seen from above
ROTOR_SPINS: tuple[float, float, float, float] = (-1.0, -1.0, 1.0, 1.0)
#: unit direction of rotor i in the body x-y plane (PX4 quad X numbering)
_S = math.sqrt(0.5)
ROTOR_DIRS_XY: tuple[tuple[float, float], ...] = ((_S, _S), (-_S, -_S), (_S, -_S), (-_S, _S))


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters of the simulated quadrotor (nominal: no payload change)."""

    mass_kg: float
    inertia_kgm2: tuple[float, float, float]  # principal Ixx, Iyy, Izz about the CG
    arm_length_m: float  # CG to rotor hub, in the body x-y plane
    rotor_height_m: float  # rotor plane above the CG (positive up)
    rotor_radius_m: float
    thrust_coeff_n_s2: float  # T = k ω²
    torque_coeff_nm_s2: float  # Q = k ω² (reaction torque about the rotor axis)
    motor_tau_s: float  # first-order motor/rotor speed time constant
    omega_min_rad_s: float  # armed idle
    omega_max_rad_s: float
    body_drag_coeff_kg_m: tuple[float, float, float]  # ½ρC_dA per body axis: F = -c|u|u
    rotor_drag_coeff_kg_rad: float  # induced/blade-flapping drag: F = -k ω u_⊥ per rotor
    gear_half_width_m: float  # landing feet at (±w, ±w) in the body x-y plane
    gear_depth_m: float  # feet below the CG

    def __post_init__(self) -> None:
        check_positive("mass_kg", self.mass_kg)
        for i, v in enumerate(self.inertia_kgm2):
            check_positive(f"inertia_kgm2[{i}]", v)
        for name in ("arm_length_m", "rotor_radius_m", "thrust_coeff_n_s2", "motor_tau_s",
                     "omega_max_rad_s", "gear_half_width_m", "gear_depth_m"):
            check_positive(name, getattr(self, name))
        check_range("torque_coeff_nm_s2", self.torque_coeff_nm_s2, 0.0)
        check_range("omega_min_rad_s", self.omega_min_rad_s, 0.0, self.omega_max_rad_s)
        check_range("rotor_drag_coeff_kg_rad", self.rotor_drag_coeff_kg_rad, 0.0)
        for i, v in enumerate(self.body_drag_coeff_kg_m):
            check_range(f"body_drag_coeff_kg_m[{i}]", v, 0.0)

    @property
    def hover_omega_rad_s(self) -> float:
        """Rotor speed at which four rotors out of ground effect carry the nominal weight."""

        return math.sqrt(self.mass_kg * GRAVITY_MPS2 / (4.0 * self.thrust_coeff_n_s2))

    @property
    def max_thrust_n(self) -> float:
        """Total thrust of four rotors at full speed, out of ground effect."""
        return 4.0 * self.thrust_coeff_n_s2 * self.omega_max_rad_s**2

    def rotor_positions_frd_m(self) -> tuple[tuple[float, float, float], ...]:
        """Rotor hubs relative to the geometric centre (nominal CG), body FRD."""
        a, z = self.arm_length_m, -self.rotor_height_m
        return tuple((a * dx, a * dy, z) for dx, dy in ROTOR_DIRS_XY)

    def feet_frd_m(self) -> tuple[tuple[float, float, float], ...]:
        """Landing-gear contact points relative to the geometric centre, body FRD."""
        w, d = self.gear_half_width_m, self.gear_depth_m
        return ((w, w, d), (-w, -w, d), (w, -w, d), (-w, w, d))


def _values(raw: dict[str, Any], source: str) -> dict[str, Any]:
    """Strip the unit/source annotation of each entry after checking it."""
    out: dict[str, Any] = {}
    for name, entry in raw.items():
        if not isinstance(entry, dict) or "value" not in entry:
            raise ConfigError(name, "must be a table with value, unit and source", source=source)
        want = UNITS.get(name)
        if want is not None and entry.get("unit") != want:
            raise ConfigError(name, f"unit must be {want!r}, got {entry.get('unit')!r}",
                              source=source)
        if not str(entry.get("source", "")).strip():
            raise ConfigError(name, "needs a non-empty source note", source=source)
        out[name] = entry["value"]
    return out


def load_vehicle(path: str | Path) -> VehicleParams:
    """Load and check a vehicle parameter file."""
    raw = load_toml(path)
    return from_mapping(VehicleParams, _values(raw, str(path)), source=str(path))


def resolve_path(name: str) -> Path:
    """A config path relative to the cwd if it exists there, else to the repository root."""
    p = Path(name)
    if p.is_absolute() or p.exists():
        return p
    return Path(__file__).resolve().parents[2] / p
