"""Safety envelope: the last pure step before a setpoint reaches the flight stack.

Whatever produced the command (human, policy, baseline), :func:`apply_envelope` returns one
that is finite and inside the limits, and says what it changed:

- any NaN/inf component → HOLD (zero velocity), ``nan=True``;
- horizontal speed: the (forward, right) vector is scaled down to ``max_horizontal_mps``,
  keeping its direction;
- geofence: a box of half-size ``geofence_half_m`` (north and east) around home. Within
  ``fence_margin_m`` of a wall the outward velocity component is limited linearly to 0 at
  the wall; at or beyond the wall only velocity back inside is kept. Needs the vehicle's
  position and yaw (body → NED);
- ceiling: climb rate tapers to 0 over ``ceiling_margin_m`` below ``ceiling_m``;
- floor, built so that landing stays possible: descent is never forbidden inside the fence,
  but below ``slow_descent_alt_m`` the allowed descent rate tapers linearly from
  ``max_down_mps`` to ``landing_descent_mps`` at the ground. With no altitude known, the
  landing rate applies everywhere. Outside the geofence there is no descent (a vehicle
  that left the box must come back before it lands) unless ``descend_outside_fence``;
- yaw rate clamped to ``max_yaw_rate_rad_s``.

Heights (ceiling, floor) use ``VehicleState.altitude_m``, the height above the surface below.
No vehicle state (or NaN fields) disables only the checks that need it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from aerolearn.core.config import check_positive, check_range
from aerolearn.core.errors import ConfigError
from aerolearn.core.types import HOLD, EnvelopeClamp, VehicleState, VelocityCommand

ENVELOPE_LIMITS: dict[str, tuple[float, str]] = {
    "max_horizontal_mps": (20.0, "m/s; PX4's MPC_XY_VEL_MAX default is 12"),
    "max_up_mps": (10.0, "m/s; PX4's MPC_Z_VEL_MAX_UP allows up to 8"),
    "max_down_mps": (5.0, "m/s; PX4's MPC_Z_VEL_MAX_DN allows up to 4"),
    "max_yaw_rate_rad_s": (6.3, "rad/s, one turn per second"),
    "home_north_m": (1000.0, "m from the origin, within visual line of sight"),
    "home_east_m": (1000.0, "m from the origin, within visual line of sight"),
    "geofence_half_m": (1000.0, "m, within visual line of sight of the operator"),
    "ceiling_m": (120.0, "m, the 400 ft ceiling for small drones in the EU and US"),
}
"""Upper bounds a landing session's envelope is refused above (key: bound, reason)."""


@dataclass(frozen=True, slots=True)
class EnvelopeConfig:
    """Limits of the safety envelope (speeds m/s, yaw rate rad/s, distances m)."""

    max_horizontal_mps: float = 1.5
    max_up_mps: float = 1.0
    max_down_mps: float = 0.8
    max_yaw_rate_rad_s: float = 1.0
    home_north_m: float = 0.0
    home_east_m: float = 0.0
    geofence_half_m: float = 6.0
    fence_margin_m: float = 1.0
    ceiling_m: float = 6.0
    ceiling_margin_m: float = 0.5
    slow_descent_alt_m: float = 1.0
    landing_descent_mps: float = 0.3
    descend_outside_fence: bool = False

    def __post_init__(self) -> None:
        for key in ("max_horizontal_mps", "max_up_mps", "max_down_mps", "max_yaw_rate_rad_s",
                    "geofence_half_m", "fence_margin_m", "ceiling_m", "ceiling_margin_m",
                    "slow_descent_alt_m", "landing_descent_mps"):
            check_positive(key, getattr(self, key))
        check_range("fence_margin_m", self.fence_margin_m, None, self.geofence_half_m)
        check_range("ceiling_margin_m", self.ceiling_margin_m, None, self.ceiling_m)
        check_range("landing_descent_mps", self.landing_descent_mps, None, self.max_down_mps)
        for key in ("home_north_m", "home_east_m"):
            if not math.isfinite(getattr(self, key)):
                raise ConfigError(key, f"got {getattr(self, key)!r}; must be finite")
        for key, (hi, why) in ENVELOPE_LIMITS.items():
            check_range(key, getattr(self, key), -hi if key.startswith("home_") else None, hi,
                        why)
        check_range("slow_descent_alt_m", self.slow_descent_alt_m, None, self.ceiling_m,
                    "m, below the ceiling")


@dataclass(frozen=True, slots=True)
class EnvelopeReport:
    """What the envelope did to one command."""

    clamped: bool
    nan: bool
    reasons: tuple[str, ...] = ()

    @property
    def mask(self) -> EnvelopeClamp:
        """The limits that changed the command, as recorded per tick."""
        m = EnvelopeClamp.NON_FINITE if self.nan else EnvelopeClamp.NONE
        for r in self.reasons:
            m |= _CLAMP_BITS.get(r, EnvelopeClamp.NONE)
        return m


_CLAMP_BITS = {"horizontal speed": EnvelopeClamp.HORIZONTAL_SPEED,
               "geofence": EnvelopeClamp.GEOFENCE, "climb limit": EnvelopeClamp.CLIMB,
               "descent limit": EnvelopeClamp.DESCENT, "yaw rate": EnvelopeClamp.YAW_RATE}


