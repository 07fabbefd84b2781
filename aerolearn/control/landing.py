"""The landing logic the baselines share: the controller interface (:class:`ControlInput` →
:class:`~aerolearn.core.types.VelocityCommand`), :class:`GuidedLanding` and its descent law.

See :mod:`aerolearn.control` for the landing logic in words.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Protocol

from aerolearn.control.pidcore import DirtyDerivative
from aerolearn.core.config import check_positive, check_range
from aerolearn.core.errors import ConfigError
from aerolearn.core.types import TargetState, VehicleState, VelocityCommand


@dataclass(frozen=True, slots=True)
class ControlInput:
    """What the daemon has each tick (heading frame: x forward, y right, z down)."""

    pad_rel_heading_m: tuple[float, float, float]  # pad centre minus vehicle
    yaw_rad: float
    altitude_m: float  # estimated height above the surface below, positive up
    vel_heading_mps: tuple[float, float, float] | None = None  # (fwd, right, down), if known
    pad_valid: bool = True

    @staticmethod
    def from_states(vehicle: VehicleState, target: TargetState | None) -> ControlInput:
        """The input from the link's latest states (velocity rotated into the heading frame)."""
        c, s = math.cos(vehicle.yaw_rad), math.sin(vehicle.yaw_rad)
        vn, ve, vd = vehicle.vel_ned_mps
        vel = (c * vn + s * ve, -s * vn + c * ve, vd)
        valid = target is not None and target.valid
        rel = target.pad_rel_heading_m if target is not None else (0.0, 0.0, 0.0)
        return ControlInput(rel, vehicle.yaw_rad, vehicle.altitude_m, vel, valid)


class LandingController(Protocol):
    """A controller that lands the vehicle from pad-relative observations."""

    def reset(self) -> None:
        """Forget all internal state (new episode)."""
        ...

    def act(self, obs: ControlInput, dt_s: float) -> VelocityCommand:
        """The velocity command for this tick; ``dt_s`` is the time since the last call."""
        ...


class AxisLaw(Protocol):
    """One axis of a landing controller: position error -> velocity command."""

    def reset(self) -> None:
        ...

    def update(self, error_m: float, rate_mps: float, dt_s: float) -> float:
        """``error_m`` = target - position along the axis; ``rate_mps`` = velocity relative
        to the target point; returns the velocity command relative to the target point."""
        ...


class LandingPhase(enum.IntEnum):
    """Where the shared landing logic is (for logs and tests)."""

    ALIGN = 0  # too far off the pad to descend: hold altitude, correct
    DESCEND = 1  # descending, rate scaled by the horizontal error
    FINAL = 2  # under final_altitude_m: slow committed descent
    NO_TARGET = 3  # pad not seen: hold


@dataclass(frozen=True, slots=True)
class LandingLogicConfig:
    """Shared landing logic of the baselines (see module doc)."""

    descend_radius_m: float = 0.15
    hold_radius_m: float = 0.40
    descent_rate_mps: float = 0.35
    slow_altitude_m: float = 1.0
    final_altitude_m: float = 0.40
    final_rate_mps: float = 0.15
    final_radius_m: float = 0.30
    max_speed_mps: float = 1.0  # horizontal command norm clamp
    max_vertical_mps: float = 0.8
    ref_lead_m: float = 0.30
    yaw_gain_1_s: float = 0.8  # heading hold: yaw rate = -k * yaw error
    max_yaw_rate_rad_s: float = 0.5

    def __post_init__(self) -> None:
        for key in ("descend_radius_m", "descent_rate_mps", "final_rate_mps", "final_radius_m",
                    "max_speed_mps", "max_vertical_mps", "ref_lead_m", "max_yaw_rate_rad_s"):
            check_positive(key, getattr(self, key))
        check_range("hold_radius_m", self.hold_radius_m, self.descend_radius_m, None)
        check_range("final_altitude_m", self.final_altitude_m, 0.0, self.slow_altitude_m)
        check_range("yaw_gain_1_s", self.yaw_gain_1_s, 0.0, None)
        if self.hold_radius_m == self.descend_radius_m:
            raise ConfigError("hold_radius_m", "must be > descend_radius_m",
                              value=self.hold_radius_m)


