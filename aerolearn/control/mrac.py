"""MRAC landing baseline: Lyapunov-based model-reference adaptive control per axis.

Plant, as seen by the landing logic (per axis, relative to the target point)::

    x = [p, v]      p = position relative to the target (m) = -error, v = velocity (m/s)
    x' = A x + b lam (u + d)      A = [[0, 1], [0, -1/tau]],  b = [0, 1/tau]

with the inner loop's lag ``tau``, gain ``lam > 0`` and a velocity bias ``d`` unknown
(nominal: tau0 = 0.5 s horizontally, 0.25 s vertically, as measured in the SITL; lam = 1,
d = 0).

Reference model (desired closed loop, a critically damped second-order response)::

    x_m' = A_m x_m + b_m r      A_m = [[0, 1], [-w^2, -2 z w]],  b_m = [0, w^2]
    w = 1.2 rad/s (vertical 1.5), z = 1.0;  r = 0 when landing (target = pad centre);
    x_m starts at the first measured x, so e starts at 0.

Control and update law (Lavretsky & Wise, "Robust and Adaptive Control", ch. 9)::

    u      = kx' x + kr r + th
    e      = x - x_m,      s = e' P [0, 1]'      with A_m' P + P A_m = -I
    kx'    = -gamma_x * x * s
    kr'    = -gamma_r * r * s
    th'    = -gamma_b * s

integrated with forward Euler at the tick period. The ideal gains exist because A_m - A is
in the span of b (matching condition); the nominal ones, used as the initial values, are
``kx0 = tau0 [-w^2, 1/tau0 - 2 z w]``, ``kr0 = tau0 w^2`` (horizontal: kx0 = [-0.72, -0.2],
kr0 = 0.72). Adaptation rates: gamma_x = (0.5, 0.5), gamma_r = 0.5, gamma_b = 0.3 — slow
on purpose: a landing lasts ~10 s, so the baseline flies mostly on its nominal gains and
adapts the bias first. Robustness modifications:

- **projection** onto a box: after each step every parameter is clamped to its bounds
  (kx_p in [-2, 0], kx_v in [-1, 1], kr in [0, 2], th in [-0.3, 0.3] m/s), so the
  parameters stay bounded whatever the noise;
- a **dead zone** ``|s| < dead_zone`` (measurement noise alone does not adapt);
- adaptation is **frozen while the command saturates** (the plant cannot follow the model).

Static-pad design: no pad-velocity feedforward.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from aerolearn.control.landing import GuidedLanding, LandingLogicConfig
from aerolearn.core.config import check_positive, check_range
from aerolearn.core.errors import ConfigError


@dataclass(frozen=True, slots=True)
class MracAxisConfig:
    """Reference model, nominal plant, adaptation rates and bounds of one MRAC axis."""

    tau0_s: float = 0.5  # nominal velocity lag (SITL horizontal ~0.5 s, vertical ~0.25 s)
    omega_rad_s: float = 1.2
    zeta: float = 1.0
    gamma_x: tuple[float, float] = (0.5, 0.5)
    gamma_r: float = 0.5
    gamma_b: float = 0.3
    kx_bounds: tuple[tuple[float, float], tuple[float, float]] = ((-2.0, 0.0), (-1.0, 1.0))
    kr_bounds: tuple[float, float] = (0.0, 2.0)
    bias_bound_mps: float = 0.3
    dead_zone: float = 0.005
    out_limit_mps: float = 1.0

    def __post_init__(self) -> None:
        for key in ("tau0_s", "omega_rad_s", "zeta", "out_limit_mps", "bias_bound_mps"):
            check_positive(key, getattr(self, key))
        for i, g in enumerate(self.gamma_x):
            check_range(f"gamma_x[{i}]", g, 0.0, None)
        check_range("gamma_r", self.gamma_r, 0.0, None)
        check_range("gamma_b", self.gamma_b, 0.0, None)
        check_range("dead_zone", self.dead_zone, 0.0, None)
        k0, r0 = nominal_gains(self)
        for i, ((lo, hi), k) in enumerate(zip(self.kx_bounds, k0, strict=True)):
            if not lo <= k <= hi:
                raise ConfigError(f"kx_bounds[{i}]", f"{(lo, hi)} must hold the nominal {k:.3f}")
        if not self.kr_bounds[0] <= r0 <= self.kr_bounds[1]:
            raise ConfigError("kr_bounds", f"{self.kr_bounds} must hold the nominal {r0:.3f}")


@dataclass(frozen=True, slots=True)
class MracLandingConfig:
    """The MRAC baseline: one axis design for the horizontal axes, one for the vertical."""

    horizontal: MracAxisConfig = field(default_factory=MracAxisConfig)
    vertical: MracAxisConfig = field(
        default_factory=lambda: MracAxisConfig(tau0_s=0.25, omega_rad_s=1.5, out_limit_mps=0.8))
    logic: LandingLogicConfig = field(default_factory=LandingLogicConfig)


def nominal_gains(cfg: MracAxisConfig) -> tuple[tuple[float, float], float]:
    """Matching gains (kx, kr) for the nominal plant (tau0, lam = 1)."""
    w, z, t = cfg.omega_rad_s, cfg.zeta, cfg.tau0_s
    return (-t * w * w, 1.0 - 2.0 * z * w * t), t * w * w


def reference_matrices(cfg: MracAxisConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A_m, b_m, P) of the reference model, P solving A_m' P + P A_m = -I."""
    w, z = cfg.omega_rad_s, cfg.zeta
    a_m = np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]])
    b_m = np.array([0.0, w * w])
    p = scipy.linalg.solve_continuous_lyapunov(a_m.T, -np.eye(2))
    return a_m, b_m, p