@dataclass(frozen=True, slots=True)
class EnvelopeCounters:
    """Running totals the caller keeps (``counters = counters.add(report)``)."""

    ticks: int = 0
    clamped: int = 0
    nan: int = 0

    def add(self, report: EnvelopeReport) -> EnvelopeCounters:
        return EnvelopeCounters(
            self.ticks + 1, self.clamped + int(report.clamped), self.nan + int(report.nan)
        )


def _clip(x: float, lo: float, hi: float) -> float:
    return max(lo, min(hi, x))


def _ramp(distance_m: float, margin_m: float) -> float:
    """0 at or past the limit, 1 from ``margin_m`` inside it, linear between."""
    return _clip(distance_m / margin_m, 0.0, 1.0)


def _fence_axis(v: float, offset: float, cfg: EnvelopeConfig) -> float:
    """Limit one NED velocity component by the distance to the two walls of its axis."""
    half, margin, vmax = cfg.geofence_half_m, cfg.fence_margin_m, cfg.max_horizontal_mps
    v = min(v, vmax * _ramp(half - offset, margin))
    return max(v, -vmax * _ramp(half + offset, margin))


def _position(vehicle: VehicleState | None) -> tuple[float, float, float] | None:
    """The vehicle's (north, east, yaw), or None when any of them is unknown / not finite."""
    if vehicle is None:
        return None
    n, e, yaw = vehicle.pos_ned_m[0], vehicle.pos_ned_m[1], vehicle.yaw_rad
    return (n, e, yaw) if all(math.isfinite(x) for x in (n, e, yaw)) else None


def _horizontal(
    f: float, r: float, pose: tuple[float, float, float] | None, cfg: EnvelopeConfig
) -> tuple[float, float, list[str]]:
    reasons: list[str] = []
    speed = math.hypot(f, r)
    if speed > cfg.max_horizontal_mps:
        k = cfg.max_horizontal_mps / speed
        f, r = f * k, r * k
        reasons.append("horizontal speed")
    if pose is None:
        return f, r, reasons
    north, east, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    vn, ve = f * c - r * s, f * s + r * c
    vn2 = _fence_axis(vn, north - cfg.home_north_m, cfg)
    ve2 = _fence_axis(ve, east - cfg.home_east_m, cfg)
    if vn2 != vn or ve2 != ve:
        f, r = vn2 * c + ve2 * s, -vn2 * s + ve2 * c
        k = min(1.0, cfg.max_horizontal_mps / max(math.hypot(f, r), 1e-300))
        f, r = f * k, r * k  # the rotation back may add rounding above the limit
        reasons.append("geofence")
    return f, r, reasons


def _outside_fence(pose: tuple[float, float, float] | None, cfg: EnvelopeConfig) -> bool:
    if pose is None:
        return False
    dn, de = pose[0] - cfg.home_north_m, pose[1] - cfg.home_east_m
    return max(abs(dn), abs(de)) > cfg.geofence_half_m


def _vertical_limits(
    vehicle: VehicleState | None, outside: bool, cfg: EnvelopeConfig
) -> tuple[float, float]:
    """(max climb, max descent) rates, both >= 0."""
    alt = vehicle.altitude_m if vehicle is not None else math.nan
    if not math.isfinite(alt):
        up, down = cfg.max_up_mps, cfg.landing_descent_mps
    else:
        up = cfg.max_up_mps * _ramp(cfg.ceiling_m - alt, cfg.ceiling_margin_m)
        near = _ramp(alt, cfg.slow_descent_alt_m)
        down = cfg.landing_descent_mps + (cfg.max_down_mps - cfg.landing_descent_mps) * near
    if outside and not cfg.descend_outside_fence:
        down = 0.0
    return up, down


def apply_envelope(
    cmd: VelocityCommand, vehicle: VehicleState | None, cfg: EnvelopeConfig
) -> tuple[VelocityCommand, EnvelopeReport]:
    """The command clamped into the envelope, and what was changed (see module doc)."""
    if not cmd.is_finite():
        return HOLD, EnvelopeReport(clamped=False, nan=True, reasons=("non-finite command",))
    pose = _position(vehicle)
    f, r, reasons = _horizontal(cmd.forward_mps, cmd.right_mps, pose, cfg)
    outside = _outside_fence(pose, cfg)
    up_max, down_max = _vertical_limits(vehicle, outside, cfg)
    down = _clip(cmd.down_mps, -up_max, down_max)
    if down != cmd.down_mps:
        reasons.append("climb limit" if cmd.down_mps < 0 else "descent limit")
    yaw = _clip(cmd.yaw_rate_rad_s, -cfg.max_yaw_rate_rad_s, cfg.max_yaw_rate_rad_s)
    if yaw != cmd.yaw_rate_rad_s:
        reasons.append("yaw rate")
    out = VelocityCommand(f, r, down, yaw)
    return out, EnvelopeReport(clamped=bool(reasons), nan=False, reasons=tuple(reasons))
