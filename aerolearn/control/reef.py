"""Companion-side velocity/altitude controller of the ROSFlight path (REEF-style).

ROSFlight offboard takes roll / pitch / yaw rate / throttle; velocity and altitude control
is the companion's job (docs/design.md §5). This is the paper's REEF layer (uf-reef-avl
reef_control + reef_adaptive_control), written from its published description:

Cascaded PIDs (pidcore.Pid: dirty derivative tau = 0.15 s, derivative on measurement,
conditional-integration anti-windup), all in the heading frame, NED sense (down positive):

- altitude -> vertical velocity: the down-velocity setpoint is integrated into an altitude
  setpoint ``h_sp`` (kept within ``altitude_lead_m`` of the estimate), and
  ``w_cmd = down_sp + PID_alt(h - h_sp)`` (gains 0.75, 0.05, 0; clamp ``max_w_mps``), so a
  zero setpoint holds altitude and a non-zero one is tracked with feedforward;
- vertical velocity -> z acceleration: ``a_z = PID_w(w_cmd - w)`` (0.6, 0.2, 0);
- body velocities -> x/y acceleration: ``a_x = PID_u(u_sp - u)`` (0.3, 0.025, 0),
  ``a_y = PID_v(v_sp - v)`` (0.34, 0.03, 0.005);
- yaw -> yaw rate (only when the caller passes ``yaw_rad``): the yaw-rate setpoint is
  integrated into a yaw setpoint, ``r = r_sp + PID_yaw(yaw_sp - yaw)`` (0.7, 0.08, 0.01);
  without ``yaw_rad`` the yaw-rate setpoint passes through.

Accelerations are *normalised* (units of g, NED): for small angles the tilt needed for a
horizontal acceleration ``a`` g is ``a`` rad. Output mapping::

    roll  = clamp(a_y, +-max_roll_rad)          pitch = clamp(-a_x, +-max_pitch_rad)
    throttle = clamp(hover_throttle * (1 - a_z) / (cos roll cos pitch), 0, 1)

The hover-throttle term: thrust must be (1 - a_z) weights along the vertical, i.e.
``hover_throttle * (1 - a_z)`` throttle if thrust is proportional to throttle; this is the
brief's ``throttle = clamp(-a_z', 0, 1)`` with ``a_z'`` in throttle units including the
equilibrium. ``hover_throttle`` is a config value (from the vehicle's parameters, see
:func:`hover_throttle_for`), never a constant in code. The a_z loop's output range is
derived from it, so its anti-windup acts exactly when the throttle saturates.

MRAC option (``mrac=True``): an adaptive term per axis (u, v, w) is added to the PID's
acceleration, after Narendra & Annaswamy's output-feedback MRAC as REEF uses it. Each axis
has a reference model ``W_m(s)`` of relative degree one and unity DC gain (poles and zeros
in :class:`MracAxisModel`; u, v third order, w second order as in REEF's notes), driven by
the axis's velocity setpoint ``r``. State-variable filters ``[1, s, ..]/Z(s)`` (``Z`` =
the model's monic numerator) of the plant input ``u`` (total acceleration command) and
output ``y`` (measured velocity) form the regressor::

    w = [y, F(y), F(u), r, 1],    e = y_m - y,    theta' = gamma * e * w
    u_ad = clamp(theta' w, +-out_limit (0.5 g));  each theta_i projected onto +-theta_limit
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from aerolearn.control.landing import wrap_pi
from aerolearn.control.pidcore import Pid, PidGains
from aerolearn.core.config import check_positive, check_range
from aerolearn.core.errors import ConfigError
from aerolearn.core.types import VelocityCommand

GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True, slots=True)
class AttitudeThrottle:
    """ROSFlight ROLL_PITCH_YAWRATE_THROTTLE command."""

    roll_rad: float
    pitch_rad: float
    yaw_rate_rad_s: float
    throttle: float  # 0..1


@dataclass(frozen=True, slots=True)
class MracAxisModel:
    """Reference model (poles/zeros as positive rates: s = -p) and adaptation of one axis."""

    poles_rad_s: tuple[float, ...]
    zeros_rad_s: tuple[float, ...]
    gamma: float = 0.5
    theta_limit: float = 1.0
    out_limit: float = 0.5

    def __post_init__(self) -> None:
        if len(self.zeros_rad_s) != len(self.poles_rad_s) - 1 or not self.poles_rad_s:
            raise ConfigError("zeros_rad_s",
                              "needs exactly one zero fewer than poles (relative degree 1)")
        for i, p in enumerate(self.poles_rad_s):
            check_positive(f"poles_rad_s[{i}]", p)
        for i, z in enumerate(self.zeros_rad_s):
            check_positive(f"zeros_rad_s[{i}]", z)
        check_range("gamma", self.gamma, 0.0, 100.0, "an adaptation gain")
        check_positive("theta_limit", self.theta_limit)
        check_range("theta_limit", self.theta_limit, None, 1000.0, "a parameter projection bound")
        check_positive("out_limit", self.out_limit)
        check_range("out_limit", self.out_limit, None, 10.0, "the adaptive term's clamp")


@dataclass(frozen=True, slots=True)
class ReefMracConfig:
    """Per-axis MRAC models.

    Defaults: the nominal SITL vehicle's closed-loop step responses under the default PIDs
    (0.5 m/s forward / right, 0.3 m/s down), least-squares fitted with the relative degree
    held at one (second zero fixed at 15 rad/s): u, v ~ a slow PI-integrator pole/zero pair
    near 0.09-0.1 rad/s and a double pole near 5 rad/s; w second order.
    """

    u: MracAxisModel = field(
        default_factory=lambda: MracAxisModel((0.09, 4.9, 4.9), (0.1, 15.0), gamma=0.2))
    v: MracAxisModel = field(
        default_factory=lambda: MracAxisModel((0.09, 5.6, 5.6), (0.095, 15.0), gamma=0.2))
    w: MracAxisModel = field(
        default_factory=lambda: MracAxisModel((1.3, 4.8), (0.95,), gamma=1.0))


@dataclass(frozen=True, slots=True)
class ReefConfig:
    """REEF velocity/altitude controller (docs/design.md §5 defaults)."""

    u: PidGains = field(default_factory=lambda: PidGains(0.3, 0.025, 0.0))
    v: PidGains = field(default_factory=lambda: PidGains(0.34, 0.03, 0.005))
    w: PidGains = field(default_factory=lambda: PidGains(0.6, 0.2, 0.0))
    altitude: PidGains = field(default_factory=lambda: PidGains(0.75, 0.05, 0.0))
    yaw: PidGains = field(default_factory=lambda: PidGains(0.7, 0.08, 0.01))
    hover_throttle: float = 0.5  # throttle holding the nominal vehicle in hover: from its params
    max_roll_rad: float = 0.25
    max_pitch_rad: float = 0.25
    max_yaw_rate_rad_s: float = 2.0
    max_w_mps: float = 1.0
    altitude_lead_m: float = 0.5
    yaw_lead_rad: float = 0.5
    mrac: bool = False
    mrac_models: ReefMracConfig = field(default_factory=ReefMracConfig)

    def __post_init__(self) -> None:
        check_range("hover_throttle", self.hover_throttle, 0.05, 0.95)
        for axis in ("u", "v", "w", "altitude", "yaw"):
            if not getattr(self, axis).kp > 0:
                raise ConfigError(f"{axis}.kp", "got 0; must be > 0 (a P gain of 0 leaves "
                                  "the axis uncontrolled)", value=0.0)
        for key in ("max_roll_rad", "max_pitch_rad", "max_yaw_rate_rad_s", "max_w_mps",
                    "altitude_lead_m", "yaw_lead_rad"):
            check_positive(key, getattr(self, key))
        for key, hi in (("max_roll_rad", 1.2), ("max_pitch_rad", 1.2), ("max_yaw_rate_rad_s", 6.3),
                        ("max_w_mps", 10.0), ("altitude_lead_m", 10.0), ("yaw_lead_rad", 3.2)):
            check_range(key, getattr(self, key), None, hi, "tilt ≤ ~70°, a multirotor's rates")


def hover_throttle_for(mass_kg: float, max_thrust_n: float, *, quadratic: bool = False) -> float:
    """Hover throttle: weight / max thrust (thrust ~ throttle) or its sqrt (speed ~ throttle)."""
    ratio = mass_kg * GRAVITY_MPS2 / max_thrust_n
    return math.sqrt(ratio) if quadratic else ratio


def _zoh(a: np.ndarray, b: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of x' = a x + b u."""
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n], m[:n, n] = a, b
    e = scipy.linalg.expm(m * dt_s)
    return e[:n, :n], e[:n, n]


