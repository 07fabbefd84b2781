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

Velocity (``[features] velocity``, beyond the paper; ``"none"`` keeps its inputs). The
simulated demonstrator (``sitl/pilot``) steers on more than the paper's inputs:

=============================  ===========================  ===============================
quantity (heading frame)       demonstrator (perceived)     policy input
=============================  ===========================  ===============================
pad position x, y              yes (led by ``lead_s``)      always
height / altitude              yes                          always (altitude filter)
yaw                            yes (holds its heading)      ``yaw_encoding``
pad velocity rel. to vehicle   yes (lead of the position)   ``pad_relative`` / ``both``
pad velocity (world)           yes (fed forward)            ``both`` (= relative + vehicle)
vehicle velocity               yes (inside the above)       ``vehicle`` / ``both``
=============================  ===========================  ===============================

``"vehicle"`` adds the vehicle's velocity in the heading frame (forward, right, down;
telemetry). ``"pad_relative"`` adds the pad's velocity relative to the vehicle in the
heading frame (forward, right): the pad's world velocity (estimated from the camera track
by :class:`aerolearn.daemon.pad_track.PadVelocityFilter`, the truth in
:mod:`aerolearn.experiments.evaluate`) minus the vehicle's. ``"both"`` adds both; their
sum is the pad's own velocity, which the demonstrator feeds forward. :func:`state_vector`
(one tick) and :func:`state_matrix` (a batch) are the only places these vectors are built.

Command frame (``[features] command_frame``, beyond the paper; ``"vehicle"`` keeps its
outputs). ``"pad"`` makes the policy command its horizontal velocity *relative to the
pad's motion*: the daemon adds the pad's estimated world velocity, in the heading frame
(:func:`pad_velocity_heading`), to the network's forward and right outputs before the
envelope, and training regresses on the human's command minus the same estimate, as
recorded at that tick (``Sample.pad_vel_heading_est_mps``). On a static pad the estimate
is ≈ 0 and nothing changes; on a pad moving at a steady velocity the landing in the pad's
frame is the static landing the demonstrations show (Galilean invariance, up to the
autopilot's velocity tracking), so no input has to carry the pad's motion. The inputs are
unchanged: ``command_frame`` combines with any ``velocity``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from aerolearn.core.config import check_choice
from aerolearn.core.types import NAN2, NAN3

YawEncoding = Literal["sincos", "raw", "none"]
VelocityFeatures = Literal["none", "vehicle", "pad_relative", "both"]
VELOCITY_CHOICES: tuple[str, ...] = ("none", "vehicle", "pad_relative", "both")
CommandFrame = Literal["vehicle", "pad"]
COMMAND_FRAMES: tuple[str, ...] = ("vehicle", "pad")
VEHICLE_VELOCITY_NAMES = ("vel_forward_mps", "vel_right_mps", "vel_down_mps")
PAD_VELOCITY_NAMES = ("pad_rel_vel_forward_mps", "pad_rel_vel_right_mps")
Arr = NDArray[np.float64]

OUTPUT_NAMES: tuple[str, str, str, str] = ("forward_mps", "right_mps", "down_mps", "yaw_rate_rad_s")
"""Policy output axes, in order; same order as VelocityCommand.as_tuple()."""

N_OUTPUTS = len(OUTPUT_NAMES)


@dataclass(frozen=True, slots=True)
class FeatureSpec:
    """Which inputs the policy sees and how they are encoded."""

    yaw_encoding: YawEncoding = "none"
    velocity: VelocityFeatures = "none"
    command_frame: CommandFrame = "vehicle"

    def __post_init__(self) -> None:
        check_choice("yaw_encoding", self.yaw_encoding, ("sincos", "raw", "none"))
        check_choice("velocity", self.velocity, VELOCITY_CHOICES)
        check_choice("command_frame", self.command_frame, COMMAND_FRAMES)

    @property
    def pad_frame(self) -> bool:
        """The policy's horizontal outputs are relative to the pad's estimated motion."""
        return self.command_frame == "pad"

    @property
    def vehicle_velocity(self) -> bool:
        """The vehicle's heading-frame velocity is an input."""
        return self.velocity in ("vehicle", "both")

    @property
    def pad_velocity(self) -> bool:
        """The pad's heading-frame velocity relative to the vehicle is an input."""
        return self.velocity in ("pad_relative", "both")

    def describe(self) -> str:
        """The spec as its config keys say it, e.g. ``yaw_encoding='none', velocity='both'``
        (``command_frame`` only when it is not the paper's ``'vehicle'``)."""
        frame = f", command_frame={self.command_frame!r}" if self.pad_frame else ""
        return f"yaw_encoding={self.yaw_encoding!r}, velocity={self.velocity!r}{frame}"

    @property
    def input_names(self) -> tuple[str, ...]:
        """Names of the state-vector entries, in order (units in the names)."""
        yaw = {"sincos": ("yaw_sin", "yaw_cos"), "raw": ("yaw_rad",), "none": ()}[self.yaw_encoding]
        veh = VEHICLE_VELOCITY_NAMES if self.vehicle_velocity else ()
        pad = PAD_VELOCITY_NAMES if self.pad_velocity else ()
        return ("pad_x_forward_m", "pad_y_right_m", *yaw, "altitude_m", *veh, *pad)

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


def to_heading(north: float, east: float, yaw_rad: float) -> tuple[float, float]:
    """A world (north, east) vector in the heading frame (forward, right)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return c * north + s * east, -s * north + c * east


def pad_velocity_heading(pad_vel_ned_mps: Sequence[float], yaw_rad: float
                         ) -> tuple[float, float]:
    """The pad's world velocity (north, east[, down]) in the heading frame (forward,
    right): the offset between the pad frame's commands and the vehicle's; NaN in, NaN out."""
    return to_heading(float(pad_vel_ned_mps[0]), float(pad_vel_ned_mps[1]), float(yaw_rad))


def pad_velocity_heading_matrix(pad_vel_ned_mps: Arr, yaw_rad: Arr) -> Arr:
    """:func:`pad_velocity_heading` for N rows: (N, 2) from (N, 2 or 3) and (N,)."""
    p, yaw = np.asarray(pad_vel_ned_mps, np.float64), np.asarray(yaw_rad, np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * p[:, 0] + s * p[:, 1], -s * p[:, 0] + c * p[:, 1]], axis=1)


def frame_offset(spec: FeatureSpec, pad_vel_heading_mps: Sequence[float]
                 ) -> tuple[float, float, float, float]:
    """What to add to the network's output (forward, right, down, yaw rate) to get the
    command: the pad's heading-frame velocity in the pad frame, zero in the vehicle frame."""
    if not spec.pad_frame:
        return (0.0, 0.0, 0.0, 0.0)
    return (float(pad_vel_heading_mps[0]), float(pad_vel_heading_mps[1]), 0.0, 0.0)


