"""Wind: a constant mean plus first-order Gauss–Markov gusts (a Dryden-like spectrum).

Each gust axis follows dg = -g/τ dt + σ sqrt(2/τ) dW, discretised exactly:
g' = a g + σ sqrt(1 - a²) n with a = exp(-dt/τ), n ~ N(0, 1). The gust state is updated at
``update_hz`` (50 Hz by default: gust correlation times are seconds, so a faster update
changes nothing physical) and held in between.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from aerolearn.core.config import check_positive, check_range


@dataclass(frozen=True)
class WindConfig:
    """Mean wind and gusts. The default is calm indoor air with a light draught."""

    mean_speed_mps: float = 0.3
    direction_rad: float = 0.0  # where the wind blows towards (NED yaw)
    random_direction: bool = True  # draw the direction per episode from the seed instead
    gust_std_mps: float = 0.15  # per horizontal axis
    gust_std_vertical_mps: float = 0.05
    gust_tau_s: float = 1.5
    update_hz: float = 50.0

    def __post_init__(self) -> None:
        check_range("mean_speed_mps", self.mean_speed_mps, 0.0, 30.0)
        check_range("gust_std_mps", self.gust_std_mps, 0.0, 10.0)
        check_range("gust_std_vertical_mps", self.gust_std_vertical_mps, 0.0, 10.0)
        check_positive("gust_tau_s", self.gust_tau_s)
        check_range("gust_tau_s", self.gust_tau_s, None, 600.0, "s, a gust correlation time")
        check_positive("update_hz", self.update_hz)
        check_range("direction_rad", self.direction_rad, -6.3, 6.3, "rad, one turn either way")


def mean_wind_ned(cfg: WindConfig, rng: np.random.Generator) -> tuple[float, float, float]:
    """The episode's mean wind vector (horizontal), direction drawn if configured."""
    d = float(rng.uniform(-math.pi, math.pi)) if cfg.random_direction else cfg.direction_rad
    return (cfg.mean_speed_mps * math.cos(d), cfg.mean_speed_mps * math.sin(d), 0.0)


def gust_coeffs(cfg: WindConfig, dt_s: float) -> tuple[float, float, float]:
    """(a, horizontal noise gain, vertical noise gain) of one gust update of length dt."""
    a = math.exp(-dt_s / cfg.gust_tau_s)
    b = math.sqrt(1.0 - a * a)
    return (a, cfg.gust_std_mps * b, cfg.gust_std_vertical_mps * b)


def gust_step(coeffs: tuple[float, float, float], g: tuple[Any, Any, Any],
              n: Sequence[Any] | Any) -> tuple[Any, Any, Any]:
    """One exact Gauss–Markov update of the gust vector ``g`` with unit normals ``n``."""
    a, bh, bv = coeffs
    return (a * g[0] + bh * n[0], a * g[1] + bh * n[1], a * g[2] + bv * n[2])


def initial_gust(cfg: WindConfig, n: Sequence[Any] | Any) -> tuple[Any, Any, Any]:
    """A gust drawn from the stationary distribution (so an episode starts mid-gust)."""
    h, v = cfg.gust_std_mps, cfg.gust_std_vertical_mps
    return (h * n[0], h * n[1], v * n[2])
