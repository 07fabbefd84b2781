"""Policy checkpoints without pickle, and a versioned store that keeps every version.

A checkpoint is a directory holding ``weights.safetensors`` (the float32 layer tensors)
and ``meta.json`` (architecture, feature spec, normaliser, version, creation time,
training-data summary, metrics and the sha256 of the tensor file). Loading refuses, with
a :class:`~aerolearn.core.errors.CheckpointError` naming the cause, anything truncated,
garbled, hash-mismatched, non-finite or built for another architecture or feature spec
(docs/design.md §6, §7).

Estimator: ``meta.json`` records ``estimator`` (``[policy] uncertainty``; absent in older
checkpoints, which are MC dropout). An ensemble checkpoint keeps member 0 in
``weights.safetensors`` (so its layout is a plain policy's) and members 1…K-1 in
``members.safetensors`` with their normalisers in the metadata. A checkpoint of the other
estimator, or with another member count, is *refused* (named in the reason): an MC-dropout
policy has no members to form an ensemble, and flying one member of an ensemble with MC
dropout would silently change what the cues mean.

:class:`PolicyStore` writes version ``vNNNNNN`` into a temporary directory, fsyncs it,
renames it into place with ``os.replace`` (atomic) and fsyncs the parent, so a crash
leaves either the whole version or nothing. Versions are never overwritten or deleted;
:meth:`PolicyStore.latest_good` skips refused ones and reports them. One writer per store.
Everything here does disk I/O: call it off the tick (an executor).
"""

from __future__ import annotations

import dataclasses
import errno
import hashlib
import json
import math
import os
import re
import shutil
import uuid
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from safetensors.numpy import load as st_load
from safetensors.numpy import save as st_save

from aerolearn.core.errors import CheckpointError
from aerolearn.core.types import EpisodeKind, Sample
from aerolearn.data.faults import fault_point
from aerolearn.learning.ensemble_io import (
    MEMBERS_FILE,
    check_estimator,
    estimator_meta,
    members_blob,
    read_members,
)
from aerolearn.learning.features import FeatureSpec
from aerolearn.learning.policy import Model, Normaliser, PolicyConfig, PolicyWeights

FORMAT = "aerolearn-policy"
FORMAT_VERSION = 1
WEIGHTS_FILE = "weights.safetensors"
META_FILE = "meta.json"
_VERSION_DIR = re.compile(r"^v(\d{6,})$")


@dataclass(frozen=True, slots=True)
class DataSummary:
    """What a policy was trained on: human sample counts per episode kind, episodes."""

    n_samples: int = 0
    n_demonstration: int = 0  # human samples from demonstration episodes
    n_intervention: int = 0  # human samples from autonomous episodes (interventions)
    n_episodes: int = 0

    @staticmethod
    def from_samples(samples: Iterable[Sample]) -> DataSummary:
        human = [s for s in samples if s.is_human]
        kinds = [s.kind for s in human]
        return DataSummary(
            n_samples=len(human),
            n_demonstration=sum(k == EpisodeKind.DEMONSTRATION for k in kinds),
            n_intervention=sum(k == EpisodeKind.AUTONOMOUS for k in kinds),
            n_episodes=len({s.episode_index for s in human}),
        )


@dataclass(frozen=True, slots=True)
class TrainMetrics:
    """How a policy's training went; NaN where not applicable (no previous policy)."""

    epochs: int = 0
    train_loss_first: float = math.nan
    train_loss_last: float = math.nan
    val_loss: float = math.nan
    val_loss_previous: float = math.nan
    n_train: int = 0
    n_val: int = 0
    fit_wall_s: float = math.nan
    seed: int = 0


@dataclass(frozen=True, slots=True)
class Checkpoint:
    """A policy ready to fly: model, feature spec and its provenance. version 0 = unsaved."""

    model: Model
    spec: FeatureSpec
    version: int = 0
    created_unix_s: float = 0.0
    data: DataSummary = DataSummary()
    metrics: TrainMetrics = TrainMetrics()
    members: tuple[Model, ...] = ()  # ensemble members after ``model`` (empty: MC dropout)

    @property
    def estimator(self) -> str:
        return "ensemble" if self.members else "mc_dropout"

    @property
    def ensemble(self) -> tuple[Model, ...]:
        """All members, ``model`` first."""
        return (self.model, *self.members)


@dataclass(frozen=True, slots=True)
class Refusal:
    """A stored version that did not load, and why."""

    version: int
    reason: str


@dataclass(frozen=True, slots=True)
class StoreScan:
    """Result of :meth:`PolicyStore.latest_good`."""

    checkpoint: Checkpoint | None
    refused: tuple[Refusal, ...]


