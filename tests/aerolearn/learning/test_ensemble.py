"""``[policy] uncertainty = "ensemble"``: configuration, the estimator against its
definition, what it learns (spread larger away from the data), checkpoints of K members."""

from __future__ import annotations

import copy
import dataclasses
import json
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from aerolearn.core.errors import CheckpointError, ConfigError
from aerolearn.daemon.settings import settings_from_mapping
from aerolearn.learning.checkpoint import (
    MEMBERS_FILE,
    META_FILE,
    Checkpoint,
    DataSummary,
    PolicyStore,
    TrainMetrics,
    load_checkpoint,
    save_checkpoint,
)
from aerolearn.learning.ensemble import EnsembleEstimator
from aerolearn.learning.features import FeatureSpec
from aerolearn.learning.policy import Model, Normaliser, PolicyConfig, init_weights
from aerolearn.learning.policy_runtime import make_estimator
from aerolearn.learning.trainer import TrainerConfig, _Job, _run_job
from aerolearn.learning.uncertainty import MCDropoutEstimator

ROOT = Path(__file__).resolve().parents[3]
SPEC = FeatureSpec("sincos")
ENS = PolicyConfig(uncertainty="ensemble", ensemble_members=3)


def _doc(**policy: Any) -> dict[str, Any]:
    doc = tomllib.loads((ROOT / "configs" / "sitl.toml").read_text())
    out = copy.deepcopy(doc)
    out["policy"].update(policy)
    return out


@pytest.mark.parametrize(("key", "value"), [("uncertainty", "bootstrap"),
                                            ("ensemble_members", 1), ("ensemble_members", 65)])
def test_bad_estimator_settings_are_refused_naming_the_key(key: str, value: Any) -> None:
    with pytest.raises(ConfigError) as err:
        settings_from_mapping(_doc(**{key: value}), source="sitl.toml")
    assert err.value.key == f"policy.{key}", err.value.key
    assert f"[policy.{key}]" in str(err.value)


def test_estimator_settings_load_and_mc_dropout_is_the_default() -> None:
    assert PolicyConfig().uncertainty == "mc_dropout"
    assert settings_from_mapping(_doc()).policy.uncertainty == "mc_dropout"
    cfg = settings_from_mapping(_doc(uncertainty="ensemble", ensemble_members=7))
    assert (cfg.policy.uncertainty, cfg.policy.ensemble_members) == ("ensemble", 7)
    # MC dropout needs dropout for any spread; an ensemble does not.
    with pytest.raises(ConfigError, match="dropout_p"):
        settings_from_mapping(_doc(dropout_p=0.0))
    assert settings_from_mapping(_doc(uncertainty="ensemble", dropout_p=0.0)).policy.dropout_p == 0


def _models(n: int, cfg: PolicyConfig = ENS, seed: int = 0) -> list[Model]:
    rng = np.random.default_rng(seed)
    x, y = rng.normal(size=(50, 5)), rng.normal(size=(50, 4))
    return [Model(cfg, init_weights(cfg, 5, 4, seed + k), Normaliser.fit(x + k, y * (k + 1)))
            for k in range(n)]


def test_estimate_is_the_members_mean_and_summed_variance() -> None:
    members = _models(4)
    est = EnsembleEstimator(members, version=3, pin=False, dtype=np.float64)
    x = np.random.default_rng(1).normal(size=(20, 5))
    preds = np.stack([m.predict(x) for m in members])
    b = est.estimate_batch(x)
    np.testing.assert_allclose(b.mean, preds.mean(axis=0), rtol=1e-9, atol=1e-12)
    want = preds[:, :, :3].var(axis=0, ddof=1).sum(axis=1)
    np.testing.assert_allclose(b.uncertainty, want, rtol=1e-9)
    one = est.estimate(x[4])
    assert one.version == 3 and one.uncertainty == pytest.approx(want[4], rel=1e-9)
    assert one.mean == pytest.approx(tuple(preds.mean(axis=0)[4]), rel=1e-9, abs=1e-12)
    f32 = EnsembleEstimator(members, pin=False).estimate_batch(x)  # the daemon's dtype
    np.testing.assert_allclose(f32.uncertainty, want, rtol=1e-3)


