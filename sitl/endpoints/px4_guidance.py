"""Guidance of the SITL's PX4-like autopilot: the velocity setpoint each mode flies.

Pure functions (plus one small filter): :func:`guidance` turns the mode, the estimate and
the offboard setpoint into the body-velocity setpoint the simulator's inner loop tracks;
:class:`Px4VelocityResponse` slows offboard velocity steps down to what PX4 SIH shows.
"""

from __future__ import annotations

import math
from typing import Any

from aerolearn.core.types import VelocityCommand
from aerolearn.links.mavlink_target import ned_to_heading
from sitl.endpoints.px4_inputs import Setpoint

# PX4 SIH's offboard velocity step (1 m/s body forward, measured: 0.63-0.67 / 0.73-0.77 /
# 0.76-0.80 m/s after 1 / 2 / 3 s): a fast part that reaches ~65 % and a slow part (the
# velocity controller's integrator against SIH's drag). Two first-order lags fit it.
PX4_FAST_FRACTION = 0.7
PX4_FAST_TAU_S = 0.1
PX4_SLOW_TAU_S = 7.0


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def goto(
    target_ned: tuple[float, float, float], pos: tuple[float, float, float], yaw_rad: float,
    cfg: Any, *, vz_max_mps: float, yaw_target: float | None = None,
    vxy_max_mps: float | None = None,
) -> VelocityCommand:
    """P position control to ``target_ned``, speed-limited, as a heading-frame velocity."""
    k = cfg.position_gain_per_s
    vn, ve = k * (target_ned[0] - pos[0]), k * (target_ned[1] - pos[1])
    vd = max(-vz_max_mps, min(vz_max_mps, k * (target_ned[2] - pos[2])))
    h, vmax = math.hypot(vn, ve), cfg.max_speed_mps if vxy_max_mps is None else vxy_max_mps
    if h > vmax:
        vn, ve = vn * vmax / h, ve * vmax / h
    fwd, right, down = ned_to_heading((vn, ve, vd), yaw_rad)
    rate = 0.0
    if yaw_target is not None:
        lim = cfg.max_yaw_rate_rad_s
        rate = max(-lim, min(lim, cfg.yaw_gain_per_s * wrap(yaw_target - yaw_rad)))
    return VelocityCommand(fwd, right, down, rate)


def land_speed(cfg: Any, range_alt_m: float) -> float:
    """PX4's LAND descent: MPC_LAND_SPEED, MPC_LAND_CRWL below MPC_LAND_ALT3 (range finder)."""
    return float(cfg.land_crawl_mps if range_alt_m < cfg.land_crawl_alt_m else cfg.land_speed_mps)


def offboard(sp: Setpoint | None, pos: tuple[float, float, float], yaw_rad: float,
             cfg: Any) -> VelocityCommand:
    """The last offboard setpoint, flown until COM_OF_LOSS_T (PX4 keeps it that long)."""
    if sp is None:
        return VelocityCommand()
    if sp.kind == "position_ned":
        return goto(sp.xyz, pos, yaw_rad, cfg, vz_max_mps=cfg.takeoff_speed_mps,
                    yaw_target=sp.yaw_rad)
    f, r, d = sp.xyz if sp.kind == "velocity_body" else ned_to_heading(sp.xyz, yaw_rad)
    rate = sp.yaw_rate_rad_s
    if rate is None:
        rate = goto(pos, pos, yaw_rad, cfg, vz_max_mps=0.0, yaw_target=sp.yaw_rad
                    ).yaw_rate_rad_s
    return VelocityCommand(f, r, d, rate)


def rtl(home_ned: tuple[float, float, float], pos: tuple[float, float, float],
        yaw_rad: float, range_alt_m: float, cfg: Any, return_alt_m: float) -> VelocityCommand:
    """Simplified PX4 Return: climb to ``return_alt_m``, fly home, then descend as LAND."""
    horiz = math.hypot(home_ned[0] - pos[0], home_ned[1] - pos[1])
    if -pos[2] < return_alt_m - 0.3 and horiz > 0.5:
        return goto((pos[0], pos[1], -return_alt_m), pos, yaw_rad, cfg,
                    vz_max_mps=cfg.rtl_climb_mps, vxy_max_mps=0.0)
    if horiz > 0.5:
        return goto((home_ned[0], home_ned[1], -return_alt_m), pos, yaw_rad, cfg,
                    vz_max_mps=cfg.rtl_climb_mps)
    cmd = goto((home_ned[0], home_ned[1], pos[2]), pos, yaw_rad, cfg, vz_max_mps=0.0)
    return VelocityCommand(cmd.forward_mps, cmd.right_mps, land_speed(cfg, range_alt_m), 0.0)


class Px4VelocityResponse:
    """Two first-order lags on the horizontal offboard velocity setpoint (see above)."""

    def __init__(self) -> None:
        self.f1 = self.f2 = (0.0, 0.0)

    def reset(self, fwd_right: tuple[float, float]) -> None:
        self.f1 = self.f2 = fwd_right

    def __call__(self, cmd: VelocityCommand, dt_s: float) -> VelocityCommand:
        a1 = 1.0 - math.exp(-dt_s / PX4_FAST_TAU_S)
        a2 = 1.0 - math.exp(-dt_s / PX4_SLOW_TAU_S)
        sp = (cmd.forward_mps, cmd.right_mps)
        self.f1 = tuple(f + a1 * (s - f) for f, s in zip(self.f1, sp, strict=True))  # type: ignore[assignment]
        self.f2 = tuple(f + a2 * (s - f) for f, s in zip(self.f2, self.f1, strict=True))  # type: ignore[assignment]
        k = PX4_FAST_FRACTION
        fwd, right = (k * a + (1 - k) * b for a, b in zip(self.f1, self.f2, strict=True))
        return VelocityCommand(fwd, right, cmd.down_mps, cmd.yaw_rate_rad_s)
