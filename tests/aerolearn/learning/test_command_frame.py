"""``[features] command_frame = "pad"``: the policy commands relative to the pad's motion.

The network's forward/right outputs plus the pad's estimated heading-frame velocity are
the command; training regresses on the human's command minus the estimate recorded at
that tick. These tests pin each piece: the rotation, the offset, the daemon's estimate
shift, the training targets, and a checkpoint of one frame refused by the other.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from aerolearn.core.errors import CheckpointError, ConfigError
from aerolearn.core.types import EpisodeKind, Sample, Source, VehicleState
from aerolearn.daemon.episode import in_command_frame, pad_velocity_of
from aerolearn.daemon.telemetry import Snapshot
from aerolearn.data.buffer import ReplayBuffer
from aerolearn.learning.checkpoint import (
    Checkpoint,
    DataSummary,
    TrainMetrics,
    load_checkpoint,
    save_checkpoint,
)
from aerolearn.learning.features import (
    FeatureSpec,
    frame_offset,
    frame_offsets,
    pad_velocity_heading,
    pad_velocity_heading_matrix,
)
from aerolearn.learning.policy import Model, Normaliser, PolicyConfig, init_weights
from aerolearn.learning.uncertainty import Estimate

PAD = FeatureSpec(command_frame="pad")


def test_an_unknown_command_frame_names_the_key() -> None:
    with pytest.raises(ConfigError, match="command_frame"):
        FeatureSpec(command_frame="world")  # type: ignore[arg-type]


def test_pad_velocity_is_rotated_into_the_heading_frame() -> None:
    # facing east (yaw +90°): a pad driving north goes to the vehicle's left
    f, r = pad_velocity_heading((1.0, 0.0), math.pi / 2)
    assert f == pytest.approx(0.0, abs=1e-12) and r == pytest.approx(-1.0)
    yaw = np.array([0.0, math.pi / 2, -2.0])
    vel = np.array([[0.3, 0.1], [1.0, 0.0], [-0.2, 0.4]])
    batched = pad_velocity_heading_matrix(vel, yaw)
    for row, v, y in zip(batched, vel, yaw, strict=True):
        np.testing.assert_allclose(row, pad_velocity_heading(v, float(y)), atol=1e-12)


def test_the_offset_is_horizontal_and_only_in_the_pad_frame() -> None:
    assert frame_offset(FeatureSpec(), (0.3, -0.2)) == (0.0, 0.0, 0.0, 0.0)
    assert frame_offset(PAD, (0.3, -0.2)) == (0.3, -0.2, 0.0, 0.0)
    np.testing.assert_array_equal(frame_offsets(FeatureSpec(), np.ones((2, 2))), np.zeros((2, 4)))
    np.testing.assert_array_equal(frame_offsets(PAD, np.array([[0.3, -0.2]])),
                                  [[0.3, -0.2, 0.0, 0.0]])
    assert "command_frame='pad'" in PAD.describe()
    assert "command_frame" not in FeatureSpec().describe()


def _snap(pad_vel_ned: tuple[float, float], yaw_rad: float) -> Snapshot:
    v = VehicleState(1.0, (0.0, 0.0, -2.0), (0.1, 0.0, 0.0), yaw_rad, 2.0)
    return Snapshot(v, None, 2.0, 0.0, 0.0, False, False, pad_vel_ned_est_mps=pad_vel_ned)


def test_the_daemon_adds_the_estimated_pad_velocity_to_the_mean_only() -> None:
    est = Estimate(mean=(0.1, 0.2, 0.3, 0.0), std=(0.01, 0.02, 0.03, 0.0), uncertainty=0.5,
                   version=3)
    snap = _snap((0.0, 0.25), 0.0)  # pad driving east at 0.25 m/s, vehicle facing north
    assert pad_velocity_of(snap) == pytest.approx((0.0, 0.25))
    out = in_command_frame(est, PAD, snap)
    assert out.mean == pytest.approx((0.1, 0.45, 0.3, 0.0))
    assert (out.std, out.uncertainty, out.version) == (est.std, est.uncertainty, est.version)
    assert in_command_frame(est, FeatureSpec(), snap) is est
    no_fix = in_command_frame(est, PAD, _snap((math.nan, math.nan), 0.0))
    assert math.isnan(no_fix.mean[0]) and no_fix.mean[2] == 0.3  # → the envelope holds


def _sample(frame: int, human: tuple[float, float, float, float],
            pad_vel: tuple[float, float]) -> Sample:
    return Sample(t_s=frame / 50, episode_index=0, frame_index=frame,
                  kind=EpisodeKind.DEMONSTRATION, source=Source.HUMAN,
                  state=(1.0, 0.5, 2.0), action=human, human_action=human,
                  pad_vel_heading_est_mps=pad_vel)


def test_pad_frame_targets_are_the_human_command_minus_the_recorded_estimate() -> None:
    buf = ReplayBuffer(3)
    buf.append(_sample(0, (0.5, 0.0, 0.2, 0.0), (0.25, -0.1)))
    buf.append(_sample(1, (0.4, 0.1, 0.2, 0.0), (math.nan, math.nan)))  # no estimate yet
    _, y_vehicle = buf.training_arrays()
    _, y_pad = buf.training_arrays(pad_frame=True)
    assert len(y_vehicle) == 2 and len(y_pad) == 1
    np.testing.assert_allclose(y_pad[0], [0.25, 0.1, 0.2, 0.0], atol=1e-7)


def _ckpt(spec: FeatureSpec) -> Checkpoint:
    cfg = PolicyConfig()
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(50, spec.n_inputs)), rng.normal(size=(50, 4))
    model = Model(cfg, init_weights(cfg, spec.n_inputs, 4, 0), Normaliser.fit(x, y))
    return Checkpoint(model, spec, 1, 1.7e9, DataSummary(50, 50, 0, 1),
                      TrainMetrics(epochs=1, train_loss_first=1.0, train_loss_last=0.5,
                                   val_loss=0.6))


def test_a_checkpoint_of_one_frame_is_refused_by_the_other(tmp_path: Path) -> None:
    save_checkpoint(_ckpt(PAD), tmp_path / "pad")
    assert load_checkpoint(tmp_path / "pad", PolicyConfig(), PAD).spec.pad_frame
    with pytest.raises(CheckpointError, match="command_frame='pad'"):
        load_checkpoint(tmp_path / "pad", PolicyConfig(), FeatureSpec())
    save_checkpoint(_ckpt(FeatureSpec()), tmp_path / "veh")
    with pytest.raises(CheckpointError, match="command_frame"):
        load_checkpoint(tmp_path / "veh", PolicyConfig(), PAD)


def test_replay_adds_the_recorded_estimate_to_a_pad_frame_policy() -> None:
    from aerolearn.data.buffer import SampleColumns
    from aerolearn.experiments.replay import replay_columns

    samples = [_sample(i, (0.1, 0.0, 0.2, 0.0), (0.05 * i, -0.1)) for i in range(4)]
    cols = SampleColumns.from_samples(samples, 3)
    pad, vehicle = _ckpt(PAD), _ckpt(FeatureSpec())  # the same weights
    net = vehicle.model.predict(cols.state.astype(np.float64))
    np.testing.assert_allclose(replay_columns(cols, vehicle).action, net)
    shifted = net.copy()
    shifted[:, :2] += cols.pad_vel_heading_est_mps
    np.testing.assert_allclose(replay_columns(cols, pad).action, shifted, atol=1e-6)
