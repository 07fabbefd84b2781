"""The simulated pilot's settings (:class:`PilotConfig`) and belief (:class:`PilotView`).

Kept apart from :mod:`sitl.pilot.pilot` (perception, strategy, hands) and
:mod:`sitl.pilot.supervisor` (when to take over), which both read them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Literal

from aerolearn.core.config import check_positive, check_range
from aerolearn.core.errors import ConfigError

Mode = Literal["demonstrate", "supervise"]
Phase = Literal["approach", "descend", "correct"]


_POSITIVE = frozenset((
    "position_noise_tau_s", "velocity_noise_tau_s", "stick_lag_s", "approach_speed_mps",
    "approach_height_m", "height_gain_1_s", "position_gain_1_s", "descend_mps",
    "descend_speed_mps", "final_descend_mps", "align_radius_m", "final_radius_m",
    "final_resume_radius_m", "max_yaw_rate_rad_s", "release_radius_m", "release_speed_mps",
    "too_far_m"))


_UNIT_MOST = (("_rad_s", 6.3), ("_1_s", 50.0), ("_mps", 10.0), ("_rad", 3.2),
              ("_m", 50.0), ("_s", 60.0), ("_leds", 16.0))
"""Upper bounds by unit suffix (rad/s, gains 1/s, m/s, rad, m, s, LED counts)."""


def _most(name: str) -> float | None:
    return next((hi for suffix, hi in _UNIT_MOST if name.endswith(suffix)), None)


@dataclass(frozen=True, slots=True)
class PilotConfig:
    """Every knob of the simulated pilot (perception, hands, strategy, supervision)."""

    # perception: delay, slowly varying errors (std, correlation time)
    perception_delay_s: float = 0.2
    position_noise_m: float = 0.04
    height_noise_m: float = 0.03
    yaw_noise_rad: float = 0.02
    velocity_noise_mps: float = 0.03
    position_noise_tau_s: float = 2.0
    position_bias_ne_m: tuple[float, float] = (0.0, 0.0)  # a constant misjudgement (viewpoint)
    velocity_noise_tau_s: float = 0.5
    # hands
    stick_lag_s: float = 0.12
    stick_noise: float = 0.015
    # strategy
    approach_height_m: float = 1.0
    approach_speed_mps: float = 0.6
    approach_descend_mps: float = 0.15
    climb_mps: float = 0.2
    height_gain_1_s: float = 0.8
    position_gain_1_s: float = 0.8
    lead_s: float = 0.35
    pad_velocity_feedforward: float = 1.0
    align_radius_m: float = 0.2
    abort_radius_m: float = 0.5
    descend_mps: float = 0.35
    descend_speed_mps: float = 0.3
    final_descend_mps: float = 0.15
    final_height_m: float = 0.45
    final_radius_m: float = 0.1
    final_resume_radius_m: float = 0.06
    commit_height_m: float = 0.2
    # a person trims out a steady drift (a flight stack whose velocity estimate wanders, as
    # PX4's EKF does in SIH: 0.2-0.3 m/s at zero command): integral of the perceived offset
    # within ``integral_radius_m`` of the pad, at most ``integral_limit_mps``. 0 = off (the
    # in-process SITL flies the velocity it is given and needs no trim).
    position_integral_1_s2: float = 0.0
    integral_limit_mps: float = 0.4
    integral_radius_m: float = 1.0
    yaw_gain_1_s: float = 0.5
    yaw_deadband_rad: float = 0.05
    max_yaw_rate_rad_s: float = 0.3
    # supervision
    reaction_delay_s: float = 0.4
    takeover_on_buzzer: bool = True
    takeover_on_alert: bool = True
    takeover_leds: int = 3
    takeover_leds_hold_s: float = 1.0
    heads_off_growth_mps: float = 0.15
    heads_off_min_distance_m: float = 0.5
    heads_off_hold_s: float = 0.7
    too_far_m: float = 4.5
    # "descending off the pad": the pilot's own landings never go below the 1.0 m cruise
    # height outside 0.5 m of the pad, so a vehicle at 0.8 m further out is visibly wrong.
    too_low_altitude_m: float = 0.8
    too_low_radius_m: float = 0.5
    release_radius_m: float = 0.15
    release_speed_mps: float = 0.15
    release_hold_s: float = 1.0
    min_intervention_s: float = 1.0
    retake_cooldown_s: float = 2.0

    def __post_init__(self) -> None:
        for f in fields(self):  # every number finite and >= 0; rates, gains, radii > 0
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int | float):
                continue
            if not math.isfinite(v):
                raise ConfigError(f.name, f"got {v!r}; must be finite", value=v)
            if f.name in _POSITIVE:
                check_positive(f.name, v)
            check_range(f.name, v, 0.0, _most(f.name), "a human pilot's scale for this unit")
        check_range("stick_noise", self.stick_noise, 0.0, 0.5)
        check_range("position_integral_1_s2", self.position_integral_1_s2, 0.0, 5.0,
                    "a person's trim: faster than this is no longer a slow correction")
        check_range("position_bias_ne_m", math.hypot(*self.position_bias_ne_m), 0.0, 1.0)
        check_range("pad_velocity_feedforward", self.pad_velocity_feedforward, 0.0, 1.5)
        check_range("abort_radius_m", self.abort_radius_m, self.align_radius_m, None)
        check_range("final_resume_radius_m", self.final_resume_radius_m, None,
                    self.final_radius_m)
        check_range("descend_mps", self.descend_mps, self.final_descend_mps, None)


@dataclass(frozen=True, slots=True)
class PilotView:
    """What the pilot believes at ``t_s``: heading frame (x forward, y right), pad − vehicle."""

    t_s: float
    rel_fwd_m: float
    rel_right_m: float
    height_m: float  # CG above the pad's top surface
    altitude_m: float  # CG above whatever is below
    yaw_rad: float
    rel_vel_fwd_mps: float  # rate of change of the relative position
    rel_vel_right_mps: float
    pad_vel_fwd_mps: float
    pad_vel_right_mps: float

    @property
    def distance_m(self) -> float:
        return math.hypot(self.rel_fwd_m, self.rel_right_m)

    @property
    def closing_mps(self) -> float:
        """Rate at which the horizontal distance grows (> 0: heading off)."""
        d = self.distance_m
        if d < 1e-6:
            return 0.0
        dot = self.rel_fwd_m * self.rel_vel_fwd_mps + self.rel_right_m * self.rel_vel_right_mps
        return dot / d
