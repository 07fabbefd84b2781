"""LQR landing baseline: a discrete LQR per axis on a model of the autopilot's inner loop.

Model (per axis, relative to the target point)::

    x = [p, v]     p = vehicle position relative to the target (m) = -error
                   v = vehicle velocity relative to the target (m/s)
    p' = v
    v' = (u - v) / tau_v          u = commanded velocity (m/s), tau_v = velocity lag (s)

i.e. a double integrator whose acceleration comes from a first-order velocity tracking
loop, which is what an offboard velocity mode looks like from outside. It is discretised
exactly (zero-order hold, matrix exponential) at the tick period ``dt`` and the gain is

    K = (R + B'PB)^-1 B'PA,   P = DARE(A, B, Q, R)  (scipy.linalg.solve_discrete_are)
    u = -K x

tau_v is the SITL's measured step response: ~0.5 s horizontally (the autopilot's velocity
PI), ~0.25 s vertically. Weights (per step): horizontal ``Q = diag(4, 0.5)``, ``R = 4``
(Bryson-like: 0.5 m of position error costs as much as ~1.4 m/s of velocity and 1 m/s of
command); at dt = 0.02 s this gives K = [0.99, 0.45] and closed-loop poles at -1.1 and
-1.8 1/s (no overshoot, ~1 s time constant). Vertical ``Q = diag(4, 0.5)``, ``R = 2``,
tau_v = 0.25 s: K = [1.39, 0.39], poles -1.3 and -4.3 1/s. The gain is recomputed (and
cached) for each distinct ``dt``.

Static-pad design: no pad-velocity feedforward, no integral action.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from aerolearn.control.landing import GuidedLanding, LandingLogicConfig
from aerolearn.core.config import check_positive, check_range


@dataclass(frozen=True, slots=True)
class LqrAxisConfig:
    """Model and weights of one LQR axis."""

    tau_v_s: float = 0.5  # velocity lag of the inner loop (SITL: ~0.5 s horizontal)
    q_pos: float = 4.0
    q_vel: float = 0.5
    r_cmd: float = 4.0
    out_limit_mps: float = 1.0

    def __post_init__(self) -> None:
        for key in ("tau_v_s", "q_pos", "r_cmd", "out_limit_mps"):
            check_positive(key, getattr(self, key))
        check_range("q_vel", self.q_vel, 0.0, None)


@dataclass(frozen=True, slots=True)
class LqrLandingConfig:
    """The LQR baseline: horizontal and vertical axis designs plus the shared logic."""

    horizontal: LqrAxisConfig = field(default_factory=LqrAxisConfig)
    vertical: LqrAxisConfig = field(
        default_factory=lambda: LqrAxisConfig(tau_v_s=0.25, r_cmd=2.0, out_limit_mps=0.8))
    logic: LandingLogicConfig = field(default_factory=LandingLogicConfig)


def discrete_model(tau_v_s: float, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation (A, B) of the double integrator with velocity lag."""
    m = np.zeros((3, 3))
    m[0, 1] = 1.0
    m[1, 1] = -1.0 / tau_v_s
    m[1, 2] = 1.0 / tau_v_s
    e = scipy.linalg.expm(m * dt_s)
    return e[:2, :2], e[:2, 2:]


def lqr_gain(cfg: LqrAxisConfig, dt_s: float) -> np.ndarray:
    """The 1x2 discrete LQR gain K for ``cfg`` at period ``dt_s`` (u = -K x)."""
    a, b = discrete_model(cfg.tau_v_s, dt_s)
    q = np.diag([cfg.q_pos, cfg.q_vel])
    r = np.array([[cfg.r_cmd]])
    p = scipy.linalg.solve_discrete_are(a, b, q, r)
    return np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)


class LqrAxis:
    """:class:`~aerolearn.control.AxisLaw` of the LQR baseline."""

    def __init__(self, cfg: LqrAxisConfig) -> None:
        self.cfg = cfg
        self._gains: dict[float, tuple[float, float]] = {}

    def reset(self) -> None:
        pass  # stateless (the gain cache is not state)

    def gain(self, dt_s: float) -> tuple[float, float]:
        key = round(dt_s, 4)
        if key not in self._gains:
            k = lqr_gain(self.cfg, max(key, 1e-4))
            self._gains[key] = (float(k[0, 0]), float(k[0, 1]))
        return self._gains[key]

    def update(self, error_m: float, rate_mps: float, dt_s: float) -> float:
        k_pos, k_vel = self.gain(dt_s)
        u = -(k_pos * -error_m + k_vel * rate_mps)
        lim = self.cfg.out_limit_mps
        return min(lim, max(-lim, u))


class LqrLanding(GuidedLanding):
    """LQR baseline behind the shared landing logic."""

    name = "lqr"

    def __init__(self, cfg: LqrLandingConfig | None = None) -> None:
        self.cfg = cfg or LqrLandingConfig()
        h, v = self.cfg.horizontal, self.cfg.vertical
        super().__init__(LqrAxis(h), LqrAxis(h), LqrAxis(v), self.cfg.logic)
