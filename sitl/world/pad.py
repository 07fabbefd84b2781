"""The landing pad: a box of ``size_m`` square (aligned to N/E) and ``height_m`` tall.

It stays put, moves along a straight line (towed at ``speed_mps`` on ``heading_rad``), or
follows a waypoint path start → waypoints (→ start again if ``loop``) at ``speed_mps``.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any, Literal

from aerolearn.core.config import check_choice, check_positive, check_range
from aerolearn.core.errors import ConfigError
from aerolearn.core.types import LandingOutcome


@dataclass(frozen=True)
class PadConfig:
    """Pad geometry and motion (paper: towed at ~0.25 m/s)."""

    motion: Literal["static", "line", "waypoints"] = "static"
    speed_mps: float = 0.25
    heading_rad: float = 0.0  # line motion direction (NED yaw)
    waypoints_ne_m: tuple[tuple[float, float], ...] = ()
    start_ne_m: tuple[float, float] = (0.0, 0.0)
    size_m: float = 1.0
    base_square_m: float = 0.5
    height_m: float = 0.1  # pad top above the floor
    loop: bool = False  # waypoints: back to the start and round again, else stop at the end

    def __post_init__(self) -> None:
        check_choice("motion", self.motion, ("static", "line", "waypoints"))
        check_range("speed_mps", self.speed_mps, 0.0, 20.0)
        check_positive("size_m", self.size_m)
        check_range("size_m", self.size_m, None, 20.0, "m, a landing pad's side")
        check_range("heading_rad", self.heading_rad, -6.3, 6.3, "rad, one turn either way")
        check_range("base_square_m", self.base_square_m, 0.0, self.size_m)
        check_range("height_m", self.height_m, 0.0, 2.0)
        if self.motion == "waypoints" and not self.waypoints_ne_m:
            raise ConfigError("waypoints_ne_m", "needs at least one waypoint for motion "
                              "'waypoints'", value=self.waypoints_ne_m)


def surface_height(ops: Any, n: Any, e: Any, pad: tuple[Any, Any, float, float]) -> Any:
    """Height of the surface under (n, e): pad top inside the pad square, else the floor (0).

    ``pad`` = (north, east, half size, top height), square aligned to N/E; floats or arrays
    (``ops.where`` from sitl.physics.dynamics picks the scalar or numpy form).
    """
    pn, pe, half, top = pad
    inside = (abs(n - pn) <= half) & (abs(e - pe) <= half)
    return ops.where(inside, top, 0.0)


class PadTrack:
    """Pad centre position and velocity as a function of time (pure, precomputed path)."""

    def __init__(self, cfg: PadConfig) -> None:
        self.cfg = cfg
        self.half_m = 0.5 * cfg.size_m
        self.moving = cfg.motion != "static" and cfg.speed_mps > 0.0
        pts = [cfg.start_ne_m, *cfg.waypoints_ne_m]
        if cfg.loop and len(pts) > 1:
            pts.append(cfg.start_ne_m)
        self._pts = pts
        self._cum = [0.0]
        for (n0, e0), (n1, e1) in zip(pts, pts[1:], strict=False):
            self._cum.append(self._cum[-1] + math.hypot(n1 - n0, e1 - e0))

    def state(self, t_s: float) -> tuple[float, float, float, float]:
        """(north, east, v_north, v_east) of the pad centre at time ``t_s``."""
        c = self.cfg
        n0, e0 = c.start_ne_m
        if not self.moving:
            return (n0, e0, 0.0, 0.0)
        if c.motion == "line":
            vn, ve = c.speed_mps * math.cos(c.heading_rad), c.speed_mps * math.sin(c.heading_rad)
            return (n0 + vn * t_s, e0 + ve * t_s, vn, ve)
        return self._along_path(c.speed_mps * t_s)

    def _along_path(self, s: float) -> tuple[float, float, float, float]:
        total = self._cum[-1]
        if total <= 0.0:
            n, e = self._pts[-1]
            return (n, e, 0.0, 0.0)
        if self.cfg.loop:
            s = math.fmod(s, total)
        elif s >= total:
            n, e = self._pts[-1]
            return (n, e, 0.0, 0.0)
        i = max(bisect.bisect_right(self._cum, s) - 1, 0)
        i = min(i, len(self._pts) - 2)
        (n0, e0), (n1, e1) = self._pts[i], self._pts[i + 1]
        seg = self._cum[i + 1] - self._cum[i]
        if seg <= 0.0:
            return (n1, e1, 0.0, 0.0)
        f = (s - self._cum[i]) / seg
        v = self.cfg.speed_mps / seg
        return (n0 + f * (n1 - n0), e0 + f * (e1 - e0), v * (n1 - n0), v * (e1 - e0))


def landing_outcome(
    cfg: PadConfig, reason: str, rel_ne_m: tuple[float, float], speed_mps: float,
    duration_s: float,
) -> LandingOutcome:
    """Outcome of an episode from the CG position relative to the pad centre (N/E axes).

    ``landed`` is true only for a touchdown below the crash speed (on the pad or the floor).
    """
    x, y = rel_ne_m
    half, base = 0.5 * cfg.size_m, 0.5 * cfg.base_square_m
    return LandingOutcome(
        landed=reason == "touchdown",
        on_pad=abs(x) <= half and abs(y) <= half,
        x_m=x, y_m=y, r_m=math.hypot(x, y),
        touchdown_speed_mps=speed_mps, duration_s=duration_s, reason=reason,
        in_base_square=abs(x) <= base and abs(y) <= base,
    )