def wrap_pi(angle_rad: float) -> float:
    """Angle wrapped into [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def descent_rate_mps(
    cfg: LandingLogicConfig, altitude_m: float, horiz_err_m: float
) -> tuple[float, LandingPhase]:
    """Allowed descent rate (down positive) and phase for this altitude and horizontal error."""
    if altitude_m <= cfg.final_altitude_m:
        if horiz_err_m <= cfg.final_radius_m:
            return cfg.final_rate_mps, LandingPhase.FINAL
        return 0.0, LandingPhase.ALIGN
    gate = (cfg.hold_radius_m - horiz_err_m) / (cfg.hold_radius_m - cfg.descend_radius_m)
    gate = min(1.0, max(0.0, gate))
    span = cfg.slow_altitude_m - cfg.final_altitude_m
    blend = 1.0 if span <= 0.0 else min(1.0, max(0.0, (altitude_m - cfg.final_altitude_m) / span))
    rate = cfg.final_rate_mps + (cfg.descent_rate_mps - cfg.final_rate_mps) * blend
    return rate * gate, (LandingPhase.DESCEND if gate > 0.0 else LandingPhase.ALIGN)


class GuidedLanding:
    """The shared landing logic around three :class:`AxisLaw` (forward, right, down)."""

    name = "guided"

    def __init__(self, forward: AxisLaw, right: AxisLaw, down: AxisLaw,
                 logic: LandingLogicConfig | None = None) -> None:
        self.logic = logic or LandingLogicConfig()
        self._laws = (forward, right, down)
        self._rates = (DirtyDerivative(), DirtyDerivative(), DirtyDerivative())
        self.reset()

    def reset(self) -> None:
        for law in self._laws:
            law.reset()
        for d in self._rates:
            d.reset()
        self.alt_ref_m: float | None = None
        self.yaw_ref_rad: float | None = None
        self.phase = LandingPhase.ALIGN

    def act(self, obs: ControlInput, dt_s: float) -> VelocityCommand:
        cfg = self.logic
        if self.alt_ref_m is None or self.yaw_ref_rad is None:
            self.alt_ref_m, self.yaw_ref_rad = obs.altitude_m, obs.yaw_rad
        yaw_rate = -cfg.yaw_gain_1_s * wrap_pi(obs.yaw_rad - self.yaw_ref_rad)
        yaw_rate = min(cfg.max_yaw_rate_rad_s, max(-cfg.max_yaw_rate_rad_s, yaw_rate))
        if not obs.pad_valid or not _finite(obs):
            self.phase = LandingPhase.NO_TARGET
            return VelocityCommand(0.0, 0.0, 0.0, yaw_rate)
        ex, ey = obs.pad_rel_heading_m[0], obs.pad_rel_heading_m[1]
        rate, self.phase = descent_rate_mps(cfg, obs.altitude_m, math.hypot(ex, ey))
        ref = self.alt_ref_m - rate * dt_s
        lead = cfg.ref_lead_m
        self.alt_ref_m = min(obs.altitude_m + lead, max(obs.altitude_m - lead, ref))
        errors = (ex, ey, obs.altitude_m - self.alt_ref_m)  # down axis: too high -> go down
        ff = (0.0, 0.0, rate)
        out = [self._axis(i, errors[i], ff[i], obs, dt_s) for i in range(3)]
        fwd, right = _clamp_norm(out[0], out[1], cfg.max_speed_mps)
        down = min(cfg.max_vertical_mps, max(-cfg.max_vertical_mps, out[2]))
        return VelocityCommand(fwd, right, down, yaw_rate)

    def _axis(self, i: int, error_m: float, ff_mps: float, obs: ControlInput, dt_s: float) -> float:
        """One axis: relative rate from the measured velocity (or a dirty derivative), law, + ff."""
        est = self._rates[i].update(-error_m, dt_s)
        rate = est if obs.vel_heading_mps is None else obs.vel_heading_mps[i] - ff_mps
        return self._laws[i].update(error_m, rate, dt_s) + ff_mps


def _finite(obs: ControlInput) -> bool:
    vals = (*obs.pad_rel_heading_m, obs.yaw_rad, obs.altitude_m, *(obs.vel_heading_mps or ()))
    return all(math.isfinite(v) for v in vals)


def _clamp_norm(x: float, y: float, limit: float) -> tuple[float, float]:
    n = math.hypot(x, y)
    return (x, y) if n <= limit else (x * limit / n, y * limit / n)