def _companion(roots: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Controllable canonical (A, coefficients) of prod (s + r_i); coefficients low -> high."""
    coeffs = np.poly([-r for r in roots])[::-1]  # c0 .. cn (cn = 1)
    n = len(roots)
    a = np.zeros((n, n))
    a[:-1, 1:] = np.eye(n - 1)
    a[-1, :] = -coeffs[:-1]
    return a, coeffs


class AdaptiveAugment:
    """One axis of the REEF MRAC: reference model, regressor filters, theta update."""

    def __init__(self, model: MracAxisModel) -> None:
        self.model = model
        self._am, den = _companion(model.poles_rad_s)
        if model.zeros_rad_s:
            self._af, num = _companion(model.zeros_rad_s)
        else:
            self._af, num = np.zeros((0, 0)), np.ones(1)
        self._num0 = float(num[0])
        gain = den[0] / num[0]  # unity DC gain
        self._cm = gain * np.concatenate([num, np.zeros(len(den) - 1 - len(num))])
        self._cache: dict[float, tuple[np.ndarray, ...]] = {}
        self.reset()

    def reset(self) -> None:
        n, nf = self._am.shape[0], self._af.shape[0]
        self.x_m, self.f_y, self.f_u = np.zeros(n), np.zeros(nf), np.zeros(nf)
        self.theta = np.zeros(2 * nf + 3)
        self.error = 0.0
        self._started = False

    def _disc(self, dt_s: float) -> tuple[np.ndarray, ...]:
        key = round(dt_s, 5)
        if key not in self._cache:
            bm = np.zeros(self._am.shape[0])
            bm[-1] = 1.0
            am_d, bm_d = _zoh(self._am, bm, key)
            bf = np.zeros(self._af.shape[0])
            if bf.size:
                bf[-1] = 1.0
            af_d, bf_d = _zoh(self._af, bf, key) if bf.size else (self._af, bf)
            self._cache[key] = (am_d, bm_d, af_d, bf_d)
        return self._cache[key]

    def output(self, r: float, y: float) -> float:
        """Adaptive term for this tick (regressor from the current filter states)."""
        if not self._started:  # start model and output filter at rest at the measured output
            self.x_m = self._steady_state(y)
            if self.f_y.size:
                self.f_y[0] = y / self._num0
            self._started = True
        reg = self._regressor(r, y)
        lim = self.model.out_limit
        return min(lim, max(-lim, float(self.theta @ reg)))

    def adapt(self, r: float, y: float, u_total: float, dt_s: float) -> None:
        """theta' = gamma e w (then projection), and propagate model and filters by dt."""
        if dt_s <= 0.0 or not self._started:
            return
        am_d, bm_d, af_d, bf_d = self._disc(dt_s)
        self.error = float(self._cm @ self.x_m) - y
        reg = self._regressor(r, y)
        lim = self.model.theta_limit
        self.theta = np.clip(self.theta + dt_s * self.model.gamma * self.error * reg, -lim, lim)
        self.x_m = am_d @ self.x_m + bm_d * r
        if bf_d.size:
            self.f_y = af_d @ self.f_y + bf_d * y
            self.f_u = af_d @ self.f_u + bf_d * u_total

    def _regressor(self, r: float, y: float) -> np.ndarray:
        return np.concatenate([[y], self.f_y, self.f_u, [r, 1.0]])

    def _steady_state(self, y: float) -> np.ndarray:
        """Model state whose output is ``y`` at rest (x = [y/c0 * ..., 0, ...])."""
        x = np.zeros(self._am.shape[0])
        x[0] = y / self._cm[0]
        return x


class ReefVelocityController:
    """Velocity setpoint -> roll / pitch / yaw rate / throttle (REEF cascade, optional MRAC)."""

    def __init__(self, cfg: ReefConfig | None = None) -> None:
        self.cfg = cfg or ReefConfig()
        c = self.cfg
        self.pid_u, self.pid_v, self.pid_w = Pid(c.u), Pid(c.v), Pid(c.w)
        self.pid_alt, self.pid_yaw = Pid(c.altitude), Pid(c.yaw)
        m = c.mrac_models
        self.adaptive = (AdaptiveAugment(m.u), AdaptiveAugment(m.v), AdaptiveAugment(m.w))
        self.reset()

    def reset(self) -> None:
        for pid in (self.pid_u, self.pid_v, self.pid_w, self.pid_alt, self.pid_yaw):
            pid.reset()
        for ad in self.adaptive:
            ad.reset()
        self.alt_sp_m: float | None = None
        self.yaw_sp_rad: float | None = None  # unwrapped, like _yaw_cont
        self._yaw_prev: float | None = None
        self._yaw_cont = 0.0

    def update(
        self,
        setpoint: VelocityCommand,
        vel_heading_mps: tuple[float, float, float],
        altitude_m: float,
        dt_s: float,
        *,
        yaw_rad: float | None = None,
    ) -> AttitudeThrottle:
        """One control step; ``vel_heading_mps`` = (forward, right, down)."""
        c = self.cfg
        u, v, w = vel_heading_mps
        w_cmd = self._altitude_loop(setpoint.down_mps, altitude_m, w, dt_s)
        lo_az = 1.0 - 1.0 / c.hover_throttle  # a_z that gives throttle 1 at level attitude
        pitch_lim, roll_lim = (-c.max_pitch_rad, c.max_pitch_rad), (-c.max_roll_rad, c.max_roll_rad)
        a_x = self.pid_u.update(setpoint.forward_mps, u, dt_s, out_range=pitch_lim)
        a_y = self.pid_v.update(setpoint.right_mps, v, dt_s, out_range=roll_lim)
        a_z = self.pid_w.update(w_cmd, w, dt_s, out_range=(lo_az, 1.0))
        if c.mrac:
            a_x, a_y, a_z = self._augment((setpoint.forward_mps, setpoint.right_mps, w_cmd),
                                          (u, v, w), (a_x, a_y, a_z), dt_s)
        roll = min(c.max_roll_rad, max(-c.max_roll_rad, a_y))
        pitch = min(c.max_pitch_rad, max(-c.max_pitch_rad, -a_x))
        thr = c.hover_throttle * (1.0 - a_z) / (math.cos(roll) * math.cos(pitch))
        yaw_rate = self._yaw_loop(setpoint.yaw_rate_rad_s, yaw_rad, dt_s)
        return AttitudeThrottle(roll, pitch, yaw_rate, min(1.0, max(0.0, thr)))

    def _altitude_loop(self, down_sp: float, altitude_m: float, w: float, dt_s: float) -> float:
        c = self.cfg
        if self.alt_sp_m is None:
            self.alt_sp_m = altitude_m
        sp = self.alt_sp_m - down_sp * dt_s
        self.alt_sp_m = min(altitude_m + c.altitude_lead_m, max(altitude_m - c.altitude_lead_m, sp))
        # NED: z = -h; the loop drives z to z_sp and outputs a down velocity
        return self.pid_alt.update(-self.alt_sp_m, -altitude_m, dt_s, measurement_rate=w,
                                   feedforward=down_sp, out_range=(-c.max_w_mps, c.max_w_mps))

    def _yaw_loop(self, rate_sp: float, yaw_rad: float | None, dt_s: float) -> float:
        """Yaw-rate setpoint -> integrated yaw setpoint -> PID on the unwrapped yaw."""
        c = self.cfg
        lim = c.max_yaw_rate_rad_s
        if yaw_rad is None:
            return min(lim, max(-lim, rate_sp))
        if self.yaw_sp_rad is None or self._yaw_prev is None:
            self._yaw_cont, self.yaw_sp_rad = yaw_rad, yaw_rad
        else:
            self._yaw_cont += wrap_pi(yaw_rad - self._yaw_prev)
        self._yaw_prev = yaw_rad
        sp = self.yaw_sp_rad + rate_sp * dt_s
        lead = c.yaw_lead_rad
        self.yaw_sp_rad = min(self._yaw_cont + lead, max(self._yaw_cont - lead, sp))
        return self.pid_yaw.update(self.yaw_sp_rad, self._yaw_cont, dt_s, feedforward=rate_sp,
                                   out_range=(-lim, lim))

    def _augment(self, r: tuple[float, float, float], y: tuple[float, float, float],
                 a: tuple[float, float, float], dt_s: float) -> tuple[float, float, float]:
        out = []
        for ad, ri, yi, ai in zip(self.adaptive, r, y, a, strict=True):
            total = ai + ad.output(ri, yi)
            ad.adapt(ri, yi, total, dt_s)
            out.append(total)
        return out[0], out[1], out[2]
