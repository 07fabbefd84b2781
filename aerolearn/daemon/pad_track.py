"""The pad's velocity from the camera track: a small Kalman filter (filterpy).

The camera gives the pad relative to the vehicle in the heading frame; a finite difference
of that would mix the pad's motion with the vehicle's (which accelerates hard) and
amplify the camera's noise. The filter instead tracks the slowly varying quantity: state
``[rel_north_m, rel_east_m, pad_vn_mps, pad_ve_mps]``, the pad relative to the vehicle in
NED and the pad's own world velocity. Between fixes the relative position moves with
``pad velocity − vehicle velocity``, the vehicle's from telemetry as the known input; the
pad's velocity is a random walk (white acceleration ``accel_noise_mps2``, a towed or
turning pad). Each fix, rotated to NED with the vehicle's yaw, corrects it; a fix more than
``gate_sigma`` standard deviations off is rejected, and ``max_consecutive_rejects`` in a
row re-start the position (keeping the velocity). The policy's pad-relative velocity
(:func:`aerolearn.learning.features.state_vector`) is this estimate minus the vehicle's.

Before the first fix the estimate is NaN; at the first fix the velocity starts at 0 (a pad
is most often still) with ``init_vel_std_mps``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter

from aerolearn.core.config import check_positive, check_range
from aerolearn.core.types import NAN2


@dataclass(frozen=True, slots=True)
class PadTrackConfig:
    """Noise model of the pad-velocity filter (``[telemetry.pad_track]``)."""

    accel_noise_mps2: float = 0.3  # σ of the pad's unmodelled acceleration
    fix_noise_m: float = 0.05  # σ of one camera fix, per horizontal axis
    vehicle_vel_noise_mps: float = 0.05  # σ of the telemetry velocity used as the input
    init_vel_std_mps: float = 0.5
    gate_sigma: float = 5.0
    max_consecutive_rejects: int = 10
    max_dt_s: float = 0.5  # longer gaps are predicted in one step of this length

    def __post_init__(self) -> None:
        for key, hi in (("accel_noise_mps2", 20.0), ("fix_noise_m", 5.0),
                        ("vehicle_vel_noise_mps", 5.0), ("init_vel_std_mps", 10.0),
                        ("max_dt_s", 5.0)):
            check_positive(key, getattr(self, key))
            check_range(key, getattr(self, key), None, hi, "a physical noise level or gap")
        check_range("gate_sigma", self.gate_sigma, 1.0, 100.0)
        check_range("max_consecutive_rejects", self.max_consecutive_rejects, 1, 10_000)


@functools.lru_cache(maxsize=16)
def _transition(dt: float, accel: float, vel_noise: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """F, B, Q of one step of ``dt`` (read-only and cached: the camera rate is steady)."""
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    b = np.zeros((4, 2))
    b[0, 0] = b[1, 1] = -dt
    q1 = np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]]) * accel**2
    q = np.zeros((4, 4))
    for axis in (0, 1):  # (rel_axis, vel_axis) blocks, plus the input's noise on the position
        i, j = axis, axis + 2
        q[np.ix_((i, j), (i, j))] = q1
        q[i, i] += (vel_noise * dt) ** 2
    for m in (f, b, q):
        m.setflags(write=False)
    return f, b, q


class PadVelocityFilter:
    """Kalman filter on [rel N, rel E, pad vN, pad vE]; see the module docstring."""

    def __init__(self, cfg: PadTrackConfig | None = None) -> None:
        self.cfg = cfg if cfg is not None else PadTrackConfig()
        self._kf = KalmanFilter(dim_x=4, dim_z=2, dim_u=2)
        self._kf.H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
        self._kf.R = np.eye(2) * self.cfg.fix_noise_m**2
        self._t_s = math.nan
        self._u = np.zeros((2, 1))
        self.initialized = False
        self.accepted = self.rejected = self.resets = 0
        self._reject_run = 0

    def _restart(self, rel_ne: np.ndarray, keep_velocity: bool) -> None:
        c = self.cfg
        vel = self._kf.x[2:, 0].copy() if keep_velocity else np.zeros(2)
        self._kf.x = np.array([[rel_ne[0]], [rel_ne[1]], [vel[0]], [vel[1]]])
        self._kf.P = np.diag([c.fix_noise_m**2] * 2 + [c.init_vel_std_mps**2] * 2)
        self.initialized = True
        self._reject_run = 0

    def update(self, t_s: float, pad_rel_heading_m: Sequence[float], yaw_rad: float,
               vehicle_vel_ned_mps: Sequence[float]) -> bool:
        """Fuse one camera fix taken at ``t_s`` (the vehicle's yaw and velocity then);
        False if it was not used (non-finite, not newer, or outside the gate)."""
        x_m, y_m = float(pad_rel_heading_m[0]), float(pad_rel_heading_m[1])
        if not all(math.isfinite(v) for v in (t_s, x_m, y_m, yaw_rad)):
            return False
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        z = np.array([c * x_m - s * y_m, s * x_m + c * y_m])
        vn, ve = float(vehicle_vel_ned_mps[0]), float(vehicle_vel_ned_mps[1])
        v_now = np.array([[vn], [ve]]) if math.isfinite(vn) and math.isfinite(ve) else None
        if not self.initialized:
            self._restart(z, keep_velocity=False)
            self._u = v_now if v_now is not None else np.zeros((2, 1))
        else:
            if not t_s > self._t_s:
                return False
            f, b, q = _transition(min(t_s - self._t_s, self.cfg.max_dt_s),
                                  self.cfg.accel_noise_mps2, self.cfg.vehicle_vel_noise_mps)
            u = self._u if v_now is None else 0.5 * (self._u + v_now)  # trapezoid over the gap
            self._kf.predict(u=u, B=b, F=f, Q=q)
            if not self._accept(z):
                return False
        self._t_s = t_s
        if v_now is not None:
            self._u = v_now
        self.accepted += 1
        return True

    def _accept(self, z: np.ndarray) -> bool:
        kf = self._kf
        y = z - (kf.H @ kf.x)[:, 0]
        s = kf.H @ kf.P @ kf.H.T + kf.R
        if float(y @ np.linalg.solve(s, y)) > self.cfg.gate_sigma**2:
            self.rejected += 1
            self._reject_run += 1
            if self._reject_run >= self.cfg.max_consecutive_rejects:
                self.resets += 1
                self._restart(z, keep_velocity=True)
                return True
            return False
        kf.update(z.reshape(2, 1))
        self._reject_run = 0
        return True

    @property
    def pad_vel_ned_mps(self) -> tuple[float, float]:
        """The pad's estimated world velocity (north, east); NaN before the first fix."""
        if not self.initialized:
            return NAN2
        return float(self._kf.x[2, 0]), float(self._kf.x[3, 0])

    @property
    def pad_vel_std_mps(self) -> float:
        """Standard deviation of the velocity estimate (root-mean of both axes' variances)."""
        if not self.initialized:
            return math.nan
        return math.sqrt(0.5 * float(self._kf.P[2, 2] + self._kf.P[3, 3]))
