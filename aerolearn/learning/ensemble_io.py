"""Ensemble members in a policy checkpoint (``[policy] uncertainty = "ensemble"``).

Member 0 is the checkpoint's ordinary ``weights.safetensors``; members 1…K-1 go to
``members.safetensors``, their normalisers and the file's sha256 into ``meta.json``'s
``estimator`` record (see :mod:`aerolearn.learning.checkpoint` for the refusal rules).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from safetensors.numpy import load as st_load
from safetensors.numpy import save as st_save

from aerolearn.core.errors import CheckpointError
from aerolearn.learning.policy import Model, Normaliser, PolicyConfig, PolicyWeights

MEMBERS_FILE = "members.safetensors"


def members_blob(members: Sequence[Model]) -> bytes:
    """Members 1…K-1 as one safetensors blob (names ``member{k}.layer{i}.weight``)."""
    tensors = {f"member{k + 1}.{name}": arr for k, m in enumerate(members)
               for name, arr in m.weights.to_tensors().items()}
    return bytes(st_save(tensors))


def estimator_meta(members: Sequence[Model], blob: bytes | None) -> dict[str, Any]:
    """The ``estimator`` record of ``meta.json`` (member 0 is stored as any policy)."""
    if blob is None:
        return {"kind": "mc_dropout"}
    return {"kind": "ensemble", "members": 1 + len(members), "file": MEMBERS_FILE,
            "sha256": hashlib.sha256(blob).hexdigest(),
            "normalisers": [m.normaliser.to_json() for m in members]}


def check_estimator(path: Path, meta: Mapping[str, Any], expected: PolicyConfig) -> int:
    """The checkpoint's estimator must be the configured one; returns its member count."""
    est = meta.get("estimator", {"kind": "mc_dropout"})
    kind = est.get("kind")
    k = int(est.get("members", 1))
    want_k = expected.ensemble_members if expected.uncertainty == "ensemble" else 1
    if kind == expected.uncertainty and k == want_k:
        return k
    have = f"uncertainty={kind!r}" + (f" with {k} members" if kind == "ensemble" else "")
    want = f"{expected.uncertainty!r}" + (
        f" with ensemble_members = {want_k}" if expected.uncertainty == "ensemble" else "")
    raise CheckpointError(
        str(path), f"incompatible estimator: trained for {have}, but [policy] uncertainty here "
        f"is {want}: set [policy] uncertainty (and ensemble_members) to the checkpoint's, or "
        "train a new policy",
    )


def read_members(path: Path, meta: Mapping[str, Any], expected: PolicyConfig,
                  first: PolicyWeights) -> tuple[Model, ...]:
    """Members 1…K-1 of an ensemble checkpoint, hash- and shape-checked."""
    est = meta["estimator"]
    try:
        blob = (path / MEMBERS_FILE).read_bytes()
    except FileNotFoundError:
        raise CheckpointError(str(path), f"{MEMBERS_FILE} is missing") from None
    if hashlib.sha256(blob).hexdigest() != est["sha256"]:
        raise CheckpointError(str(path), f"{MEMBERS_FILE} sha256 does not match the metadata: "
                              "corrupt or truncated")
    try:
        tensors = st_load(blob)
        out = []
        for k, norm in enumerate(est["normalisers"]):
            prefix = f"member{k + 1}."
            w = PolicyWeights.from_tensors({n[len(prefix):]: np.asarray(v, dtype=np.float32)
                                            for n, v in tensors.items() if n.startswith(prefix)})
            out.append(Model(expected, w, Normaliser.from_json(norm)))
    except Exception as exc:  # safetensors raises its own error types
        raise CheckpointError(str(path), f"{MEMBERS_FILE} unreadable ({exc})") from None
    if len(out) != int(est["members"]) - 1 or not all(m.weights.all_finite() for m in out):
        raise CheckpointError(str(path), f"{MEMBERS_FILE} holds missing or non-finite members")
    if any(m.weights.n_inputs != first.n_inputs for m in out):
        raise CheckpointError(str(path), f"{MEMBERS_FILE} members have another input width")
    return tuple(out)
