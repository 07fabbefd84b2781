"""A daemon flies only checkpoints trained on its own [features]; older ones still load."""

from __future__ import annotations

import json
import logging
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from aerolearn.core.errors import CheckpointError
from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.settings import AppConfig, load_settings
from aerolearn.learning.checkpoint import (
    META_FILE,
    Checkpoint,
    DataSummary,
    PolicyStore,
    TrainMetrics,
    load_checkpoint,
)
from aerolearn.learning.features import FeatureSpec
from aerolearn.learning.policy import Model, Normaliser, init_weights


def _cfg(tmp_path: Path, spec: FeatureSpec) -> AppConfig:
    cfg = load_settings("configs/sitl.toml")
    return replace(cfg, features=spec, run=replace(cfg.run, data_dir=str(tmp_path)))


def _store_policy(root: Path, cfg: AppConfig) -> Path:
    """A (untrained) checkpoint of the configured architecture and features, as v1."""
    n = cfg.features.n_inputs
    rng = np.random.default_rng(0)
    model = Model(cfg.policy, init_weights(cfg.policy, n, 4, 0),
                  Normaliser.fit(rng.normal(size=(40, n)), rng.normal(size=(40, 4))))
    ck = Checkpoint(model, cfg.features, 0, 1.7e9, DataSummary(40, 30, 10, 2),
                    TrainMetrics(epochs=1, train_loss_first=1.0, train_loss_last=0.5))
    store = PolicyStore(root / "policies", cfg.policy, cfg.features)
    return store.path_for(store.save(ck))


async def test_velocity_checkpoint_is_refused_by_a_daemon_without_velocity_features(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    vel = _cfg(tmp_path, FeatureSpec(velocity="pad_relative"))
    _store_policy(tmp_path, vel)
    with caplog.at_level(logging.WARNING):
        async with open_daemon(_cfg(tmp_path, FeatureSpec())) as d:
            assert not d.policy.ready and d.policy.version == -1
    refusal = [r.getMessage() for r in caplog.records if "refused stored policy v1" in r.message]
    assert refusal, caplog.text
    assert "velocity='pad_relative'" in refusal[0] and "velocity='none'" in refusal[0]
    assert "set [features]" in refusal[0]
    scan = PolicyStore(tmp_path / "policies", vel.policy, vel.features).latest_good()
    assert scan.checkpoint is not None and scan.checkpoint.version == 1  # alike: it loads


def test_checkpoint_from_before_the_velocity_features_still_loads(tmp_path: Path) -> None:
    paper = _cfg(tmp_path, FeatureSpec())
    path = _store_policy(tmp_path, paper)
    meta = json.loads((path / META_FILE).read_text())
    del meta["feature_spec"]["velocity"]  # as written before [features] velocity existed
    (path / META_FILE).write_text(json.dumps(meta))
    assert load_checkpoint(path, paper.policy, paper.features).version == 1
    with pytest.raises(CheckpointError, match="velocity='none'.*velocity='vehicle'"):
        load_checkpoint(path, paper.policy, FeatureSpec(velocity="vehicle"))