def test_trained_ensemble_is_more_uncertain_far_from_the_data() -> None:
    """The trainer's own recipe (its worker's job, run in-process) on a smooth target:
    off the data the members extrapolate differently, on it they agree."""
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, size=(1500, 5))
    y = np.column_stack([np.tanh(x[:, 0] - x[:, 2]), 0.5 * x[:, 1], x[:, 2] * x[:, 0],
                         0.1 * x[:, 3]])
    cfg = dataclasses.replace(ENS, ensemble_members=5)
    tr = TrainerConfig(lr=1e-3)
    reply = _run_job(_Job(x, y, None, cfg, tr, epochs=15, seed=0))
    assert reply.fit is not None and reply.verdict is not None and not reply.error
    assert len(reply.members) == 4
    est = EnsembleEstimator((reply.fit.model, *reply.members), pin=False)
    near = est.estimate_batch(rng.uniform(-1, 1, size=(300, 5))).uncertainty
    far_x = rng.uniform(-1, 1, size=(300, 5))
    far_x[:, :3] = np.sign(far_x[:, :3]) * rng.uniform(3, 5, size=(300, 3))
    far = est.estimate_batch(far_x).uncertainty
    # Measured (seed 0): median ratio 3.9, P(far > near) 0.92; the bounds leave margin.
    auc = float((far[:, None] > near[None, :]).mean())  # P(a far state > a near one)
    assert auc > 0.8, auc
    assert np.median(far) > 2 * np.median(near), (np.median(far), np.median(near))
    # A fine-tuning job continues member k from the previous member k.
    again = _run_job(_Job(x, y, reply.fit.model, cfg, TrainerConfig(lr=1e-5), epochs=1, seed=1,
                          init_members=reply.members))
    assert again.fit is not None and len(again.members) == 4, again.error
    for k, m in enumerate(again.members):
        dist = [float(np.abs(m.weights.layers[1][0] - p.weights.layers[1][0]).sum())
                for p in reply.members]
        assert int(np.argmin(dist)) == k and dist[k] > 0, dist


def _ckpt(cfg: PolicyConfig = ENS, version: int = 0) -> Checkpoint:
    models = _models(cfg.ensemble_members if cfg.uncertainty == "ensemble" else 1, cfg)
    return Checkpoint(models[0], SPEC, version, 1.7e9, DataSummary(50, 40, 10, 3),
                      TrainMetrics(epochs=3, train_loss_first=1.0), tuple(models[1:]))


def test_ensemble_checkpoint_round_trip(tmp_path: Path) -> None:
    ck = _ckpt(version=2)
    save_checkpoint(ck, tmp_path / "c")
    meta = json.loads((tmp_path / "c" / META_FILE).read_text())
    assert meta["estimator"]["kind"] == "ensemble" and meta["estimator"]["members"] == 3
    back = load_checkpoint(tmp_path / "c", ENS, SPEC)
    assert back.estimator == "ensemble" and len(back.ensemble) == 3
    for a, b in zip(ck.ensemble, back.ensemble, strict=True):
        assert a.normaliser == b.normaliser
        for (wa, ba), (wb, bb) in zip(a.weights.layers, b.weights.layers, strict=True):
            assert np.array_equal(wa, wb) and np.array_equal(ba, bb)
    assert isinstance(make_estimator(back, pin=False), EnsembleEstimator)
    mc = PolicyConfig()
    save_checkpoint(_ckpt(mc), tmp_path / "m")
    meta = json.loads((tmp_path / "m" / META_FILE).read_text())
    assert meta["estimator"] == {"kind": "mc_dropout"}
    assert not (tmp_path / "m" / MEMBERS_FILE).exists()
    assert isinstance(make_estimator(load_checkpoint(tmp_path / "m", mc, SPEC), pin=False),
                      MCDropoutEstimator)


