"""Supervised training of the policy (paper eq. 1, Algorithm 1) and validation of new weights.

Pure and synchronous: no asyncio, no files. :mod:`aerolearn.learning.trainer` runs it in a worker
process.

Interpretation choices (docs/design.md §2):

* An *epoch* is one full pass over the training split of D, in a fresh random order, in
  mini-batches of 64 (the last batch may be smaller). Algorithm 1 increments its "epoch"
  counter once per sampled batch, which would make 30 "epochs" just 30 gradient steps —
  far too few to fit 10 demonstrations — so we read it as a full pass.
* Loss: MSE between the network's output and the human action, both standardised with
  the dataset statistics (so each axis weighs the same whatever its unit); optimiser
  RMSProp, lr 1e-4, torch defaults otherwise (alpha 0.99, eps 1e-8); dropout active
  while training.
* A fraction (10 %) of D, drawn at random, is held out; its loss decides validation.
* Fine-tuning starts from the previous weights and keeps the *original* normaliser by
  default. Refitting it to the grown dataset would change the meaning of every input and
  output the old weights were trained for; a few intervention samples barely move the
  statistics anyway, and an unchanged normaliser keeps the old and new validation losses
  in the same units. ``refit_normaliser=True`` refits it and rewrites the first and last
  layer so the starting network computes exactly the same function (:func:`renormalise`).
* Deterministic given ``seed`` at a fixed thread count: the split, the batch order and the
  dropout masks all come from one numpy Generator, fresh weights from
  :func:`aerolearn.learning.policy.init_weights`; ``torch.manual_seed(seed)`` is set as well (it
  reseeds torch's global generator; the trainer's worker process runs with one thread).
  Masks are drawn by numpy, a few thousand rows at a time, because torch's CPU dropout
  costs ~80 µs per 64×130 mask here — more than the whole forward pass.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from aerolearn.learning.policy import (
    Model,
    Normaliser,
    PolicyConfig,
    PolicyNet,
    PolicyWeights,
    init_weights,
)

IntArray = NDArray[np.int64]


@dataclass(frozen=True, slots=True)
class FitResult:
    """Outcome of :func:`fit`; ``weights``/``normaliser`` are None if it could not start."""

    config: PolicyConfig
    weights: PolicyWeights | None
    normaliser: Normaliser | None
    train_loss_per_epoch: tuple[float, ...]
    val_loss: float
    finite: bool
    reason: str
    val_index: IntArray  # rows of X held out for validation
    n_train: int
    wall_s: float

    @property
    def model(self) -> Model:
        if self.weights is None or self.normaliser is None:
            raise ValueError(f"fit produced no model: {self.reason}")
        return Model(self.config, self.weights, self.normaliser)


@dataclass(frozen=True, slots=True)
class Verdict:
    """Whether candidate weights may replace the previous ones, and why."""

    accepted: bool
    reason: str
    val_loss_new: float
    val_loss_old: float


def renormalise(model: Model, new: Normaliser) -> Model:
    """The same function under a different normaliser (first and last layers rewritten)."""
    old = model.normaliser
    layers = [(w.astype(np.float64), b.astype(np.float64)) for w, b in model.weights.layers]
    s_in = np.asarray(new.in_std) / np.asarray(old.in_std)
    shift = (np.asarray(new.in_mean) - np.asarray(old.in_mean)) / np.asarray(old.in_std)
    w0, b0 = layers[0]
    layers[0] = (w0 * s_in[None, :], b0 + w0 @ shift)
    wl, bl = layers[-1]
    so, sn = np.asarray(old.out_std), np.asarray(new.out_std)
    layers[-1] = (
        wl * (so / sn)[:, None],
        (so * bl + np.asarray(old.out_mean) - np.asarray(new.out_mean)) / sn,
    )
    return Model(model.config, PolicyWeights(tuple(layers)), new)


def _split(n: int, val_fraction: float, rng: np.random.Generator) -> tuple[IntArray, IntArray]:
    """(train, val) row indices; val is empty when val_fraction == 0."""
    order = rng.permutation(n)
    n_val = 0 if val_fraction <= 0 else min(n - 1, max(1, round(val_fraction * n)))
    return np.sort(order[n_val:]), np.sort(order[:n_val])


def _check_shapes(
    config: PolicyConfig, init: Model | None, x: NDArray[Any], y: NDArray[Any]
) -> None:
    if x.ndim != 2 or y.ndim != 2 or len(x) != len(y) or len(x) < 2:
        raise ValueError(f"need X (N, n_in) and Y (N, n_out), N >= 2; got {x.shape}, {y.shape}")
    if init is not None:
        if init.config.architecture() != config.architecture():
            raise ValueError("initial model's architecture differs from the config")
        if (x.shape[1], y.shape[1]) != (init.weights.n_inputs, init.weights.n_outputs):
            raise ValueError(
                f"data has {x.shape[1]} inputs / {y.shape[1]} outputs, initial model "
                f"{init.weights.n_inputs} / {init.weights.n_outputs}"
            )


_MASK_CHUNK_ROWS = 4096  # dropout masks are drawn for this many rows at a time


def _scaled_masks(
    rng: np.random.Generator, rows: int, widths: tuple[int, ...], keep: float
) -> list[torch.Tensor]:
    """Inverted-dropout masks (entries 0 or 1/keep) for ``rows`` training rows."""
    out = []
    for width in widths:
        m = rng.random((rows, width), dtype=np.float32)
        np.floor(m + np.float32(keep), out=m)
        m *= np.float32(1.0 / keep)
        out.append(torch.from_numpy(m))
    return out


def _epochs(
    net: PolicyNet, xt: torch.Tensor, yt: torch.Tensor, epochs: int, batch_size: int,
    opt: torch.optim.Optimizer, rng: np.random.Generator, config: PolicyConfig,
) -> tuple[list[float], str]:
    """Run the epochs; returns per-epoch mean loss and a reason if training went non-finite."""
    losses: list[float] = []
    n, keep = len(xt), 1.0 - config.dropout_p
    widths = config.hidden[: config.dropout_layers]
    chunk = max(batch_size, _MASK_CHUNK_ROWS // batch_size * batch_size)
    net.train()
    for epoch in range(epochs):
        order = torch.from_numpy(rng.permutation(n))
        xe, ye = xt[order], yt[order]
        total = torch.zeros(())
        for c0 in range(0, n, chunk):
            masks = _scaled_masks(rng, min(chunk, n - c0), widths, keep)
            for b0 in range(c0, min(c0 + chunk, n), batch_size):
                sl = slice(b0, b0 + batch_size)
                mb = [m[b0 - c0 : b0 - c0 + batch_size] for m in masks]
                loss = torch.nn.functional.mse_loss(net(xe[sl], mb), ye[sl])
                opt.zero_grad(set_to_none=True)
                loss.backward()  # type: ignore[no-untyped-call]
                opt.step()
                total += loss.detach() * len(ye[sl])
        losses.append(float(total) / n)
        if not np.isfinite(losses[-1]):
            return losses, f"training loss became non-finite in epoch {epoch + 1}"
    return losses, ""


def fit(
    init: Model | None,
    x: NDArray[Any],
    y: NDArray[Any],
    *,
    config: PolicyConfig = PolicyConfig(),  # noqa: B008 - frozen, immutable default
    epochs: int,
    batch_size: int = 64,
    lr: float = 1e-4,
    seed: int = 0,
    val_fraction: float = 0.1,
    weight_decay: float = 0.0,
    refit_normaliser: bool = False,
    out_std_floor: Sequence[float] | None = None,
) -> FitResult:
    """Train from ``init`` (or fresh weights) on states X (N, n_in) → actions Y (N, 4)."""
    t0 = time.perf_counter()
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    _check_shapes(config, init, x, y)
    rng = np.random.default_rng(seed)
    train_idx, val_idx = _split(len(x), val_fraction, rng)

    def failed(reason: str, weights: PolicyWeights | None = None, norm: Normaliser | None = None,
               losses: tuple[float, ...] = (), val: float = np.nan) -> FitResult:
        return FitResult(config, weights, norm, losses, val, False, reason, val_idx,
                         len(train_idx), time.perf_counter() - t0)

    bad_rows = int((~np.isfinite(x).all(1) | ~np.isfinite(y).all(1)).sum())
    if bad_rows:
        return failed(f"training data has {bad_rows} row(s) with NaN or inf")
    start = _starting_model(init, config, x[train_idx], y[train_idx], refit_normaliser, seed,
                            out_std_floor)
    norm = start.normaliser
    torch.manual_seed(seed)
    net = PolicyNet.from_weights(config, start.weights)
    opt = torch.optim.RMSprop(
        net.parameters(), lr=lr, weight_decay=weight_decay, foreach=True
    )
    xt = torch.tensor(norm.norm_x(x[train_idx]), dtype=torch.float32)
    yt = torch.tensor(norm.norm_y(y[train_idx]), dtype=torch.float32)
    losses, reason = _epochs(net, xt, yt, epochs, batch_size, opt, rng, config)
    weights = net.export_weights()
    if reason:
        return failed(reason, weights, norm, tuple(losses))
    eval_idx = val_idx if len(val_idx) else train_idx
    val = standardised_mse(Model(config, weights, norm), x[eval_idx], y[eval_idx], norm)
    finite = weights.all_finite() and bool(np.isfinite(val))
    return FitResult(config, weights, norm, tuple(losses), val, finite,
                     "" if finite else "weights or validation loss non-finite", val_idx,
                     len(train_idx), time.perf_counter() - t0)


def _starting_model(
    init: Model | None, config: PolicyConfig, x: NDArray[np.float64], y: NDArray[np.float64],
    refit: bool, seed: int, out_std_floor: Sequence[float] | None = None,
) -> Model:
    if init is None:
        weights = init_weights(config, x.shape[1], y.shape[1], seed)
        return Model(config, weights, Normaliser.fit(x, y, out_std_floor=out_std_floor))
    return renormalise(init, Normaliser.fit(x, y, out_std_floor=out_std_floor)) if refit else init


def standardised_mse(
    model: Model, x: NDArray[Any], y: NDArray[Any], scale: Normaliser
) -> float:
    """Deterministic (dropout off) MSE, each output axis divided by ``scale.out_std``."""
    err = (model.predict(x) - np.asarray(y, np.float64)) / np.asarray(scale.out_std)
    return float(np.mean(err**2))


def validate(
    candidate: Model,
    previous: Model | None,
    x_val: NDArray[Any],
    y_val: NDArray[Any],
    tolerance: float,
) -> Verdict:
    """Accept finite candidates no worse than ``previous`` by more than ``tolerance`` (relative).

    Both losses use the candidate's output scale, so they are comparable even if the
    normaliser was refitted.
    """
    if len(x_val) == 0:
        raise ValueError("validation set is empty")
    if not candidate.weights.all_finite():
        return Verdict(False, "candidate weights contain NaN or inf", np.nan, np.nan)
    new = standardised_mse(candidate, x_val, y_val, candidate.normaliser)
    if not np.isfinite(new):
        return Verdict(False, f"candidate validation loss is {new}", new, np.nan)
    if previous is None:
        return Verdict(True, f"first policy, validation loss {new:.4g}", new, np.nan)
    old = standardised_mse(previous, x_val, y_val, candidate.normaliser)
    if not np.isfinite(old):
        return Verdict(True, f"previous policy's loss is {old}; candidate {new:.4g}", new, old)
    if new > old * (1.0 + tolerance):
        return Verdict(
            False, f"validation loss {new:.4g} worse than previous {old:.4g} "
            f"beyond tolerance {tolerance:.0%}", new, old,
        )
    return Verdict(True, f"validation loss {new:.4g} vs previous {old:.4g}", new, old)
