"""The policy's input and output vectors (paper §Methodology; docs/design.md §2).

Inputs: the pad relative to the vehicle in the heading frame (x forward, y right, metres),
the vehicle's global yaw, and the estimated altitude. Outputs are the operator's gamepad
commands in physical units, in the fixed order :data:`OUTPUT_NAMES`
(forward, right, down velocity in m/s and yaw rate in rad/s).

Yaw encoding: the paper feeds the raw Euler yaw. Raw yaw jumps by 2π where it wraps
(±π), so two nearly identical headings give inputs 2π apart and the network must learn
a discontinuous function there. ``"sincos"`` feeds (sin ψ, cos ψ) instead,
which is continuous everywhere. ``"raw"`` keeps the paper's input, wrapped to (-π, π]:
use it to reproduce the paper, knowing it is discontinuous across ψ = ±π. ``"none"`` (the
default) drops yaw: the pad position is already in the heading frame, so a landing on a static pad
does not depend on the global heading, and with only ~10 demonstrations from random
headings the yaw input acts as a demonstration identifier the network latches onto
(measured: sweeping yaw at a fixed position moved the learned descent rate by up to
0.17 m/s; over 2 seeds of the paper protocol the demo-only rollouts landed 31 cm from the
centre with sin/cos yaw and 19 cm without, R.A.I. 23 vs 11 cm, and the adapted policy
landed on the moving pad 9/12 vs 10/12). A pad towed in a fixed world direction does make
yaw informative; choose per task.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from aerolearn.core.config import check_choice

YawEncoding = Literal["sincos", "raw", "none"]

OUTPUT_NAMES: tuple[str, str, str, str] = ("forward_mps", "right_mps", "down_mps", "yaw_rate_rad_s")
"""Policy output axes, in order; same order as VelocityCommand.as_tuple()."""

N_OUTPUTS = len(OUTPUT_NAMES)


@dataclass(frozen=True, slots=True)
class FeatureSpec:
    """Which inputs the policy sees and how they are encoded."""

    yaw_encoding: YawEncoding = "none"

    def __post_init__(self) -> None:
        check_choice("yaw_encoding", self.yaw_encoding, ("sincos", "raw", "none"))

    @property
    def input_names(self) -> tuple[str, ...]:
        """Names of the state-vector entries, in order (units in the names)."""
        yaw = {"sincos": ("yaw_sin", "yaw_cos"), "raw": ("yaw_rad",), "none": ()}[self.yaw_encoding]
        return ("pad_x_forward_m", "pad_y_right_m", *yaw, "altitude_m")

    @property
    def n_inputs(self) -> int:
        return len(self.input_names)

    @property
    def output_names(self) -> tuple[str, str, str, str]:
        return OUTPUT_NAMES


def wrap_angle_rad(angle_rad: float) -> float:
    """The same angle in (-π, π]."""
    wrapped = math.remainder(angle_rad, 2.0 * math.pi)  # in [-π, π]
    return math.pi if wrapped == -math.pi else wrapped


def state_vector(
    pad_rel_heading_m: Sequence[float],
    yaw_rad: float,
    altitude_m: float,
    spec: FeatureSpec = FeatureSpec(),  # noqa: B008 - frozen, immutable default
) -> tuple[float, ...]:
    """The policy input for one tick, in the order of ``spec.input_names``.

    ``pad_rel_heading_m`` is (x forward, y right[, z down]) as in TargetState; z is not
    an input (the paper uses the altitude estimate instead). Non-finite values pass
    through as NaN: the tick path (envelope) turns a NaN action into a hold.
    """
    if len(pad_rel_heading_m) not in (2, 3):
        raise ValueError(f"pad_rel_heading_m must have 2 or 3 entries, got {pad_rel_heading_m!r}")
    x_m, y_m = float(pad_rel_heading_m[0]), float(pad_rel_heading_m[1])
    return (x_m, y_m, *_yaw_features(float(yaw_rad), spec.yaw_encoding), float(altitude_m))


def _yaw_features(yaw_rad: float, encoding: YawEncoding) -> tuple[float, ...]:
    if encoding == "none":
        return ()
    if encoding == "sincos":
        if not math.isfinite(yaw_rad):
            return (math.nan, math.nan)
        return (math.sin(yaw_rad), math.cos(yaw_rad))
    return (wrap_angle_rad(yaw_rad) if math.isfinite(yaw_rad) else math.nan,)
