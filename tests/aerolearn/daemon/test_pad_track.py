"""The pad-velocity filter: on synthetic fixes, and in the daemon on a lockstep SITL flight."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from aerolearn.core.errors import ConfigError
from aerolearn.core.types import EpisodeKind, StartPose
from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.pad_track import PadTrackConfig, PadVelocityFilter
from aerolearn.daemon.service import EpisodeSpec
from aerolearn.daemon.settings import load_settings
from aerolearn.learning.features import FeatureSpec, to_heading
from sitl.world.pad import PadConfig


def _fixes(filt: PadVelocityFilter, pad_v: tuple[float, float], veh_v: tuple[float, float],
           yaw_rad: float, seconds: float, noise_m: float, seed: int = 0) -> None:
    """Feed 30 Hz camera fixes of a pad and a vehicle each moving at constant velocity."""
    rng = np.random.default_rng(seed)
    rel0 = np.array([3.0, -1.0])
    for k in range(int(seconds * 30)):
        t = k / 30.0
        rel_ne = rel0 + (np.array(pad_v) - np.array(veh_v)) * t + rng.normal(0, noise_m, 2)
        fwd, right = to_heading(float(rel_ne[0]), float(rel_ne[1]), yaw_rad)
        filt.update(t, (fwd, right, 1.0), yaw_rad, (veh_v[0], veh_v[1], 0.0))


def test_filter_recovers_the_pad_velocity_not_the_relative_one() -> None:
    """Pad at (0.3, -0.4) m/s, vehicle at (0.5, 0.2) m/s, heading 2 rad: the estimate is the
    pad's own world velocity, within 3 cm/s after 5 s of 2 cm camera noise."""
    filt = PadVelocityFilter()
    assert all(math.isnan(v) for v in filt.pad_vel_ned_mps)
    _fixes(filt, (0.3, -0.4), (0.5, 0.2), 2.0, seconds=5.0, noise_m=0.02)
    vn, ve = filt.pad_vel_ned_mps
    assert abs(vn - 0.3) < 0.03 and abs(ve + 0.4) < 0.03
    assert filt.pad_vel_std_mps < 0.05
    assert filt.rejected == 0


def test_filter_gates_a_wild_fix_and_ignores_old_ones() -> None:
    filt = PadVelocityFilter()
    _fixes(filt, (0.0, 0.0), (0.0, 0.0), 0.0, seconds=2.0, noise_m=0.0)
    before = filt.pad_vel_ned_mps
    assert not filt.update(2.5, (30.0, 30.0, 1.0), 0.0, (0.0, 0.0, 0.0))  # 40 m jump
    assert filt.rejected == 1 and filt.pad_vel_ned_mps == before
    assert not filt.update(1.0, (3.0, -1.0, 1.0), 0.0, (0.0, 0.0, 0.0))  # not newer
    assert not filt.update(3.0, (math.nan, 0.0, 1.0), 0.0, (0.0, 0.0, 0.0))


def test_pad_track_config_names_the_key() -> None:
    with pytest.raises(ConfigError, match="accel_noise_mps2"):
        PadTrackConfig(accel_noise_mps2=0.0)


async def test_pad_relative_velocity_feature_converges_in_the_daemon(tmp_path: Path) -> None:
    """Lockstep SITL, pad towed at 0.4 m/s on heading 1 rad, the PID baseline flying: the
    recorded pad-relative velocity inputs (the filter on the noisy, late, dropping camera,
    minus the telemetry velocity) track the truth within 6 cm/s RMS after 3 s (measured: 2 cm/s)."""
    cfg = load_settings("configs/sitl.toml")
    cfg = replace(cfg, features=FeatureSpec(velocity="both"),
                  run=replace(cfg.run, data_dir=str(tmp_path)),
                  link=replace(cfg.link, sim=replace(cfg.link.sim, max_episode_s=12.0)))
    pad = PadConfig(motion="line", speed_mps=0.4, heading_rad=1.0)
    errors, pad_errors = [], []
    async with open_daemon(cfg) as d:
        def check(daemon, sample) -> None:  # type: ignore[no-untyped-def]
            truth = daemon.link.sim.truth()
            if sample.t_s < 3.0 or truth.altitude_m < 0.3:
                return
            pvn, pve, _ = truth.pad_vel_ned_mps
            vn, ve, _ = truth.vel_ned_mps
            want = to_heading(pvn - vn, pve - ve, truth.yaw_rad)
            errors.append(np.subtract(sample.state[-2:], want))
            est = daemon.intake.pad_track.pad_vel_ned_mps
            pad_errors.append(np.subtract(est, (pvn, pve)))

        d.on_tick = check
        spec = EpisodeSpec(EpisodeKind.AUTONOMOUS, StartPose(2.0, -1.5, 2.0, 0.4), seed=3,
                           phase="t", pad=pad, controller="pid")
        await d.run(lambda dd: dd.fly_episode(spec))
    assert cfg.features.input_names[-2:] == ("pad_rel_vel_forward_mps", "pad_rel_vel_right_mps")
    assert len(errors) > 100  # at least 2 s of flight checked
    rms = float(np.sqrt(np.mean(np.square(errors))))
    pad_rms = float(np.sqrt(np.mean(np.square(pad_errors))))
    print(f"pad-relative velocity RMS error {rms:.3f} m/s, pad velocity {pad_rms:.3f} m/s")
    assert rms < 0.06
    assert pad_rms < 0.06
