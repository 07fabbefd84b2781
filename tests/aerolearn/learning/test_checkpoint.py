"""Checkpoints round-trip without pickle; corrupt or incompatible ones are refused."""

import json
import struct
from pathlib import Path

import numpy as np
import pytest

from aerolearn.core.errors import CheckpointError
from aerolearn.core.types import EpisodeKind, Sample, Source
from aerolearn.learning.checkpoint import (
    META_FILE,
    WEIGHTS_FILE,
    Checkpoint,
    DataSummary,
    PolicyStore,
    TrainMetrics,
    load_checkpoint,
    save_checkpoint,
)
from aerolearn.learning.features import FeatureSpec
from aerolearn.learning.policy import Model, Normaliser, PolicyConfig, PolicyWeights, init_weights

CFG = PolicyConfig()
SPEC = FeatureSpec("sincos")


def _ckpt(seed: int = 0, version: int = 0) -> Checkpoint:
    rng = np.random.default_rng(seed)
    x, y = rng.normal(size=(50, 5)), rng.normal(size=(50, 4))
    model = Model(CFG, init_weights(CFG, 5, 4, seed), Normaliser.fit(x, y))
    return Checkpoint(
        model, SPEC, version, 1.7e9 + seed, DataSummary(50, 40, 10, 3),
        TrainMetrics(epochs=30, train_loss_first=1.0, train_loss_last=0.1, val_loss=0.2),
    )


def test_round_trip_keeps_everything(tmp_path: Path) -> None:
    ck = _ckpt(1, version=4)
    save_checkpoint(ck, tmp_path / "c")
    back = load_checkpoint(tmp_path / "c", CFG, SPEC)
    assert back.model.normaliser == ck.model.normaliser
    assert (back.version, back.created_unix_s, back.data) == (4, ck.created_unix_s, ck.data)
    assert back.metrics.val_loss == 0.2 and np.isnan(back.metrics.val_loss_previous)
    for (a, b), (c, d) in zip(back.model.weights.layers, ck.model.weights.layers, strict=True):
        assert np.array_equal(a, c) and np.array_equal(b, d)


def test_files_are_safetensors_and_json_with_a_hash(tmp_path: Path) -> None:
    save_checkpoint(_ckpt(), tmp_path / "c")
    blob = (tmp_path / "c" / WEIGHTS_FILE).read_bytes()
    header_len = struct.unpack("<Q", blob[:8])[0]
    header = json.loads(blob[8 : 8 + header_len])
    assert header["layer0.weight"]["dtype"] == "F32"  # safetensors, not a pickle
    meta = json.loads((tmp_path / "c" / META_FILE).read_text())
    assert len(meta["tensors"]["sha256"]) == 64
    assert meta["architecture"]["hidden"] == [130, 72, 40]
    assert meta["feature_spec"]["input_names"] == list(SPEC.input_names)
    assert set(meta) >= {"normaliser", "training_data", "metrics", "version", "created_unix_s"}


def _corrupt_weights_truncate(d: Path) -> None:
    p = d / WEIGHTS_FILE
    p.write_bytes(p.read_bytes()[:-100])