def frame_offsets(spec: FeatureSpec, pad_vel_heading_mps: Arr) -> Arr:
    """:func:`frame_offset` for N rows: (N, 4) from (N, 2)."""
    p = np.asarray(pad_vel_heading_mps, np.float64)
    out = np.zeros((p.shape[0], N_OUTPUTS))
    if spec.pad_frame:
        out[:, :2] = p[:, :2]
    return out


def state_vector(
    pad_rel_heading_m: Sequence[float],
    yaw_rad: float,
    altitude_m: float,
    spec: FeatureSpec = FeatureSpec(),  # noqa: B008 - frozen, immutable default
    vel_ned_mps: Sequence[float] = NAN3,
    pad_vel_ned_mps: Sequence[float] = NAN2,
) -> tuple[float, ...]:
    """The policy input for one tick, in the order of ``spec.input_names``.

    ``pad_rel_heading_m`` is (x forward, y right[, z down]) as in TargetState; z is not
    an input (the paper uses the altitude estimate instead). ``vel_ned_mps`` is the
    vehicle's velocity (telemetry) and ``pad_vel_ned_mps`` the pad's (north, east[, down])
    world velocity; each is read only if ``spec`` asks for it. Non-finite values pass
    through as NaN: the tick path (envelope) turns a NaN action into a hold.
    """
    if len(pad_rel_heading_m) not in (2, 3):
        raise ValueError(f"pad_rel_heading_m must have 2 or 3 entries, got {pad_rel_heading_m!r}")
    x_m, y_m = float(pad_rel_heading_m[0]), float(pad_rel_heading_m[1])
    yaw = float(yaw_rad)
    out = (x_m, y_m, *_yaw_features(yaw, spec.yaw_encoding), float(altitude_m))
    if spec.velocity == "none":
        return out
    vn, ve, vd = (float(v) for v in vel_ned_mps[:3])
    if spec.vehicle_velocity:
        out = (*out, *to_heading(vn, ve, yaw), vd)
    if spec.pad_velocity:
        out = (*out, *to_heading(float(pad_vel_ned_mps[0]) - vn,
                                 float(pad_vel_ned_mps[1]) - ve, yaw))
    return out


def state_matrix(pad_rel_heading_m: Arr, yaw_rad: Arr, altitude_m: Arr,
                 spec: FeatureSpec, vel_ned_mps: Arr | None = None,
                 pad_vel_ned_mps: Arr | None = None) -> Arr:
    """:func:`state_vector` for N rows at once: (N, ``spec.n_inputs``).

    ``pad_rel_heading_m`` (N, 2 or 3), ``yaw_rad`` and ``altitude_m`` (N,),
    ``vel_ned_mps`` (N, 3), ``pad_vel_ned_mps`` (N, 2 or 3); the velocities are needed
    only when ``spec`` uses them.
    """
    rel, yaw = np.asarray(pad_rel_heading_m, np.float64), np.asarray(yaw_rad, np.float64)
    cols: list[Arr] = [rel[:, 0], rel[:, 1]]
    if spec.yaw_encoding == "sincos":
        cols += [np.sin(yaw), np.cos(yaw)]
    elif spec.yaw_encoding == "raw":
        wrapped = np.remainder(yaw + math.pi, 2 * math.pi) - math.pi
        cols.append(np.where(wrapped == -math.pi, math.pi, wrapped))
    cols.append(np.asarray(altitude_m, np.float64))
    if spec.velocity != "none":
        if vel_ned_mps is None or (spec.pad_velocity and pad_vel_ned_mps is None):
            raise ValueError(f"features {spec.describe()} need the velocities")
        v = np.asarray(vel_ned_mps, np.float64)
        c, s = np.cos(yaw), np.sin(yaw)
        if spec.vehicle_velocity:
            cols += [c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1], v[:, 2]]
        if spec.pad_velocity:
            p = np.asarray(pad_vel_ned_mps, np.float64)
            dn, de = p[:, 0] - v[:, 0], p[:, 1] - v[:, 1]
            cols += [c * dn + s * de, -s * dn + c * de]
    return np.stack(cols, axis=1)


def _yaw_features(yaw_rad: float, encoding: YawEncoding) -> tuple[float, ...]:
    if encoding == "none":
        return ()
    if encoding == "sincos":
        if not math.isfinite(yaw_rad):
            return (math.nan, math.nan)
        return (math.sin(yaw_rad), math.cos(yaw_rad))
    return (wrap_angle_rad(yaw_rad) if math.isfinite(yaw_rad) else math.nan,)
