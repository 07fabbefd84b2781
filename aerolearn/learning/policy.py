"""The learned policy π_θ: configuration, weights, normalisation and the torch network.

Architecture (paper §Implementation Details): a fully connected MLP with hidden layers
130-72-40, tanh activations, dropout p = 0.25 after the first two hidden layers, and a
linear output layer. Dropout is *inverted* (torch's convention): kept units are scaled by
1/(1-p) during training and MC sampling, so the deterministic forward (dropout off) needs
no rescaling.

Initialisation: the paper only says "a normal distribution". We draw every weight from
N(0, (init_gain / sqrt(fan_in))²) ("LeCun normal"; gain 1 by default) and set biases to
zero. A unit-variance normal would saturate the tanh units (fan-in 130 gives
pre-activations with std ≈ 11) and stall training; this std keeps pre-activations at
unit scale.

Normalisation: the network sees standardised inputs and predicts standardised outputs
(dataset mean and std, saved with the weights). Everything this package returns to
callers is in physical units.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch
from numpy.typing import NDArray

from aerolearn.core.config import check_choice, check_positive, check_range
from aerolearn.core.errors import ConfigError

FloatArray = NDArray[np.float32]

MIN_STD = 1e-6
"""A dataset std below this is replaced by 1 (the column is only centred)."""


@dataclass(frozen=True, slots=True)
class PolicyConfig:
    """Network architecture and MC-dropout settings ([policy] in the TOML)."""

    hidden: tuple[int, ...] = (130, 72, 40)
    dropout_p: float = 0.25
    dropout_layers: int = 2  # dropout after each of the first N hidden layers
    activation: Literal["tanh"] = "tanh"
    init: Literal["normal"] = "normal"
    init_gain: float = 1.0  # weight std = init_gain / sqrt(fan_in)
    mc_samples: int = 1000  # T, stochastic passes per estimate
    seed: int = 0
    # The uncertainty estimator: the paper's MC dropout, or a deep ensemble of
    # ``ensemble_members`` networks trained with other seeds (aerolearn.learning.ensemble).
    uncertainty: Literal["mc_dropout", "ensemble"] = "mc_dropout"
    ensemble_members: int = 5

    def __post_init__(self) -> None:
        if not self.hidden:
            raise ConfigError("hidden", "must list at least one layer width", value=self.hidden)
        for i, width in enumerate(self.hidden):
            check_range(f"hidden[{i}]", width, 1, 4096)
        check_range("dropout_p", self.dropout_p, 0.0, 0.95)
        check_range("dropout_layers", self.dropout_layers, 0, len(self.hidden))
        check_choice("activation", self.activation, ("tanh",))
        check_choice("init", self.init, ("normal",))
        check_positive("init_gain", self.init_gain)
        check_range("mc_samples", self.mc_samples, 2, 1_000_000)
        check_range("init_gain", self.init_gain, None, 10.0, "weight std × sqrt(fan_in)")
        check_range("seed", self.seed, 0, None, "seeds are non-negative")
        check_choice("uncertainty", self.uncertainty, ("mc_dropout", "ensemble"))
        check_range("ensemble_members", self.ensemble_members, 2, 64,
                    "members of the deep ensemble (uncertainty = \"ensemble\")")

    def architecture(self) -> dict[str, Any]:
        """The fields a checkpoint must match to be usable (JSON-friendly)."""
        return {
            "hidden": list(self.hidden),
            "dropout_p": self.dropout_p,
            "dropout_layers": self.dropout_layers,
            "activation": self.activation,
        }


def _as_f64_tuple(values: Any) -> tuple[float, ...]:
    return tuple(float(v) for v in np.asarray(values, dtype=np.float64).ravel())


@dataclass(frozen=True, slots=True)
class Normaliser:
    """Per-column mean and std of the policy inputs and outputs (physical units)."""

    in_mean: tuple[float, ...]
    in_std: tuple[float, ...]
    out_mean: tuple[float, ...]
    out_std: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.in_mean) != len(self.in_std) or len(self.out_mean) != len(self.out_std):
            raise ValueError("normaliser mean and std lengths differ")
        values = np.array(self.in_mean + self.in_std + self.out_mean + self.out_std)
        if not np.all(np.isfinite(values)):
            raise ValueError("normaliser holds non-finite values")
        if min(self.in_std + self.out_std) <= 0.0:
            raise ValueError("normaliser std must be > 0")

    @staticmethod
    def fit(
        x: NDArray[Any],
        y: NDArray[Any],
        min_std: float = MIN_STD,
        out_std_floor: Sequence[float] | None = None,
    ) -> Normaliser:
        """Statistics of a dataset; a (near-)constant column gets std 1 (zero-std guard).

        ``out_std_floor`` (physical units, one per output) bounds each output scale from
        below: an axis the pilot barely used (yaw rate: 99 % exact zeros, std ~0.002 rad/s)
        would otherwise turn stick tremor into 20-σ targets that dominate the loss and make
        the validation gate noise."""
        x64, y64 = np.asarray(x, np.float64), np.asarray(y, np.float64)
        if x64.ndim != 2 or y64.ndim != 2 or len(x64) != len(y64) or len(x64) == 0:
            raise ValueError(f"need X (N, n_in) and Y (N, n_out), got {x64.shape}, {y64.shape}")

        def guarded(std: NDArray[np.float64]) -> NDArray[np.float64]:
            return np.where(std < min_std, 1.0, std)

        return Normaliser(
            _as_f64_tuple(x64.mean(0)),
            _as_f64_tuple(guarded(x64.std(0))),
            _as_f64_tuple(y64.mean(0)),
            _as_f64_tuple(_floored(guarded(y64.std(0)), out_std_floor)),
        )

    @staticmethod
    def identity(n_inputs: int, n_outputs: int) -> Normaliser:
        zeros_in, zeros_out = (0.0,) * n_inputs, (0.0,) * n_outputs
        return Normaliser(zeros_in, (1.0,) * n_inputs, zeros_out, (1.0,) * n_outputs)

    def norm_x(self, x: NDArray[Any]) -> NDArray[np.float64]:
        return (np.asarray(x, np.float64) - self.in_mean) / self.in_std

    def norm_y(self, y: NDArray[Any]) -> NDArray[np.float64]:
        return (np.asarray(y, np.float64) - self.out_mean) / self.out_std

    def denorm_y(self, y_std: NDArray[Any]) -> NDArray[np.float64]:
        return np.asarray(y_std, np.float64) * self.out_std + self.out_mean

    def to_json(self) -> dict[str, list[float]]:
        return {k: list(getattr(self, k)) for k in ("in_mean", "in_std", "out_mean", "out_std")}

    @staticmethod
    def from_json(data: Mapping[str, Any]) -> Normaliser:
        keys = ("in_mean", "in_std", "out_mean", "out_std")
        return Normaliser(*(tuple(float(v) for v in data[k]) for k in keys))


def _floored(std: NDArray[np.float64], floor: Sequence[float] | None) -> NDArray[np.float64]:
    if floor is None:
        return std
    f = np.asarray(floor, np.float64)
    if f.shape != std.shape:
        raise ValueError(f"out_std_floor has {f.size} entries for {std.size} outputs")
    return np.maximum(std, f)


def _frozen_f32(a: NDArray[Any]) -> FloatArray:
    out = np.array(a, dtype=np.float32, order="C", copy=True)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, slots=True)
class PolicyWeights:
    """Linear layers (W of shape (out, in), b of shape (out,)), float32, read-only copies."""

    layers: tuple[tuple[NDArray[Any], NDArray[Any]], ...]  # stored as float32

    def __post_init__(self) -> None:
        frozen = tuple((_frozen_f32(w), _frozen_f32(b)) for w, b in self.layers)
        for i, (w, b) in enumerate(frozen):
            if w.ndim != 2 or b.shape != (w.shape[0],):
                raise ValueError(f"layer {i}: bad shapes W{w.shape} b{b.shape}")
            if i and w.shape[1] != frozen[i - 1][0].shape[0]:
                raise ValueError(f"layer {i}: input width {w.shape[1]} != previous output")
        object.__setattr__(self, "layers", frozen)

    def __reduce__(self) -> tuple[Any, ...]:
        return (PolicyWeights, (self.layers,))  # unpickled copies are re-frozen too

    @property
    def n_inputs(self) -> int:
        return int(self.layers[0][0].shape[1])

    @property
    def n_outputs(self) -> int:
        return int(self.layers[-1][0].shape[0])

    @property
    def hidden(self) -> tuple[int, ...]:
        return tuple(int(w.shape[0]) for w, _ in self.layers[:-1])

    def all_finite(self) -> bool:
        return all(bool(np.isfinite(w).all() and np.isfinite(b).all()) for w, b in self.layers)

    def to_tensors(self) -> dict[str, FloatArray]:
        """Flat name → array map (the safetensors layout)."""
        out: dict[str, FloatArray] = {}
        for i, (w, b) in enumerate(self.layers):
            out[f"layer{i}.weight"], out[f"layer{i}.bias"] = w, b
        return out

    @staticmethod
    def from_tensors(tensors: Mapping[str, NDArray[Any]]) -> PolicyWeights:
        n = len(tensors) // 2
        expected = {f"layer{i}.{k}" for i in range(n) for k in ("weight", "bias")}
        if n == 0 or set(tensors) != expected:
            raise ValueError(f"unexpected tensor names {sorted(tensors)}")
        return PolicyWeights(
            tuple((tensors[f"layer{i}.weight"], tensors[f"layer{i}.bias"]) for i in range(n))
        )


def init_weights(config: PolicyConfig, n_inputs: int, n_outputs: int, seed: int) -> PolicyWeights:
    """Fresh weights: N(0, (gain/sqrt(fan_in))²), zero biases (see module docstring)."""
    rng = np.random.default_rng(seed)
    widths = (n_inputs, *config.hidden, n_outputs)
    layers = []
    for fan_in, fan_out in zip(widths[:-1], widths[1:], strict=True):
        w = rng.normal(0.0, config.init_gain / np.sqrt(fan_in), size=(fan_out, fan_in))
        layers.append((w, np.zeros(fan_out)))
    return PolicyWeights(tuple(layers))


@dataclass(frozen=True, slots=True)
class Model:
    """Weights plus the normaliser that gives them physical meaning."""

    config: PolicyConfig
    weights: PolicyWeights
    normaliser: Normaliser

    def __post_init__(self) -> None:
        if self.weights.hidden != self.config.hidden:
            raise ValueError(
                f"weights have hidden {self.weights.hidden}, config {self.config.hidden}"
            )
        if len(self.normaliser.in_mean) != self.weights.n_inputs:
            raise ValueError("normaliser input width does not match the weights")
        if len(self.normaliser.out_mean) != self.weights.n_outputs:
            raise ValueError("normaliser output width does not match the weights")

    def predict(self, x: NDArray[Any]) -> NDArray[np.float64]:
        """Deterministic forward (dropout off) of states (N, n_in) → actions (N, n_out)."""
        h = self.normaliser.norm_x(np.atleast_2d(x))
        for w, b in self.weights.layers[:-1]:
            h = np.tanh(h @ w.T.astype(np.float64) + b)
        w, b = self.weights.layers[-1]
        return self.normaliser.denorm_y(h @ w.T.astype(np.float64) + b)


class PolicyNet(torch.nn.Module):
    """The torch MLP used for training; maps standardised inputs to standardised outputs."""

    def __init__(self, config: PolicyConfig, n_inputs: int, n_outputs: int) -> None:
        super().__init__()
        widths = (n_inputs, *config.hidden, n_outputs)
        self.linears = torch.nn.ModuleList(
            torch.nn.Linear(a, b) for a, b in zip(widths[:-1], widths[1:], strict=True)
        )
        self.dropout_p = config.dropout_p
        self.dropout_layers = config.dropout_layers

    def layers(self) -> list[torch.nn.Linear]:
        return [m for m in self.linears if isinstance(m, torch.nn.Linear)]

    def forward(self, x: torch.Tensor, masks: Sequence[torch.Tensor] | None = None) -> torch.Tensor:
        """Standardised inputs → standardised outputs.

        Dropout follows ``self.training`` unless ``masks`` are given: one per dropout layer,
        already scaled (entries 0 or 1/(1-p)), as :mod:`aerolearn.learning.training` draws them.
        """
        *hidden, last = self.layers()
        for i, layer in enumerate(hidden):
            x = torch.tanh(layer(x))
            if i < self.dropout_layers:
                if masks is None:
                    x = torch.nn.functional.dropout(x, self.dropout_p, self.training)
                else:
                    x = x * masks[i]
        out: torch.Tensor = last(x)
        return out

    @staticmethod
    def from_weights(config: PolicyConfig, weights: PolicyWeights) -> PolicyNet:
        net = PolicyNet(config, weights.n_inputs, weights.n_outputs)
        with torch.no_grad():
            for layer, (w, b) in zip(net.layers(), weights.layers, strict=True):
                layer.weight.copy_(torch.from_numpy(np.array(w)))
                layer.bias.copy_(torch.from_numpy(np.array(b)))
        return net

    def export_weights(self) -> PolicyWeights:
        return PolicyWeights(
            tuple(
                (layer.weight.detach().cpu().numpy(), layer.bias.detach().cpu().numpy())
                for layer in self.layers()
            )
        )