def _json_floats(record: Any) -> dict[str, Any]:
    """asdict with NaN → null, since JSON has no NaN."""
    out = dataclasses.asdict(record)
    return {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in out.items()}


def _metadata(ckpt: Checkpoint, sha256: str) -> dict[str, Any]:
    cfg, w = ckpt.model.config, ckpt.model.weights
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "version": ckpt.version,
        "created_unix_s": ckpt.created_unix_s,
        "architecture": {**cfg.architecture(), "n_inputs": w.n_inputs, "n_outputs": w.n_outputs},
        "policy_config": {**dataclasses.asdict(cfg), "hidden": list(cfg.hidden)},
        "feature_spec": {
            "yaw_encoding": ckpt.spec.yaw_encoding,
            "velocity": ckpt.spec.velocity,
            "command_frame": ckpt.spec.command_frame,
            "input_names": list(ckpt.spec.input_names),
            "output_names": list(ckpt.spec.output_names),
        },
        "normaliser": ckpt.model.normaliser.to_json(),
        "training_data": dataclasses.asdict(ckpt.data),
        "metrics": _json_floats(ckpt.metrics),
        "tensors": {"file": WEIGHTS_FILE, "sha256": sha256, "dtype": "float32"},
    }


def _write_synced(path: Path, data: bytes) -> None:
    with path.open("wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def save_checkpoint(ckpt: Checkpoint, path: str | Path) -> None:
    """Write ``ckpt`` as directory ``path`` (must not exist), atomically."""
    target = Path(path)
    tmp = target.parent / f".tmp-{target.name}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir(parents=True)
    try:
        blob = st_save(ckpt.model.weights.to_tensors())
        _write_synced(tmp / WEIGHTS_FILE, blob)
        members = members_blob(ckpt.members) if ckpt.members else None
        if members is not None:
            _write_synced(tmp / MEMBERS_FILE, members)
        meta = _metadata(ckpt, hashlib.sha256(blob).hexdigest())
        meta["estimator"] = estimator_meta(ckpt.members, members)
        _write_synced(tmp / META_FILE, json.dumps(meta, indent=2, allow_nan=False).encode())
        _fsync_dir(tmp)
        fault_point("checkpoint-write")  # tests kill the process here (aerolearn.data.faults)
        if os.path.lexists(target):
            raise FileExistsError(errno.EEXIST, f"checkpoint {target} already exists")
        os.replace(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _fsync_dir(target.parent)


def _read_meta(path: Path) -> dict[str, Any]:
    try:
        text = (path / META_FILE).read_bytes().decode("utf-8")
        meta = json.loads(text)
    except FileNotFoundError:
        raise CheckpointError(str(path), f"{META_FILE} is missing") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(str(path), f"{META_FILE} is not valid JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(str(path), f"{META_FILE} is not an {FORMAT} record")
    if meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            str(path), f"format_version {meta.get('format_version')!r}, expected {FORMAT_VERSION}"
        )
    return meta


def _check_compatible(
    path: Path, meta: Mapping[str, Any], expected: PolicyConfig, spec: FeatureSpec
) -> None:
    _check_features(path, meta["feature_spec"], spec)  # first: it names the keys to change
    want = {**expected.architecture(), "n_inputs": spec.n_inputs, "n_outputs": 4}
    have = meta["architecture"]
    if have != want:
        raise CheckpointError(
            str(path),
            f"incompatible architecture: checkpoint has {have}, configuration expects {want}",
        )


def _check_features(path: Path, have_spec: Mapping[str, Any], spec: FeatureSpec) -> None:
    """The checkpoint's inputs and command frame must be the configured ones (a checkpoint
    from before the velocity features has none; from before command_frame, 'vehicle')."""
    have_vel = have_spec.get("velocity", "none")
    have_yaw = have_spec.get("yaw_encoding")
    have_frame = have_spec.get("command_frame", "vehicle")
    names = have_spec.get("input_names")
    if (have_yaw == spec.yaw_encoding and have_vel == spec.velocity
            and have_frame == spec.command_frame and names == list(spec.input_names)):
        return
    frame = f", command_frame={have_frame!r}" if have_frame != "vehicle" else ""
    raise CheckpointError(
        str(path), f"incompatible features: trained with yaw_encoding={have_yaw!r}, "
        f"velocity={have_vel!r}{frame} (inputs {names}), but [features] here is "
        f"{spec.describe()} (inputs {list(spec.input_names)}): set [features] to the "
        "checkpoint's, or train a new policy",
    )


def _read_weights(path: Path, meta: Mapping[str, Any]) -> PolicyWeights:
    try:
        blob = (path / WEIGHTS_FILE).read_bytes()
    except FileNotFoundError:
        raise CheckpointError(str(path), f"{WEIGHTS_FILE} is missing") from None
    digest = hashlib.sha256(blob).hexdigest()
    if digest != meta["tensors"]["sha256"]:
        raise CheckpointError(
            str(path), f"{WEIGHTS_FILE} sha256 {digest[:12]}… does not match the metadata "
            f"({str(meta['tensors']['sha256'])[:12]}…): corrupt or truncated",
        )
    try:
        tensors = st_load(blob)
        weights = PolicyWeights.from_tensors(
            {k: np.asarray(v, dtype=np.float32) for k, v in tensors.items()}
        )
    except Exception as exc:  # safetensors raises its own error types
        raise CheckpointError(str(path), f"{WEIGHTS_FILE} unreadable ({exc})") from None
    if not weights.all_finite():
        raise CheckpointError(str(path), "weights contain NaN or inf")
    return weights


def _metrics_from_json(data: Mapping[str, Any]) -> TrainMetrics:
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(TrainMetrics):
        value = data[f.name]
        if f.type == "int":
            kwargs[f.name] = int(value)
        else:
            kwargs[f.name] = math.nan if value is None else float(value)
    return TrainMetrics(**kwargs)


def load_checkpoint(path: str | Path, expected: PolicyConfig, spec: FeatureSpec) -> Checkpoint:
    """Load and check a checkpoint directory; raise CheckpointError saying why if unusable."""
    p = Path(path)
    meta = _read_meta(p)
    try:
        _check_compatible(p, meta, expected, spec)
        n_members = check_estimator(p, meta, expected)
        weights = _read_weights(p, meta)
        model = Model(expected, weights, Normaliser.from_json(meta["normaliser"]))
        members = read_members(p, meta, expected, weights) if n_members > 1 else ()
        metrics = _metrics_from_json(meta["metrics"])
        return Checkpoint(
            model=model,
            spec=spec,
            version=int(meta["version"]),
            created_unix_s=float(meta["created_unix_s"]),
            data=DataSummary(**meta["training_data"]),
            metrics=metrics,
            members=members,
        )
    except CheckpointError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        reason = f"{META_FILE} malformed ({type(exc).__name__}: {exc})"
        raise CheckpointError(str(p), reason) from None


class PolicyStore:
    """Versioned checkpoints under one directory: v000001, v000002, … (all kept)."""

    def __init__(self, root: str | Path, expected: PolicyConfig, spec: FeatureSpec) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.expected, self.spec = expected, spec
        for stale in self.root.glob(".tmp-*"):  # a write interrupted by a crash
            shutil.rmtree(stale, ignore_errors=True)

    def path_for(self, version: int) -> Path:
        return self.root / f"v{version:06d}"

    def versions(self) -> list[int]:
        """Every stored version number (good or bad), ascending."""
        found = (_VERSION_DIR.match(p.name) for p in self.root.iterdir() if p.is_dir())
        return sorted(int(m.group(1)) for m in found if m)

    def save(self, ckpt: Checkpoint) -> int:
        """Store ``ckpt`` as the next free version (never reusing a number); return it.

        Any entry named like a version (a stray file too) counts as taken and is skipped,
        so nothing left in the folder can block later saves.
        """
        version = max(self._taken(), default=0)
        for _ in range(100):
            version += 1
            if os.path.lexists(self.path_for(version)):
                continue
            try:
                save_checkpoint(dataclasses.replace(ckpt, version=version), self.path_for(version))
            except OSError as exc:
                if exc.errno not in (errno.EEXIST, errno.ENOTEMPTY, errno.ENOTDIR,
                                     errno.EISDIR):
                    raise
                continue  # another writer took the number: try the next one
            return version
        raise CheckpointError(str(self.root), "could not allocate a new version")

    def _taken(self) -> list[int]:
        """Every number used by an entry named like a version (directory or not)."""
        found = (_VERSION_DIR.match(p.name) for p in self.root.iterdir())
        return [int(m.group(1)) for m in found if m]

    def load(self, version: int) -> Checkpoint:
        ckpt = load_checkpoint(self.path_for(version), self.expected, self.spec)
        if ckpt.version != version:
            raise CheckpointError(
                str(self.path_for(version)), f"metadata says version {ckpt.version}, not {version}"
            )
        return ckpt

    def latest_good(self) -> StoreScan:
        """The newest version that loads; every newer one refused is reported with its reason."""
        refused: list[Refusal] = []
        for version in reversed(self.versions()):
            try:
                return StoreScan(self.load(version), tuple(refused))
            except CheckpointError as exc:
                refused.append(Refusal(version, exc.reason))
        return StoreScan(None, tuple(refused))
