"""Deep-ensemble uncertainty: K independently trained members, one deterministic forward each.

The alternative to MC dropout behind ``[policy] uncertainty = "ensemble"``: the background
trainer fits K members of the same architecture on the same data with the same recipe
(other seeds; :mod:`aerolearn.learning.trainer`), the checkpoint stores all of them, and
this estimator returns the members' mean as the action and their spread as the
uncertainty. The spread is defined exactly as MC dropout's (:mod:`.uncertainty`): the
per-axis variance over the K predictions (ddof=1), summed over forward, right and down, in
(m/s)², so the cue thresholds mean the same kind of number for either estimator.

Each member runs dropout-off (its deterministic forward, as :meth:`Model.predict`). Every
member's normalisers are folded into its first and last layer and the K members are
stacked, so one estimate is a handful of batched (K, ·) products in float32: K = 5 small
forwards instead of T = 1000 passes (tools/bench_inference.py measures both in one run).
There are no masks: :meth:`EnsembleEstimator.refresh_masks` is a no-op kept for the
runtime's interface, and the estimate is a deterministic function of the state.

Not re-entrant in the same sense as MC dropout: :meth:`estimate` belongs to one caller (the
tick); :meth:`estimate_batch` allocates nothing shared and may run in an executor.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from aerolearn.learning.policy import Model
from aerolearn.learning.uncertainty import (
    UNCERTAINTY_AXES,
    BatchEstimate,
    DType,
    Estimate,
    pin_threads,
)

Arr = NDArray[Any]


def _fold_member(model: Model) -> list[tuple[Arr, Arr]]:
    """The member's layers (W (out, in), b) in float64 with both normalisers folded in."""
    norm, layers = model.normaliser, model.weights.layers
    out: list[tuple[Arr, Arr]] = []
    for j, (w32, b32) in enumerate(layers):
        w, b = w32.astype(np.float64), b32.astype(np.float64)
        if j == 0:
            w = w / np.asarray(norm.in_std)
            b = b - w @ np.asarray(norm.in_mean)
        if j == len(layers) - 1:
            w = w * np.asarray(norm.out_std)[:, None]
            b = b * np.asarray(norm.out_std) + np.asarray(norm.out_mean)
        out.append((w, b))
    return out


class EnsembleEstimator:
    """Mean action and spread of K policy members (see module docstring)."""

    def __init__(self, members: Sequence[Model], *, version: int = 0, pin: bool = True,
                 dtype: DType = np.float32) -> None:
        if len(members) < 2:
            raise ValueError(f"an ensemble needs at least 2 members, got {len(members)}")
        arch = members[0].config.architecture()
        if any(m.config.architecture() != arch for m in members[1:]):
            raise ValueError("ensemble members have different architectures")
        self.threads = pin_threads() if pin else "not pinned"
        self.members, self.version, self.mode = tuple(members), version, "ensemble"
        self.samples = len(members)
        folded = [_fold_member(m) for m in members]
        # layer j: W stacked as (K, in, out) for x (K, in) @ W → (K, out); b as (K, out)
        self._wt = tuple(np.ascontiguousarray(np.stack([f[j][0].T for f in folded]), dtype=dtype)
                         for j in range(len(folded[0])))
        self._b = tuple(np.stack([f[j][1] for f in folded]).astype(dtype)
                        for j in range(len(folded[0])))
        self._dtype = dtype

    @property
    def n_inputs(self) -> int:
        return int(self._wt[0].shape[1])

    def refresh_masks(self) -> None:
        """Nothing to refresh: an ensemble has no dropout masks."""

    def _predictions(self, x: Arr) -> Arr:
        """Every member's action for states x (N, n_in): (K, N, n_out), physical units."""
        h = np.broadcast_to(x, (len(self.members), *x.shape))
        last = len(self._wt) - 1
        for j, (w, b) in enumerate(zip(self._wt, self._b, strict=True)):
            h = np.matmul(h, w) + b[:, None, :]
            if j < last:
                h = np.tanh(h)
        return h

    def _moments(self, x: Arr) -> tuple[Arr, Arr]:
        preds = self._predictions(x).astype(np.float64)
        mean = preds.mean(axis=0)
        return mean, ((preds - mean) ** 2).sum(axis=0) / (len(self.members) - 1)

    def estimate(self, x: Sequence[float] | NDArray[Any]) -> Estimate:
        """Mean action, per-axis std and scalar uncertainty for one state (physical units)."""
        xv = np.asarray(x, dtype=self._dtype).reshape(1, -1)
        if xv.shape[1] != self.n_inputs:
            raise ValueError(f"state has {xv.shape[1]} entries, policy expects {self.n_inputs}")
        mean, var = self._moments(xv)
        return Estimate.of(mean[0], var[0], self.version)

    def estimate_batch(self, x: NDArray[Any]) -> BatchEstimate:
        """Estimates for every row of X (N, n_in), e.g. demonstration states for calibration."""
        rows = np.atleast_2d(np.asarray(x, dtype=self._dtype))
        if rows.shape[1] != self.n_inputs:
            raise ValueError(f"states have {rows.shape[1]} columns, policy expects "
                             f"{self.n_inputs}")
        mean, var = self._moments(rows)
        unc = var[:, list(UNCERTAINTY_AXES)].sum(axis=1)
        return BatchEstimate(mean, np.sqrt(var), unc, self.version)
