"""Fast Monte Carlo dropout: T stochastic passes of the policy in well under a millisecond.

The paper samples the policy T = 1000 times per tick with dropout active; the mean is the
action, the per-axis standard deviation the uncertainty. A per-pass loop in torch costs
~88 ms (docs/design.md §8). This estimator gets the same numbers in ~0.35 ms on one core:

* The input normaliser is folded into the first layer and the output normaliser into the
  last, so the passes run directly in physical units.
* The first hidden layer has no dropout on its input, so it is computed once. Its dropout
  mask is folded into the second layer: for pass t, ``(m_t ⊙ h) W2ᵀ = m_t (h ⊙ W2ᵀ)``, so
  the masks enter as a (T, 130) 0/1 matrix times a (130, 72) matrix. The 1/(1-p) scale of
  inverted dropout is folded into the weights too.
* The remaining layers are batched matmuls over the T passes (float32 BLAS, one thread).

dtype: float32, measured (tools/bench_inference.py; numbers here, one thread): float32 is
~2.5× faster than float64 (single-precision GEMM and SIMD tanh). Rounding is ~1e-7
relative, far below the MC sampling error (~σ/√T ≈ 3 % of σ for the mean). Means and
variances are accumulated over *centred* values so no cancellation occurs.

Masks: a bank or fresh.
  ``"bank"`` (default) — the T dropout masks are drawn ahead of time, and every estimate
  uses the same bank until :meth:`MCDropoutEstimator.refresh_masks` swaps in a new one
  (the caller runs it off the tick, e.g. in an executor every few seconds; the swap is a
  single reference assignment, so it is safe against a concurrent tick).
  ``"fresh"`` — new masks for every estimate (the paper's literal procedure); drawing the
  ~200k random numbers costs about as much as the matrix products (~0.4 ms more).

Statistical judgement (tested in tests/aerolearn/test_uncertainty.py): a bank is T i.i.d.
draws from exactly the distribution fresh masks come from, so for any one state the
bank estimate has the same distribution as a fresh one: the mean is unbiased and the std
carries the same ~1/√(2T) ≈ 2 % relative sampling error. What changes is the correlation
*across ticks*: with a bank, the MC error is frozen, so between refreshes the action and
the uncertainty are smooth deterministic functions of the state. That is an advantage
here — fresh masks inject ~σ/√T of random jitter into every setpoint and make the cue
flicker when the uncertainty sits near a threshold; a bank does neither. Nothing averages
MC noise across ticks, so nothing is lost. A refresh moves the estimates by a step of that
same ~2 % size, well below the spacing of the cue thresholds. Calibrating the thresholds
with :meth:`estimate_batch` on the same bank keeps calibration and runtime consistent.

Std uses ddof=1 (torch's ``std`` default); the scalar uncertainty is the sum of the
per-axis variances of forward, right and down velocity (docs/design.md §2), in (m/s)².

Threads: :func:`pin_threads` sets torch to one thread and limits BLAS to one thread via
``threadpoolctl`` when it is importable. It is not installed here, so BLAS threading is
fixed by the environment at numpy import: set ``OPENBLAS_NUM_THREADS=1`` (and
``OMP_NUM_THREADS=1``, ``MKL_NUM_THREADS=1``) before the process starts, as the Makefile,
tests and benchmarks do. Multi-threaded BLAS on these small matrices was ~6× slower on
the 2-core target (docs/design.md §8).

Not re-entrant: :meth:`estimate` reuses preallocated buffers and belongs to one caller
(the tick). :meth:`estimate_batch` allocates its own, so it may run in an executor (in
``"fresh"`` mode both draw from the estimator's one generator: keep them apart there).
When to refresh: at each episode start is a good default (run it in an executor); each
episode then gets independent MC noise and a steady cue within it.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch
from numpy.typing import NDArray

from aerolearn.learning.policy import Model

MaskMode = Literal["bank", "fresh"]
DType = type[np.float32] | type[np.float64]
Arr = NDArray[Any]
UNCERTAINTY_AXES = (0, 1, 2)  # forward, right, down


def pin_threads() -> str:
    """One torch thread, one BLAS thread where it can be set; returns what was done."""
    torch.set_num_threads(1)
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        env = {k: os.environ.get(k, "unset") for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
        return f"torch=1, BLAS from environment: {env}"
    threadpool_limits(limits=1)
    return "torch=1, BLAS=1 via threadpoolctl"


@dataclass(frozen=True, slots=True)
class Estimate:
    """MC-dropout result for one state, physical units; ``version`` is the policy's."""

    mean: tuple[float, float, float, float]
    std: tuple[float, float, float, float]
    uncertainty: float
    version: int

    @staticmethod
    def of(mean: Arr, var: Arr, version: int) -> Estimate:
        """From one state's per-axis mean and variance (any estimator: MC passes, members);
        the uncertainty is the variance summed over :data:`UNCERTAINTY_AXES`."""
        m, v, s = mean.tolist(), var.tolist(), np.sqrt(var).tolist()
        return Estimate(mean=(m[0], m[1], m[2], m[3]), std=(s[0], s[1], s[2], s[3]),
                        uncertainty=float(sum(v[i] for i in UNCERTAINTY_AXES)),
                        version=version)


