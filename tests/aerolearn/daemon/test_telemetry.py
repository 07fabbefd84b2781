"""Altitude Kalman filter (convergence, ramp lag, outlier gate, re-init) and the Intake."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aerolearn.core.errors import ConfigError
from aerolearn.core.types import TargetState, VehicleState
from aerolearn.daemon.telemetry import (
    AltitudeFilter,
    AltitudeFilterConfig,
    Intake,
    Staleness,
    TelemetryConfig,
)

DT = 0.02


def run_filter(truth_z, truth_a, rng, alt_sigma=0.05, accel_sigma=0.2, bias=0.0, kf=None):
    """Feed a filter IMU + altitude at 50 Hz; return the estimates after each update."""
    kf = kf if kf is not None else AltitudeFilter()
    est = []
    for k, z in enumerate(truth_z):
        if k:
            kf.predict(DT, truth_a[k - 1] + bias + rng.normal(0.0, accel_sigma))
        kf.update(z + rng.normal(0.0, alt_sigma))
        est.append(kf.altitude_m)
    return kf, np.array(est)


def test_converges_on_a_noisy_constant_altitude():
    rng = np.random.default_rng(0)
    n = 500  # 10 s
    kf, est = run_filter(np.full(n, 2.0), np.zeros(n), rng)
    tail = est[-250:]
    assert abs(tail.mean() - 2.0) < 0.01
    assert tail.std() < 0.5 * 0.05  # smoother than the sensor
    assert kf.rejected == 0 and kf.accepted == n
    assert abs(kf.vz_up_mps) < 0.05 and kf.altitude_std_m < 0.05


def test_estimates_a_constant_accelerometer_bias():
    rng = np.random.default_rng(1)
    n = 1500  # 30 s
    kf, _ = run_filter(np.full(n, 1.5), np.zeros(n), rng, bias=0.3)
    assert kf.accel_bias_mps2 == pytest.approx(0.3, abs=0.08)


def test_tracks_a_ramp_with_bounded_lag():
    rng = np.random.default_rng(2)
    t = np.arange(750) * DT  # 15 s: hover 2 s, then climb 0.5 m/s
    vz = np.where(t < 2.0, 0.0, 0.5)
    z = 1.0 + np.cumsum(vz) * DT
    a = np.gradient(vz, DT)  # the IMU sees the step in vertical speed
    kf, est = run_filter(z, a, rng)
    err = est - z
    settled = t > 4.0
    assert np.max(np.abs(err[settled])) < 0.06
    assert abs(np.mean(err[settled])) < 0.02  # no steady lag
    assert kf.vz_up_mps == pytest.approx(0.5, abs=0.05)


def test_tracks_a_ramp_without_imu_acceleration_with_bounded_lag():
    rng = np.random.default_rng(3)
    t = np.arange(750) * DT
    z = 1.0 + 0.3 * np.clip(t - 2.0, 0.0, None)
    kf, est = run_filter(z, np.zeros_like(z), rng)  # the climb starts without an IMU kick
    err = est[t > 6.0] - z[t > 6.0]
    assert np.max(np.abs(err)) < 0.08 and abs(np.mean(err)) < 0.03
    assert kf.rejected == 0


def test_rejects_a_spike_and_counts_it():
    rng = np.random.default_rng(4)
    kf, _ = run_filter(np.full(250, 2.0), np.zeros(250), rng)
    before = kf.altitude_m
    kf.predict(DT, 0.0)
    assert not kf.update(12.0)
    assert kf.rejected == 1 and abs(kf.altitude_m - before) < 0.01
    assert kf.mahalanobis(12.0) > kf.cfg.gate_sigma
    kf.predict(DT, 0.0)
    assert kf.update(2.01) and kf.rejected == 1
    assert not kf.update(math.nan) and kf.rejected == 1  # a missing reading is not an outlier


def test_a_persistent_step_reinitialises_after_consecutive_rejections():
    rng = np.random.default_rng(5)
    cfg = AltitudeFilterConfig(max_consecutive_rejects=5)
    kf, _ = run_filter(np.full(250, 2.0), np.zeros(250), rng, kf=AltitudeFilter(cfg))
    for _ in range(5):  # flew over the pad: the surface below is 0.5 m higher
        kf.predict(DT, 0.0)
        kf.update(1.5)
    assert kf.resets == 1 and kf.altitude_m == pytest.approx(1.5)
    kf.predict(DT, 0.0)
    assert kf.update(1.5)


def test_filter_before_the_first_reading():
    kf = AltitudeFilter()
    kf.predict(DT, 1.0)
    assert math.isnan(kf.altitude_m) and math.isnan(kf.extrapolate(0.1))
    assert kf.update(3.0) and kf.altitude_m == 3.0


def test_extrapolate_does_not_change_the_filter():
    kf = AltitudeFilter()
    kf.update(2.0)
    assert kf.extrapolate(0.5, 2.0) == pytest.approx(2.0 + 0.5 * 2.0 * 0.25)
    assert kf.altitude_m == 2.0


# ---- staleness and intake ----------------------------------------------------------------

def veh(t: float, alt: float = 2.0) -> VehicleState:
    return VehicleState(t_s=t, pos_ned_m=(0.0, 0.0, -alt), vel_ned_mps=(0.0, 0.0, 0.0),
                        yaw_rad=0.0, altitude_m=alt)


def tgt(t: float, valid: bool = True) -> TargetState:
    return TargetState(t_s=t, pad_rel_heading_m=(1.0, 0.0, 2.0), valid=valid)


def test_staleness_flags():
    s = Staleness(stale_s=0.3, land_s=1.0)
    assert s.flags(0.1) == (False, False)
    assert s.flags(0.5) == (True, False)
    assert s.flags(1.5) == (True, True)
    assert s.flags(math.inf) == (True, True) and s.flags(math.nan) == (True, True)


def test_snapshot_before_any_data_is_stale_and_land():
    snap = Intake().snapshot(0.0)
    assert snap.vehicle is None and snap.stale and snap.land and math.isnan(snap.altitude_est_m)


def test_fresh_data_then_ageing_data():
    intake = Intake(TelemetryConfig(stale_s=0.3, land_s=1.0))
    for k in range(10):
        intake.update_vehicle(veh(k * DT))
        intake.update_target(tgt(k * DT))
    snap = intake.snapshot(9 * DT + 0.01)
    assert not snap.stale and not snap.land
    assert snap.vehicle_age_s == pytest.approx(0.01) and snap.altitude_est_m == pytest.approx(2.0)
    assert intake.snapshot(9 * DT + 0.5).stale and not intake.snapshot(9 * DT + 0.5).land
    assert intake.snapshot(9 * DT + 1.5).land


def test_re_fed_samples_do_not_look_fresh():
    intake = Intake()
    v, t = veh(0.0), tgt(0.0)
    for _ in range(100):  # a frozen link keeps returning the same objects
        intake.update_vehicle(v)
        intake.update_target(t)
    assert intake.duplicates == 198 and intake.snapshot(0.5).stale


def test_invalid_pad_samples_let_the_target_age():
    intake = Intake()
    intake.update_vehicle(veh(0.0))
    intake.update_target(tgt(0.0))
    for k in range(1, 30):
        intake.update_vehicle(veh(k * DT))
        intake.update_target(tgt(k * DT, valid=False))
    snap = intake.snapshot(29 * DT)
    assert snap.target is not None and snap.target.t_s == 0.0
    assert snap.stale and not snap.land and intake.invalid_targets == 29
    relaxed = Intake(TelemetryConfig(require_target=False))
    relaxed.update_vehicle(veh(0.0))
    assert not relaxed.snapshot(0.1).stale


def test_intake_runs_the_altitude_filter_and_rejects_a_spike():
    intake = Intake()
    for k in range(100):
        intake.update_vehicle(veh(k * DT, alt=2.0 if k != 60 else 9.0))
    assert intake.altitude.rejected == 1
    assert intake.snapshot(99 * DT).altitude_est_m == pytest.approx(2.0, abs=0.01)


def test_config_is_checked():
    with pytest.raises(ConfigError, match="land_s"):
        TelemetryConfig(stale_s=0.5, land_s=0.2)
    with pytest.raises(ConfigError, match="gate_sigma"):
        AltitudeFilterConfig(gate_sigma=0.5)