def test_a_checkpoint_of_the_other_estimator_is_refused(tmp_path: Path) -> None:
    save_checkpoint(_ckpt(), tmp_path / "e")
    save_checkpoint(_ckpt(PolicyConfig()), tmp_path / "m")
    with pytest.raises(CheckpointError, match="uncertainty='ensemble' with 3 members.*'mc_drop"):
        load_checkpoint(tmp_path / "e", PolicyConfig(), SPEC)
    with pytest.raises(CheckpointError, match="uncertainty='mc_dropout'.*'ensemble'"):
        load_checkpoint(tmp_path / "m", ENS, SPEC)
    with pytest.raises(CheckpointError, match="ensemble_members = 5"):
        load_checkpoint(tmp_path / "e", dataclasses.replace(ENS, ensemble_members=5), SPEC)
    # A checkpoint from before the estimator was recorded is MC dropout.
    meta = json.loads((tmp_path / "m" / META_FILE).read_text())
    del meta["estimator"]
    (tmp_path / "m" / META_FILE).write_text(json.dumps(meta))
    assert load_checkpoint(tmp_path / "m", PolicyConfig(), SPEC).estimator == "mc_dropout"


def test_a_corrupt_members_file_is_refused_and_skipped_by_the_store(tmp_path: Path) -> None:
    store = PolicyStore(tmp_path, ENS, SPEC)
    assert store.save(_ckpt()) == 1 and store.save(_ckpt()) == 2
    blob = bytearray((store.path_for(2) / MEMBERS_FILE).read_bytes())
    blob[-5] ^= 0xFF
    (store.path_for(2) / MEMBERS_FILE).write_bytes(bytes(blob))
    scan = store.latest_good()
    assert scan.checkpoint is not None and scan.checkpoint.version == 1
    assert [r.version for r in scan.refused] == [2]
    assert MEMBERS_FILE in scan.refused[0].reason and "sha256" in scan.refused[0].reason


def test_batched_evaluation_flies_an_ensemble_checkpoint_as_the_daemon_does() -> None:
    """evaluate / the scenario suite fly the members' mean (what the daemon's estimator
    returns as the action), not member 0 alone."""
    from aerolearn.experiments.evaluate import Observations, checkpoint_actor, policy_inputs

    ck = _ckpt()
    rng = np.random.default_rng(4)
    n = 64
    obs = Observations(0.0, rng.uniform(-3, 3, (n, 3)), rng.uniform(-np.pi, np.pi, n),
                       rng.uniform(0.1, 2.5, n), np.zeros((n, 3)), rng.normal(0, 0.5, (n, 3)))
    act = checkpoint_actor(ck)(obs, 0.02)
    x = policy_inputs(obs, ck.spec)
    est = make_estimator(ck, pin=False)
    want = np.array([est.estimate(row).mean for row in x])
    np.testing.assert_allclose(act, want, rtol=1e-4, atol=1e-6)
    member0 = ck.model.predict(x)
    assert np.abs(act - member0).max() > 1e-3  # the members differ: the mean is not member 0


@pytest.mark.parametrize(("name", "estimator"), [
    ("px4.toml", "ensemble"), ("rosflight.toml", "ensemble"),  # the field configurations
    ("sitl.toml", "mc_dropout"), ("px4-sih.toml", "mc_dropout"),  # the paper's sessions
    ("rosflight-sil.toml", "mc_dropout")])
def test_the_shipped_configs_fly_the_estimator_the_readme_names(name: str,
                                                                estimator: str) -> None:
    from aerolearn.daemon.settings import load_settings

    cfg = load_settings(ROOT / "configs" / name)
    assert cfg.policy.uncertainty == estimator
    if estimator == "ensemble":
        assert cfg.policy.ensemble_members == 5