@dataclass(frozen=True, slots=True)
class BatchEstimate:
    """MC-dropout results for N states: mean and std (N, 4), uncertainty (N,)."""

    mean: NDArray[np.float64]
    std: NDArray[np.float64]
    uncertainty: NDArray[np.float64]
    version: int


@dataclass(frozen=True, slots=True)
class MaskBank:
    """One 0/1 mask matrix (T, width) per dropout layer, read-only."""

    masks: tuple[Arr, ...]


def draw_mask_bank(
    rng: np.random.Generator, samples: int, widths: Sequence[int], keep: float,
    dtype: DType = np.float32,
) -> MaskBank:
    """Draw T Bernoulli(keep) masks for each dropout layer."""
    masks = []
    for width in widths:
        m = rng.random((samples, width), dtype=dtype)
        _bernoulli_in_place(m, keep)
        m.setflags(write=False)
        masks.append(m)
    return MaskBank(tuple(masks))


def _bernoulli_in_place(u: NDArray[Any], keep: float) -> None:
    """Uniform [0, 1) → 1 with probability ``keep``, else 0: floor(u + keep)."""
    np.add(u, u.dtype.type(keep), out=u)
    np.floor(u, out=u)


@dataclass(frozen=True, slots=True)
class _Folded:
    """Effective weights (float32 by default) with normalisers and dropout scales folded in."""

    w0: Arr  # (H0, n_in), input normaliser folded
    b0: Arr
    wt: tuple[Arr, ...]  # layer j ≥ 1 as (in, out); 1/keep folded where masked
    b: tuple[Arr, ...]  # output layer with the output normaliser folded
    n_masks: int


def _fold(model: Model, dtype: DType) -> _Folded:
    cfg, norm, layers = model.config, model.normaliser, model.weights.layers
    keep = 1.0 - cfg.dropout_p
    w0 = layers[0][0].astype(np.float64) / np.asarray(norm.in_std)
    b0 = layers[0][1].astype(np.float64) - w0 @ np.asarray(norm.in_mean)
    wt, bs = [], []
    for j in range(1, len(layers)):
        w, b = layers[j][0].astype(np.float64), layers[j][1].astype(np.float64)
        if j - 1 < cfg.dropout_layers:
            w = w / keep
        if j == len(layers) - 1:
            w = w * np.asarray(norm.out_std)[:, None]
            b = b * np.asarray(norm.out_std) + np.asarray(norm.out_mean)
        wt.append(np.ascontiguousarray(w.T, dtype=dtype))
        bs.append(b.astype(dtype))
    return _Folded(w0.astype(dtype), b0.astype(dtype), tuple(wt), tuple(bs), cfg.dropout_layers)


class _Workspace:
    """Preallocated per-caller buffers for the T passes."""

    def __init__(self, folded: _Folded, samples: int) -> None:
        dt = folded.w0.dtype
        self.z = [np.empty((samples, w.shape[1]), dt) for w in folded.wt]
        self.a1 = np.empty_like(folded.wt[0])  # h ⊙ W1ᵀ
        self.ones = np.ones(samples, dt)
        widths = [folded.w0.shape[0], *(w.shape[1] for w in folded.wt[:-1])]
        self.fresh = [np.empty((samples, widths[i]), dt) for i in range(folded.n_masks)]


def _passes(f: _Folded, ws: _Workspace, x: Arr, masks: Sequence[Arr]) -> Arr:
    """Outputs of the T passes, (T, n_out), physical units, output bias excluded."""
    h = np.tanh(f.w0 @ x + f.b0)
    np.multiply(f.wt[0], h[:, None], out=ws.a1)
    if f.n_masks == 0:  # no dropout: every pass is the same
        ws.z[0][:] = h @ f.wt[0]
    else:
        np.matmul(masks[0], ws.a1, out=ws.z[0])
    for j in range(1, len(f.wt)):
        z_in = ws.z[j - 1]
        np.add(z_in, f.b[j - 1], out=z_in)
        np.tanh(z_in, out=z_in)
        if j < f.n_masks:
            np.multiply(z_in, masks[j], out=z_in)
        np.matmul(z_in, f.wt[j], out=ws.z[j])
    return ws.z[-1]