def _corrupt_weights_flip(d: Path) -> None:
    p = d / WEIGHTS_FILE
    b = bytearray(p.read_bytes())
    b[len(b) // 2] ^= 0xFF
    p.write_bytes(bytes(b))


def _corrupt_meta_truncate(d: Path) -> None:
    p = d / META_FILE
    p.write_bytes(p.read_bytes()[:40])


def _corrupt_meta_binary(d: Path) -> None:
    (d / META_FILE).write_bytes(b"\xff\xfe\x00garbage")


def _corrupt_hash(d: Path) -> None:
    p = d / META_FILE
    meta = json.loads(p.read_text())
    meta["tensors"]["sha256"] = "0" * 64
    p.write_text(json.dumps(meta))


def _corrupt_missing_key(d: Path) -> None:
    p = d / META_FILE
    meta = json.loads(p.read_text())
    del meta["normaliser"]
    p.write_text(json.dumps(meta))


def _corrupt_remove_weights(d: Path) -> None:
    (d / WEIGHTS_FILE).unlink()


@pytest.mark.parametrize(
    ("corrupt", "message"),
    [(_corrupt_weights_truncate, "sha256"), (_corrupt_weights_flip, "sha256"),
     (_corrupt_meta_truncate, "not valid JSON"), (_corrupt_meta_binary, "not valid JSON"),
     (_corrupt_hash, "does not match"), (_corrupt_missing_key, "malformed"),
     (_corrupt_remove_weights, "missing")],
)
def test_corrupt_checkpoints_are_refused(tmp_path: Path, corrupt, message: str) -> None:
    save_checkpoint(_ckpt(), tmp_path / "c")
    corrupt(tmp_path / "c")
    with pytest.raises(CheckpointError, match=message) as info:
        load_checkpoint(tmp_path / "c", CFG, SPEC)
    assert str(tmp_path / "c") in str(info.value)


def test_non_finite_weights_are_refused(tmp_path: Path) -> None:
    ck = _ckpt()
    layers = list(ck.model.weights.layers)
    w = layers[1][0].copy()
    w[3, 3] = np.nan
    layers[1] = (w, layers[1][1])
    bad = Checkpoint(Model(CFG, PolicyWeights(tuple(layers)), ck.model.normaliser), SPEC)
    save_checkpoint(bad, tmp_path / "c")  # saving does not judge; loading does
    with pytest.raises(CheckpointError, match="NaN or inf"):
        load_checkpoint(tmp_path / "c", CFG, SPEC)


def test_incompatible_architecture_or_features_are_refused(tmp_path: Path) -> None:
    save_checkpoint(_ckpt(), tmp_path / "c")
    with pytest.raises(CheckpointError, match="incompatible architecture"):
        load_checkpoint(tmp_path / "c", PolicyConfig(hidden=(64, 32, 16)), SPEC)
    with pytest.raises(CheckpointError, match="incompatible architecture"):
        load_checkpoint(tmp_path / "c", PolicyConfig(dropout_p=0.5), SPEC)
    with pytest.raises(CheckpointError, match="incompatible"):
        load_checkpoint(tmp_path / "c", CFG, FeatureSpec("raw"))
    # MC settings are not architecture: a different T or seed still loads
    assert load_checkpoint(tmp_path / "c", PolicyConfig(mc_samples=200, seed=9), SPEC)


def test_save_never_overwrites(tmp_path: Path) -> None:
    save_checkpoint(_ckpt(1), tmp_path / "c")
    before = (tmp_path / "c" / WEIGHTS_FILE).read_bytes()
    with pytest.raises(FileExistsError):
        save_checkpoint(_ckpt(2), tmp_path / "c")
    assert (tmp_path / "c" / WEIGHTS_FILE).read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["c"]  # no temporary left behind


def test_stray_entries_named_like_versions_never_block_saves(tmp_path: Path) -> None:
    store = PolicyStore(tmp_path, CFG, SPEC)
    assert store.save(_ckpt(1)) == 1
    (tmp_path / "v000002").write_bytes(b"stray file")  # not a checkpoint directory
    assert store.save(_ckpt(2)) == 3  # the next free number
    (tmp_path / "v000004").write_bytes(b"")  # the very next name, taken by a stray file
    assert store.save(_ckpt(3)) == 5
    assert (tmp_path / "v000002").read_bytes() == b"stray file"  # left as it was
    assert store.load(5).version == 5
    scan = store.latest_good()
    assert scan.checkpoint is not None and scan.checkpoint.version == 5


def test_store_versions_and_latest_good_skips_bad_ones(tmp_path: Path) -> None:
    store = PolicyStore(tmp_path / "store", CFG, SPEC)
    assert store.latest_good().checkpoint is None
    assert [store.save(_ckpt(i)) for i in range(3)] == [1, 2, 3]
    names = sorted(p.name for p in (tmp_path / "store").iterdir())
    assert names == ["v000001", "v000002", "v000003"]
    assert store.load(2).version == 2
    _corrupt_weights_flip(store.path_for(3))
    scan = store.latest_good()
    assert scan.checkpoint is not None and scan.checkpoint.version == 2
    assert [r.version for r in scan.refused] == [3] and "sha256" in scan.refused[0].reason
    assert store.save(_ckpt(5)) == 4  # numbers are never reused, bad versions are kept
    assert store.latest_good().checkpoint.version == 4
    assert store.versions() == [1, 2, 3, 4]


def test_store_refuses_a_version_whose_metadata_lies(tmp_path: Path) -> None:
    store = PolicyStore(tmp_path, CFG, SPEC)
    save_checkpoint(_ckpt(version=9), store.path_for(1))
    with pytest.raises(CheckpointError, match="version 9"):
        store.load(1)


def test_store_ignores_and_cleans_interrupted_writes(tmp_path: Path) -> None:
    (tmp_path / ".tmp-v000001-dead").mkdir()
    (tmp_path / ".tmp-v000001-dead" / WEIGHTS_FILE).write_bytes(b"half")
    store = PolicyStore(tmp_path, CFG, SPEC)
    assert store.versions() == [] and not list(tmp_path.glob(".tmp-*"))
    assert store.save(_ckpt()) == 1


def test_data_summary_counts_human_samples_by_kind() -> None:
    def s(ep: int, kind: EpisodeKind, src: Source) -> Sample:
        return Sample(0.0, ep, 0, kind, src, (0.0,) * 5, (0.0,) * 4)

    samples = [s(0, EpisodeKind.DEMONSTRATION, Source.HUMAN)] * 3 + [
        s(1, EpisodeKind.AUTONOMOUS, Source.HUMAN), s(1, EpisodeKind.AUTONOMOUS, Source.POLICY),
        s(2, EpisodeKind.AUTONOMOUS, Source.POLICY),
    ]
    assert DataSummary.from_samples(samples) == DataSummary(4, 3, 1, 2)


def test_garbage_tensors_with_a_matching_hash_are_refused(tmp_path: Path) -> None:
    import hashlib

    save_checkpoint(_ckpt(), tmp_path / "c")
    garbage = b"\x10\x00\x00\x00\x00\x00\x00\x00{not a header!!}"
    (tmp_path / "c" / WEIGHTS_FILE).write_bytes(garbage)
    meta = json.loads((tmp_path / "c" / META_FILE).read_text())
    meta["tensors"]["sha256"] = hashlib.sha256(garbage).hexdigest()
    (tmp_path / "c" / META_FILE).write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="unreadable"):
        load_checkpoint(tmp_path / "c", CFG, SPEC)