class MracAxis:
    """One MRAC axis; usable as an :class:`~aerolearn.control.AxisLaw` (r = 0)."""

    def __init__(self, cfg: MracAxisConfig) -> None:
        self.cfg = cfg
        self._a_m, self._b_m, p = reference_matrices(cfg)
        self._pb = p[:, 1].copy()  # P [0, 1]'
        self.reset()

    def reset(self) -> None:
        k0, r0 = nominal_gains(self.cfg)
        self.kx = np.array(k0, dtype=float)
        self.kr = r0
        self.bias_mps = 0.0
        self.x_m: np.ndarray | None = None
        self.tracking_error = np.zeros(2)

    @property
    def params(self) -> tuple[float, float, float, float]:
        """(kx_p, kx_v, kr, bias) — the adapted parameters."""
        return (float(self.kx[0]), float(self.kx[1]), self.kr, self.bias_mps)

    def update(self, error_m: float, rate_mps: float, dt_s: float) -> float:
        return self.step(0.0, -error_m, rate_mps, dt_s)

    def step(self, r_m: float, p_m: float, v_mps: float, dt_s: float) -> float:
        """Command for position ``p_m``/velocity ``v_mps`` tracking the model driven by ``r_m``."""
        cfg = self.cfg
        x = np.array([p_m, v_mps])
        if self.x_m is None:
            self.x_m = x.copy()
        e = x - self.x_m
        self.tracking_error = e
        u_raw = float(self.kx @ x) + self.kr * r_m + self.bias_mps
        u = min(cfg.out_limit_mps, max(-cfg.out_limit_mps, u_raw))
        s = float(e @ self._pb)
        if u == u_raw and abs(s) > cfg.dead_zone and dt_s > 0.0:
            self._adapt(x, r_m, s, dt_s)
        self.x_m = self.x_m + dt_s * (self._a_m @ self.x_m + self._b_m * r_m)
        return u

    def _adapt(self, x: np.ndarray, r_m: float, s: float, dt_s: float) -> None:
        """Gradient step of the Lyapunov update law, then projection onto the bounds box."""
        cfg = self.cfg
        kx = self.kx - dt_s * np.asarray(cfg.gamma_x) * x * s
        for i, (lo, hi) in enumerate(cfg.kx_bounds):
            kx[i] = min(hi, max(lo, kx[i]))
        self.kx = kx
        lo, hi = cfg.kr_bounds
        self.kr = min(hi, max(lo, self.kr - dt_s * cfg.gamma_r * r_m * s))
        b = cfg.bias_bound_mps
        self.bias_mps = min(b, max(-b, self.bias_mps - dt_s * cfg.gamma_b * s))


class MracLanding(GuidedLanding):
    """MRAC baseline behind the shared landing logic."""

    name = "mrac"

    def __init__(self, cfg: MracLandingConfig | None = None) -> None:
        self.cfg = cfg or MracLandingConfig()
        h, v = self.cfg.horizontal, self.cfg.vertical
        self.axes = (MracAxis(h), MracAxis(h), MracAxis(v))
        super().__init__(*self.axes, self.cfg.logic)
