"""Seeded episode start poses around the pad (docs/design.md §9).

The paper flies its demonstrations, rollouts and interventions from distinct take-off
spots around the pad. :func:`ring_starts` draws starts uniformly from an annulus around
the pad; :func:`paper_starts` gives the paper's three disjoint sets (10 demonstrations,
6 rollouts, 4 interventions) interleaved around one ring so that every set is spread
all the way round the pad rather than clustered on one side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aerolearn.core.config import check_positive, check_range
from aerolearn.core.errors import ConfigError
from aerolearn.core.types import StartPose


@dataclass(frozen=True, slots=True)
class StartSets:
    """The paper's disjoint start sets: demonstrations, other rollouts, interventions."""

    demos: tuple[StartPose, ...]
    rollouts: tuple[StartPose, ...]
    interventions: tuple[StartPose, ...]

    def all(self) -> tuple[StartPose, ...]:
        return self.demos + self.rollouts + self.interventions


def _check_ring(r_min_m: float, r_max_m: float, alt_min_m: float, alt_max_m: float) -> None:
    check_range("r_min_m", r_min_m, 0.0, None)
    check_range("r_max_m", r_max_m, r_min_m, None)
    check_positive("alt_min_m", alt_min_m)
    check_range("alt_max_m", alt_max_m, alt_min_m, None)


def _pose(angle_rad: float, radius_m: float, alt_m: float, yaw_rad: float,
          pad_ne_m: tuple[float, float]) -> StartPose:
    return StartPose(
        north_m=float(pad_ne_m[0] + radius_m * math.cos(angle_rad)),
        east_m=float(pad_ne_m[1] + radius_m * math.sin(angle_rad)),
        altitude_m=float(alt_m),
        yaw_rad=float(yaw_rad),
    )


def ring_starts(
    seed: int,
    n: int,
    r_min_m: float = 1.5,
    r_max_m: float = 3.0,
    alt_min_m: float = 1.0,
    alt_max_m: float = 2.5,
    pad_ne_m: tuple[float, float] = (0.0, 0.0),
) -> list[StartPose]:
    """``n`` starts uniform in bearing, radius, altitude and yaw ([-π, π)), seeded."""
    if n < 0:
        raise ConfigError("n", f"got {n!r}; must be >= 0", value=n)
    _check_ring(r_min_m, r_max_m, alt_min_m, alt_max_m)
    rng = np.random.default_rng(seed)
    bearing = rng.uniform(-math.pi, math.pi, n)
    radius = rng.uniform(r_min_m, r_max_m, n)
    alt = rng.uniform(alt_min_m, alt_max_m, n)
    yaw = rng.uniform(-math.pi, math.pi, n)
    return [_pose(bearing[i], radius[i], alt[i], yaw[i], pad_ne_m) for i in range(n)]


def paper_starts(
    seed: int = 0,
    r_min_m: float = 1.5,
    r_max_m: float = 3.0,
    alt_min_m: float = 1.0,
    alt_max_m: float = 2.5,
    pad_ne_m: tuple[float, float] = (0.0, 0.0),
    n_demos: int = 10,
    n_rollouts: int = 6,
    n_interventions: int = 4,
) -> StartSets:
    """Disjoint demonstration / rollout / intervention starts spread around the pad.

    The ``n`` bearings are evenly spaced (with a seeded jitter of ±30 % of the spacing, and a
    seeded rotation of the whole ring), so all starts are distinct. Demonstrations take every
    other bearing; the rollout and intervention sets share the remaining bearings, the
    rollouts picked evenly among them. Radius, altitude and yaw are seeded draws.
    """
    for key, value in (("n_demos", n_demos), ("n_rollouts", n_rollouts),
                       ("n_interventions", n_interventions)):
        if value < 0:
            raise ConfigError(key, f"got {value!r}; must be >= 0", value=value)
    _check_ring(r_min_m, r_max_m, alt_min_m, alt_max_m)
    n_other = n_rollouts + n_interventions
    n = n_demos + n_other
    rng = np.random.default_rng(seed)
    spacing = 2.0 * math.pi / max(n, 1)
    bearing = rng.uniform(-math.pi, math.pi) + spacing * (
        np.arange(n) + rng.uniform(-0.3, 0.3, n))
    radius = rng.uniform(r_min_m, r_max_m, n)
    alt = rng.uniform(alt_min_m, alt_max_m, n)
    yaw = rng.uniform(-math.pi, math.pi, n)
    poses = [_pose(bearing[i], radius[i], alt[i], yaw[i], pad_ne_m) for i in range(n)]
    demo_idx, other_idx = _interleave(n_demos, n_other)
    pick = {other_idx[round(k * n_other / n_rollouts)] for k in range(n_rollouts)} \
        if n_rollouts else set()
    return StartSets(
        demos=tuple(poses[i] for i in demo_idx),
        rollouts=tuple(poses[i] for i in other_idx if i in pick),
        interventions=tuple(poses[i] for i in other_idx if i not in pick),
    )


def _interleave(n_a: int, n_b: int) -> tuple[list[int], list[int]]:
    """Split indices 0..n_a+n_b-1 into two evenly interleaved groups of sizes n_a, n_b."""
    n = n_a + n_b
    a = sorted({math.floor(k * n / n_a) for k in range(n_a)}) if n_a else []
    b = [i for i in range(n) if i not in set(a)]
    return a, b
