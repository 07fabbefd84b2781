"""Telemetry intake: latest vehicle and pad data, their age, and an altitude Kalman filter.

:class:`AltitudeFilter` follows the REEF estimator (DESIGN §5): a linear Kalman filter
(filterpy) on ``[z_up_m, vz_up_mps, accel_bias_mps2]``. The IMU's vertical acceleration
(``VehicleState.accel_up_mps2``: specific force along world-up minus g) drives the
prediction, the bias state absorbs its offset; altitude-sensor readings (sonar, rangefinder,
mocap) correct it, each gated by its Mahalanobis distance: a reading more than
``gate_sigma`` standard deviations from the prediction is rejected and counted.

A gate alone can lock a filter out for good: the altitude sensor measures height above the
*surface below*, which steps by the pad's height when the vehicle crosses the pad edge,
and every later reading would then be "an outlier". After ``max_consecutive_rejects``
rejections in a row the filter re-initialises on the current reading (counted as a reset).

:class:`Intake` also feeds every new pad fix, with the newest vehicle yaw and velocity, to
the pad-velocity filter (:mod:`aerolearn.daemon.pad_track`) the velocity features use.

:class:`Intake` is the thin, clock-free shell the daemon feeds: ``update_vehicle`` /
``update_target`` with whatever the link returns (re-fed duplicates are ignored), and
``snapshot(now_s)`` for the tick. Data age is measured on the samples' own ``t_s``, so a
link must stamp them with the daemon's clock; a link that stops updating cannot look fresh.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import KalmanFilter

from aerolearn.core.config import check_positive, check_range
from aerolearn.core.types import HoldReason, TargetState, VehicleState
from aerolearn.daemon.pad_track import PadTrackConfig, PadVelocityFilter


@dataclass(frozen=True, slots=True)
class AltitudeFilterConfig:
    """Noise model and gating of the altitude filter."""

    accel_noise_mps2: float = 0.5  # σ of unmodelled vertical acceleration (process noise)
    bias_walk_mps2_per_sqrt_s: float = 0.02  # random walk of the accelerometer bias
    alt_noise_m: float = 0.05  # σ of one altitude reading
    gate_sigma: float = 4.0  # Mahalanobis gate, in standard deviations
    max_consecutive_rejects: int = 10
    init_vz_std_mps: float = 0.5
    init_bias_std_mps2: float = 0.3
    max_dt_s: float = 0.5  # longer gaps are predicted in one step of this length

    def __post_init__(self) -> None:
        for key in ("accel_noise_mps2", "bias_walk_mps2_per_sqrt_s", "alt_noise_m",
                    "init_vz_std_mps", "init_bias_std_mps2", "max_dt_s"):
            check_positive(key, getattr(self, key))
        check_range("gate_sigma", self.gate_sigma, 1.0, 100.0)
        for key, hi in (("accel_noise_mps2", 50.0), ("bias_walk_mps2_per_sqrt_s", 5.0),
                        ("alt_noise_m", 10.0), ("init_vz_std_mps", 20.0),
                        ("init_bias_std_mps2", 10.0), ("max_dt_s", 5.0)):
            check_range(key, getattr(self, key), None, hi, "a physical noise level or gap")
        check_range("max_consecutive_rejects", self.max_consecutive_rejects, 1, 10_000)


@functools.lru_cache(maxsize=16)
def transition(dt: float, accel_noise_mps2: float,
               bias_walk: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """F, B, Q for a step of ``dt`` with the measured acceleration as input; read-only and
    cached, since ``dt`` repeats at a steady telemetry rate."""
    h = 0.5 * dt * dt
    f = np.array([[1.0, dt, -h], [0.0, 1.0, -dt], [0.0, 0.0, 1.0]])
    b = np.array([[h], [dt], [0.0]])
    q = b @ b.T * accel_noise_mps2**2  # the acceleration noise enters like the input
    q[2, 2] += bias_walk**2 * dt
    for m in (f, b, q):
        m.setflags(write=False)
    return f, b, q


class AltitudeFilter:
    """Kalman filter on [z_up, vz_up, accel_bias], IMU-driven, with gated altitude updates."""

    def __init__(self, cfg: AltitudeFilterConfig | None = None) -> None:
        self.cfg = cfg if cfg is not None else AltitudeFilterConfig()
        self._kf = KalmanFilter(dim_x=3, dim_z=1, dim_u=1)
        self._kf.H = np.array([[1.0, 0.0, 0.0]])
        self._kf.R = np.array([[self.cfg.alt_noise_m**2]])
        self.initialized = False
        self.accepted = 0
        self.rejected = 0
        self.resets = 0
        self._reject_run = 0

    def _matrices(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = self.cfg
        return transition(dt, c.accel_noise_mps2, c.bias_walk_mps2_per_sqrt_s)

    def reset(self, altitude_m: float) -> None:
        """Start over at ``altitude_m``, at rest, with the bias unknown."""
        c = self.cfg
        self._kf.x = np.array([[altitude_m], [0.0], [0.0]])
        self._kf.P = np.diag([c.alt_noise_m**2, c.init_vz_std_mps**2, c.init_bias_std_mps2**2])
        self.initialized = True
        self._reject_run = 0

    def predict(self, dt_s: float, accel_up_mps2: float) -> None:
        """Propagate by ``dt_s`` with the measured vertical acceleration (NaN → 0)."""
        if not self.initialized or not dt_s > 0.0:
            return
        a = accel_up_mps2 if math.isfinite(accel_up_mps2) else 0.0
        f, b, q = self._matrices(min(dt_s, self.cfg.max_dt_s))
        self._kf.predict(u=np.array([[a]]), B=b, F=f, Q=q)

    def mahalanobis(self, altitude_m: float) -> float:
        """Distance of a reading from the prediction, in standard deviations."""
        kf = self._kf
        y = altitude_m - float((kf.H @ kf.x)[0, 0])
        s = float((kf.H @ kf.P @ kf.H.T + kf.R)[0, 0])
        return abs(y) / math.sqrt(s)

    def update(self, altitude_m: float) -> bool:
        """Fuse one altitude reading; False if it was rejected (NaN or outside the gate)."""
        if not math.isfinite(altitude_m):
            return False
        if not self.initialized:
            self.reset(altitude_m)
            self.accepted += 1
            return True
        if self.mahalanobis(altitude_m) > self.cfg.gate_sigma:
            self.rejected += 1
            self._reject_run += 1
            if self._reject_run >= self.cfg.max_consecutive_rejects:
                self.resets += 1
                self.reset(altitude_m)
            return False
        self._kf.update(np.array([[altitude_m]]))
        self._reject_run = 0
        self.accepted += 1
        return True

    def extrapolate(self, dt_s: float, accel_up_mps2: float = 0.0) -> float:
        """Altitude predicted ``dt_s`` ahead without changing the filter (NaN if not started)."""
        if not self.initialized:
            return math.nan
        a = accel_up_mps2 if math.isfinite(accel_up_mps2) else 0.0
        f, b, _ = self._matrices(min(max(dt_s, 0.0), self.cfg.max_dt_s))
        return float((f @ self._kf.x + b * a)[0, 0])

    @property
    def altitude_m(self) -> float:
        return float(self._kf.x[0, 0]) if self.initialized else math.nan

    @property
    def vz_up_mps(self) -> float:
        return float(self._kf.x[1, 0]) if self.initialized else math.nan

    @property
    def accel_bias_mps2(self) -> float:
        return float(self._kf.x[2, 0]) if self.initialized else math.nan

    @property
    def altitude_std_m(self) -> float:
        return math.sqrt(float(self._kf.P[0, 0])) if self.initialized else math.nan


@dataclass(frozen=True, slots=True)
class TelemetryConfig:
    """Staleness limits (DESIGN §7) and the altitude filter."""

    stale_s: float = 0.3  # older data: the policy is not trusted (hold, alert)
    land_s: float = 1.0  # older still: ask the flight stack to hold/land
    require_target: bool = True  # the pad estimate's age counts too
    altitude: AltitudeFilterConfig = field(default_factory=AltitudeFilterConfig)
    pad_track: PadTrackConfig = field(default_factory=PadTrackConfig)

    def __post_init__(self) -> None:
        check_positive("stale_s", self.stale_s)
        check_range("stale_s", self.stale_s, None, 5.0, "s; older telemetry cannot steer")
        check_range("land_s", self.land_s, self.stale_s, 30.0,
                    "s, at least stale_s; a lost link must end in a hold or landing")


@dataclass(frozen=True, slots=True)
class Staleness:
    """Data age → (stale, land) against the configured limits."""

    stale_s: float
    land_s: float

    def flags(self, age_s: float) -> tuple[bool, bool]:
        """NaN/inf age (never received) counts as both stale and land."""
        if not math.isfinite(age_s):
            return True, True
        return age_s > self.stale_s, age_s > self.land_s


@dataclass(frozen=True, slots=True)
class Snapshot:
    """What the tick sees: newest data, its age, the altitude estimate, the verdicts."""

    vehicle: VehicleState | None
    target: TargetState | None
    altitude_est_m: float
    vehicle_age_s: float
    target_age_s: float
    stale: bool
    land: bool
    vz_up_est_mps: float = math.nan
    stale_reason: HoldReason = HoldReason.NONE  # which data is stale (NONE: none is)
    pad_vel_ned_est_mps: tuple[float, float] = (math.nan, math.nan)  # camera-track filter


class Intake:
    """Holds the newest vehicle and (valid) pad samples and the altitude filter."""

    def __init__(self, cfg: TelemetryConfig | None = None) -> None:
        self.cfg = cfg if cfg is not None else TelemetryConfig()
        self.staleness = Staleness(self.cfg.stale_s, self.cfg.land_s)
        self.altitude = AltitudeFilter(self.cfg.altitude)
        self.pad_track = PadVelocityFilter(self.cfg.pad_track)
        self.vehicle: VehicleState | None = None
        self.target: TargetState | None = None
        self.duplicates = 0
        self.invalid_targets = 0

    def update_vehicle(self, v: VehicleState | None) -> bool:
        """Take a vehicle sample; False if it is None or not newer than the last one."""
        if v is None or not math.isfinite(v.t_s):
            return False
        last = self.vehicle
        if last is not None and v.t_s <= last.t_s:
            self.duplicates += 1
            return False
        if last is not None:
            self.altitude.predict(v.t_s - last.t_s, last.accel_up_mps2)
        self.altitude.update(v.altitude_m)
        self.vehicle = v
        return True

    def update_target(self, t: TargetState | None) -> bool:
        """Take a pad sample; invalid or not-newer samples are ignored (so its age grows)."""
        if t is None or not math.isfinite(t.t_s):
            return False
        if not t.valid or not all(math.isfinite(x) for x in t.pad_rel_heading_m):
            self.invalid_targets += 1
            return False
        if self.target is not None and t.t_s <= self.target.t_s:
            self.duplicates += 1
            return False
        self.target = t
        v = self.vehicle
        if v is not None:
            self.pad_track.update(t.t_s, t.pad_rel_heading_m, v.yaw_rad, v.vel_ned_mps)
        return True

    def snapshot(self, now_s: float) -> Snapshot:
        """The state of the intake at ``now_s``; the altitude is extrapolated to ``now_s``."""
        v, t = self.vehicle, self.target
        v_age = now_s - v.t_s if v is not None else math.inf
        t_age = now_s - t.t_s if t is not None else math.inf
        stale, land = self.staleness.flags(v_age)
        why = HoldReason.STALE_TELEMETRY if stale else HoldReason.NONE
        if self.cfg.require_target:
            t_stale, t_land = self.staleness.flags(t_age)
            if t_stale and not stale:
                why = HoldReason.STALE_PAD
            stale, land = stale or t_stale, land or t_land
        accel = v.accel_up_mps2 if v is not None else 0.0
        alt = self.altitude.extrapolate(v_age, accel) if v is not None else math.nan
        return Snapshot(v, t, alt, v_age, t_age, stale, land, self.altitude.vz_up_mps, why,
                        self.pad_track.pad_vel_ned_mps)