def _moments(out: Arr, ones: Arr) -> tuple[Arr, Arr]:
    """Per-axis mean and variance (ddof=1) over the passes, centred accumulation."""
    n = out.shape[0]
    mean = (ones @ out) / n
    centred = out - mean
    np.multiply(centred, centred, out=centred)
    return mean, (ones @ centred) / (n - 1)


class MCDropoutEstimator:
    """Mean action and uncertainty of a policy by T-pass MC dropout (see module docstring)."""

    def __init__(
        self,
        model: Model,
        *,
        version: int = 0,
        samples: int | None = None,
        masks: MaskMode = "bank",
        seed: int | None = None,
        pin: bool = True,
        dtype: DType = np.float32,
        _bank: MaskBank | None = None,
    ) -> None:
        if masks not in ("bank", "fresh"):
            raise ValueError(f"masks must be 'bank' or 'fresh', got {masks!r}")
        self.threads = pin_threads() if pin else "not pinned"
        self.model, self.version, self.mode = model, version, masks
        self.samples = model.config.mc_samples if samples is None else int(samples)
        if self.samples < 2:
            raise ValueError(f"samples must be >= 2, got {self.samples}")
        self._seed = np.random.SeedSequence(model.config.seed if seed is None else seed)
        self._rng = np.random.default_rng(self._seed)
        self._keep = 1.0 - model.config.dropout_p
        self._dtype = dtype
        self._folded = _fold(model, dtype)
        self._mask_widths = tuple(model.config.hidden[: model.config.dropout_layers])
        self._ws = _Workspace(self._folded, self.samples)
        self._bank = _bank if _bank is not None else self._draw_bank()

    @property
    def n_inputs(self) -> int:
        return int(self._folded.w0.shape[1])

    def _draw_bank(self) -> MaskBank:
        return draw_mask_bank(self._rng, self.samples, self._mask_widths, self._keep, self._dtype)

    def refresh_masks(self) -> None:
        """Draw a new mask bank and swap it in (run off the tick; one reference swap)."""
        self._bank = self._draw_bank()

    def with_model(self, model: Model, version: int) -> MCDropoutEstimator:
        """An estimator for new weights of the same architecture, sharing the mask bank."""
        if model.config.architecture() != self.model.config.architecture():
            raise ValueError("new model has a different architecture")
        child = self._seed.spawn(1)[0]
        seed = int(child.generate_state(1)[0])
        return MCDropoutEstimator(
            model, version=version, samples=self.samples, masks=self.mode, seed=seed,
            pin=False, dtype=self._dtype, _bank=self._bank,
        )

    def _masks_for(self, ws: _Workspace) -> Sequence[Arr]:
        if self.mode == "bank":
            return self._bank.masks
        for buf in ws.fresh:
            self._rng.random(out=buf, dtype=self._dtype)
            _bernoulli_in_place(buf, self._keep)
        return ws.fresh

    def _one(self, ws: _Workspace, x: Any) -> tuple[Arr, Arr]:
        xv = np.asarray(x, dtype=self._dtype).reshape(-1)
        if xv.shape[0] != self.n_inputs:
            raise ValueError(f"state has {xv.shape[0]} entries, policy expects {self.n_inputs}")
        mean, var = _moments(_passes(self._folded, ws, xv, self._masks_for(ws)), ws.ones)
        return mean + self._folded.b[-1], var

    def estimate(self, x: Sequence[float] | NDArray[Any]) -> Estimate:
        """Mean action, per-axis std and scalar uncertainty for one state (physical units)."""
        mean, var = self._one(self._ws, x)
        return Estimate.of(mean, var, self.version)

    def estimate_batch(self, x: NDArray[Any]) -> BatchEstimate:
        """Estimates for every row of X (N, n_in), e.g. a whole flight for calibration."""
        rows = np.atleast_2d(np.asarray(x, dtype=np.float64))
        ws = _Workspace(self._folded, self.samples)
        means = np.empty((len(rows), self._folded.b[-1].shape[0]))
        variances = np.empty_like(means)
        for i, row in enumerate(rows):
            means[i], variances[i] = self._one(ws, row)
        unc = variances[:, list(UNCERTAINTY_AXES)].sum(axis=1)
        return BatchEstimate(means, np.sqrt(variances), unc, self.version)
