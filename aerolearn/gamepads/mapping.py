"""Stick ↔ velocity-command mapping: deadzone, expo, maximum rates (pure functions).

A stick value s in [-1, 1] maps to a rate ``max * shape(s)`` where ``shape`` removes the
deadzone and applies the usual RC expo curve ``(1-e)·u + e·u³`` on the rescaled value u.
``command_to_sticks`` is its exact inverse, used by the simulated pilot, which thinks in
velocities but, like a person, can only move sticks.

Axis conventions: ``forward`` +1 = fly forward, ``right`` +1 = fly right, ``up`` +1 =
climb (so ``down_mps = -up * max_vertical_mps``), ``yaw`` +1 = yaw clockwise seen from above.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from aerolearn.core.config import check_positive, check_range
from aerolearn.core.types import GamepadState, VelocityCommand


@dataclass(frozen=True, slots=True)
class StickShape:
    """Maximum rates and stick shaping shared by every gamepad backend."""

    max_horizontal_mps: float = 1.0
    max_vertical_mps: float = 0.5
    max_yaw_rate_rad_s: float = 0.8
    deadzone: float = 0.05
    expo: float = 0.2

    def __post_init__(self) -> None:
        check_positive("max_horizontal_mps", self.max_horizontal_mps)
        check_positive("max_vertical_mps", self.max_vertical_mps)
        check_positive("max_yaw_rate_rad_s", self.max_yaw_rate_rad_s)
        for key, hi in (("max_horizontal_mps", 20.0), ("max_vertical_mps", 10.0),
                        ("max_yaw_rate_rad_s", 6.3)):
            check_range(key, getattr(self, key), None, hi,
                        "full stick; a multirotor autopilot allows no more (m/s, rad/s)")
        check_range("deadzone", self.deadzone, 0.0, 0.5)
        check_range("expo", self.expo, 0.0, 1.0)


def shape_axis(s: float, deadzone: float, expo: float) -> float:
    """Stick value → normalised rate in [-1, 1] (deadzone removed, expo applied)."""
    if not math.isfinite(s):
        return 0.0
    s = max(-1.0, min(1.0, s))
    mag = abs(s)
    if mag <= deadzone:
        return 0.0
    u = (mag - deadzone) / (1.0 - deadzone)
    return math.copysign((1.0 - expo) * u + expo * u * u * u, s)


def unshape_axis(r: float, deadzone: float, expo: float) -> float:
    """Inverse of :func:`shape_axis`: normalised rate → stick value (r clipped to [-1, 1])."""
    r = max(-1.0, min(1.0, r))
    mag = abs(r)
    if mag == 0.0:
        return 0.0
    if expo == 0.0:
        u = mag
    else:  # solve e u^3 + (1-e) u - mag = 0, monotone on [0, 1]: Newton from u = mag
        u = mag
        for _ in range(20):
            f = expo * u**3 + (1.0 - expo) * u - mag
            u -= f / (3.0 * expo * u * u + (1.0 - expo))
        u = max(0.0, min(1.0, u))
    return math.copysign(deadzone + u * (1.0 - deadzone), r)


def sticks_to_command(pad: GamepadState, shape: StickShape) -> VelocityCommand:
    """Gamepad sticks → body velocity / yaw-rate command."""
    dz, ex = shape.deadzone, shape.expo
    return VelocityCommand(
        forward_mps=shape.max_horizontal_mps * shape_axis(pad.forward, dz, ex),
        right_mps=shape.max_horizontal_mps * shape_axis(pad.right, dz, ex),
        down_mps=-shape.max_vertical_mps * shape_axis(pad.up, dz, ex),
        yaw_rate_rad_s=shape.max_yaw_rate_rad_s * shape_axis(pad.yaw, dz, ex),
    )


def command_to_sticks(
    cmd: VelocityCommand, shape: StickShape
) -> tuple[float, float, float, float]:
    """Velocity command → (forward, right, up, yaw) stick values that produce it."""
    dz, ex = shape.deadzone, shape.expo
    return (
        unshape_axis(cmd.forward_mps / shape.max_horizontal_mps, dz, ex),
        unshape_axis(cmd.right_mps / shape.max_horizontal_mps, dz, ex),
        unshape_axis(-cmd.down_mps / shape.max_vertical_mps, dz, ex),
        unshape_axis(cmd.yaw_rate_rad_s / shape.max_yaw_rate_rad_s, dz, ex),
    )
