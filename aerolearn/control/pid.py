"""PID landing baseline: one PID per axis on the pad-relative position error.

Law per axis (pidcore.Pid, derivative on measurement)::

    v_cmd = kp * e + ki * integral(e) - kd * v_rel

where ``e`` is the pad-relative position error (vertically: altitude minus the descending
altitude reference) and ``v_rel`` the measured velocity relative to the target point (the
band-limited derivative of the error when no velocity is known).

Gains and why (inner loop = the autopilot's velocity tracking, ~first order with time
constant tau_v ~ 0.5 s horizontally in the SITL, 0.25 s vertically):

- horizontal ``kp = 0.8 1/s, ki = 0.05 1/s^2, kd = 0.3``: with tau_v = 0.5 the closed loop
  0.5 s^2 + 1.3 s + 0.8 has real poles at -1.0 and -1.6 1/s (no overshoot, ~1 s time
  constant); the small integral removes a steady offset (e.g. a velocity-tracking bias).
  It integrates only inside ``integral_zone_m`` = 0.3 m of the target (else the long
  approach winds it up and it overshoots the pad: measured ~10 cm landing offsets without
  the zone); its term is clamped to 0.1 m/s and the output to 1 m/s.
- vertical ``kp = 1.0 1/s, ki = 0.1 1/s^2, kd = 0``: tracks the descending altitude
  reference (its rate is fed forward by the landing logic), output clamp 0.8 m/s.

Static-pad design: no pad-velocity feedforward (as the paper's baselines).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from aerolearn.control.landing import GuidedLanding, LandingLogicConfig
from aerolearn.control.pidcore import Pid, PidGains
from aerolearn.core.config import check_positive


@dataclass(frozen=True, slots=True)
class PidLandingConfig:
    """Gains of the PID baseline (units: velocity command per metre, per metre-second, ...)."""

    horizontal: PidGains = field(
        default_factory=lambda: PidGains(0.8, 0.05, 0.3, out_limit=1.0, i_limit=0.1))
    vertical: PidGains = field(
        default_factory=lambda: PidGains(1.0, 0.1, 0.0, out_limit=0.8, i_limit=0.2))
    integral_zone_m: float = 0.3  # integrate only this close to the target (per axis)
    logic: LandingLogicConfig = field(default_factory=LandingLogicConfig)

    def __post_init__(self) -> None:
        check_positive("integral_zone_m", self.integral_zone_m)


class PidAxis:
    """:class:`~aerolearn.control.AxisLaw` of the PID baseline."""

    def __init__(self, gains: PidGains, integral_zone_m: float) -> None:
        self.pid = Pid(gains)
        self.integral_zone_m = integral_zone_m

    def reset(self) -> None:
        self.pid.reset()

    def update(self, error_m: float, rate_mps: float, dt_s: float) -> float:
        # measurement = position relative to the target = -error; setpoint 0.
        return self.pid.update(0.0, -error_m, dt_s, measurement_rate=rate_mps,
                               integrate=abs(error_m) < self.integral_zone_m)


class PidLanding(GuidedLanding):
    """PID baseline behind the shared landing logic."""

    name = "pid"

    def __init__(self, cfg: PidLandingConfig | None = None) -> None:
        self.cfg = cfg or PidLandingConfig()
        h, v, zone = self.cfg.horizontal, self.cfg.vertical, self.cfg.integral_zone_m
        super().__init__(PidAxis(h, zone), PidAxis(h, zone), PidAxis(v, zone), self.cfg.logic)
