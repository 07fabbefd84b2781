"""A small discrete PID shared by the landing baseline (pid.py) and the REEF layer (reef.py).

What it does, and why each piece is there:

- **Derivative on measurement**: the D term is ``-kd * d(measurement)/dt``, not the
  derivative of the error, so a step in the setpoint gives no derivative kick (a new
  gamepad command must not jerk the vehicle).
- **Dirty derivative** (band-limited differentiator, Tustin-discretised)::

      D(s) = s / (tau s + 1)
      ydot[k] = (2 tau - dt)/(2 tau + dt) * ydot[k-1] + 2/(2 tau + dt) * (y[k] - y[k-1])

  ``tau_s`` (default 0.15 s, REEF's value) sets the bandwidth 1/tau of the differentiator,
  taming measurement noise. When the caller has the rate already (a velocity estimate),
  it passes it in and the filter is bypassed.
- **Anti-windup** by conditional integration: the integrator only moves when the output is
  not saturated, or when the error would pull it back out of saturation; its contribution
  is also clamped to ``i_limit``, and the caller can freeze it (``integrate=False``, e.g.
  outside an integration zone).
- **Output clamp** to ``[-out_limit, out_limit]``, or to a per-call ``out_range`` (the
  REEF throttle loop's range depends on the hover throttle).

The first update after ``reset()`` seeds the differentiator with the measurement, so
there is no derivative spike either.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from aerolearn.core.config import check_positive, check_range
from aerolearn.core.errors import ConfigError


@dataclass(frozen=True, slots=True)
class PidGains:
    """Gains and limits of one PID loop; units follow the loop (documented by its user)."""

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    tau_s: float = 0.15  # dirty-derivative time constant
    out_limit: float = math.inf  # symmetric output clamp
    i_limit: float = math.inf  # clamp on the integral term's contribution (ki * integral)

    def __post_init__(self) -> None:
        for key in ("kp", "ki", "kd"):
            check_range(key, getattr(self, key), 0.0, None)
        check_positive("tau_s", self.tau_s)
        check_positive("out_limit", self.out_limit)
        check_positive("i_limit", self.i_limit)
        for key in ("kp", "ki", "kd", "tau_s"):
            if math.isnan(getattr(self, key)):
                raise ConfigError(key, "must not be NaN", value=math.nan)
        for key in ("kp", "ki", "kd"):
            check_range(key, getattr(self, key), None, 1000.0,
                        "a loop gain; far above any flyable tuning of these loops")
        check_range("tau_s", self.tau_s, None, 10.0, "s, a derivative filter time constant")


def dirty_derivative_step(
    prev_rate: float, prev_y: float, y: float, dt_s: float, tau_s: float
) -> float:
    """One Tustin step of the band-limited differentiator s/(tau s + 1)."""
    a = (2.0 * tau_s - dt_s) / (2.0 * tau_s + dt_s)
    return a * prev_rate + 2.0 / (2.0 * tau_s + dt_s) * (y - prev_y)


class DirtyDerivative:
    """Stateful band-limited derivative of a signal (used when no rate is measured)."""

    def __init__(self, tau_s: float = 0.15) -> None:
        check_positive("tau_s", tau_s)
        self.tau_s = tau_s
        self._prev: float | None = None
        self.rate = 0.0

    def reset(self) -> None:
        self._prev = None
        self.rate = 0.0

    def update(self, y: float, dt_s: float) -> float:
        """Feed the next sample; returns the filtered rate (0 on the first sample)."""
        if self._prev is not None and dt_s > 0.0:
            self.rate = dirty_derivative_step(self.rate, self._prev, y, dt_s, self.tau_s)
        self._prev = y
        return self.rate


class Pid:
    """Discrete PID with derivative on measurement, dirty derivative and anti-windup."""

    def __init__(self, gains: PidGains) -> None:
        self.gains = gains
        self.integral = 0.0  # integral of the error (not multiplied by ki)
        self._deriv = DirtyDerivative(gains.tau_s)
        self.last_output = 0.0

    def reset(self) -> None:
        self.integral = 0.0
        self._deriv.reset()
        self.last_output = 0.0

    def update(
        self,
        setpoint: float,
        measurement: float,
        dt_s: float,
        *,
        measurement_rate: float | None = None,
        feedforward: float = 0.0,
        out_range: tuple[float, float] | None = None,
        integrate: bool = True,
    ) -> float:
        """Return the clamped output for this sample.

        ``measurement_rate`` (d measurement / dt), if given, replaces the dirty derivative.
        ``feedforward`` is added before the clamp (and counts for anti-windup);
        ``out_range`` (lo, hi) replaces the symmetric ``out_limit`` clamp; ``integrate=False``
        freezes the integrator for this sample (e.g. outside an integration zone).
        """
        g = self.gains
        error = setpoint - measurement
        rate = self._deriv.update(measurement, dt_s)
        if measurement_rate is not None:
            rate = measurement_rate
        unclamped = g.kp * error + g.ki * self.integral - g.kd * rate + feedforward
        lo, hi = out_range if out_range is not None else (-g.out_limit, g.out_limit)
        out = min(hi, max(lo, unclamped))
        saturated_same_way = (unclamped != out) and (error * unclamped > 0.0)
        if integrate and g.ki > 0.0 and dt_s > 0.0 and not saturated_same_way:
            lim = g.i_limit / g.ki
            self.integral = min(lim, max(-lim, self.integral + error * dt_s))
        self.last_output = out
        return out
