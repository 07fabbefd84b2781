"""What the experiment's figures are drawn from: finished seeds, episode tracks, derived points.

Kept apart from :mod:`aerolearn.experiments.plots` (the matplotlib figures) so that the
numbers behind every figure load and compute without matplotlib, and tests check them
directly. Reads ``DIR/seed_XXX`` folders with ``done.json`` (``episodes.csv`` rows and the Parquet
episodes under ``dataset/``); track positions are truth NED (north, east) in metres.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aerolearn.core.errors import JournalError
from aerolearn.core.types import Source
from aerolearn.data.dataset import episode_files, read_episode
from aerolearn.experiments import results as res

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SeedRun:
    """One finished seed: its folder and its episode rows."""

    seed: int
    root: Path
    rows: tuple[res.EpisodeRow, ...]


@dataclass(frozen=True)
class Track:
    """One episode's path per tick: truth positions (m, NED north/east) and uncertainty."""

    episode_index: int
    condition: str
    vehicle_ne_m: np.ndarray  # (n, 2) world frame
    pad_ne_m: np.ndarray  # (n, 2) pad centre, world frame
    uncertainty: np.ndarray  # (n,) (m/s)², NaN where the policy did not run
    human: np.ndarray  # (n,) bool: flown by the human (source HUMAN)
    landed: bool
    on_pad: bool

    @property
    def rel_ne_m(self) -> np.ndarray:
        """Vehicle relative to the pad centre."""
        rel: np.ndarray = self.vehicle_ne_m - self.pad_ne_m
        return rel

    @property
    def coloured(self) -> np.ndarray:
        """Ticks drawn in the uncertainty colour: not human-flown, finite uncertainty."""
        mask: np.ndarray = ~self.human & np.isfinite(self.uncertainty)
        return mask


def finished_seeds(out: Path) -> list[SeedRun]:
    """Every seed under ``out`` with ``done.json`` and a readable ``episodes.csv``, by seed."""
    runs = []
    for p in Path(out).glob("seed_*"):
        m = re.fullmatch(r"seed_(\d+)", p.name)
        if not (m and (p / "done.json").exists() and (p / "episodes.csv").exists()):
            continue
        try:
            rows = res.read_rows(p / "episodes.csv")
        except (KeyError, ValueError, TypeError) as exc:
            log.warning("%s: unreadable episodes.csv (%s); seed skipped", p, exc)
            continue
        runs.append(SeedRun(int(m.group(1)), p, tuple(rows)))
    return sorted(runs, key=lambda r: r.seed)


def load_tracks(run: SeedRun, condition: str, pad: str) -> list[Track]:
    """The stored episodes of ``condition`` on the ``pad`` kind, in flying order."""
    files = episode_files(run.root / "dataset")
    tracks = []
    for r in sorted(run.rows, key=lambda r: r.episode_index):
        if r.condition != condition or r.pad != pad or r.episode_index not in files:
            continue
        try:
            c = read_episode(files[r.episode_index])
        except JournalError as exc:
            log.warning("%s; episode skipped", exc)
            continue
        veh, padp = c.truth_vehicle_pos_ned_m[:, :2], c.truth_pad_pos_ned_m[:, :2]
        ok = np.isfinite(veh).all(axis=1) & np.isfinite(padp).all(axis=1)
        if ok.sum() >= 2:
            tracks.append(Track(r.episode_index, condition, veh[ok].astype(float),
                                padp[ok].astype(float), c.uncertainty[ok].astype(float),
                                c.source[ok] == Source.HUMAN, r.landed, r.on_pad))
    return tracks


def colour_limits(tracks: Iterable[Track]) -> tuple[float, float] | None:
    """(min, max) uncertainty over the coloured ticks of ``tracks``; None if there are none."""
    vals = [t.uncertainty[t.coloured] for t in tracks]
    v = np.concatenate(vals) if vals else np.empty(0)
    return (float(v.min()), float(v.max())) if v.size else None


def tick_paths(xy: np.ndarray) -> np.ndarray:
    """Per tick a polyline mid(i-1, i) → p_i → mid(i, i+1): each tick drawn in its own colour."""
    mid = 0.5 * (xy[1:] + xy[:-1])
    return np.stack([np.vstack([xy[:1], mid]), xy, np.vstack([mid, xy[-1:]])], axis=1)


def seed_error_points(runs: Sequence[SeedRun]) -> dict[str, dict[int, float]]:
    """Condition → seed → μr (cm) on the static pad, for the seeds where it touched down."""
    per = {c: {run.seed: res.condition_stats(run.rows, c, "static").mu[2] for run in runs}
           for c in res.STATIC_ORDER}
    return {c: {s: v for s, v in d.items() if not math.isnan(v)} for c, d in per.items()}


def uncertainty_positions(runs: Sequence[SeedRun]) -> dict[int, tuple[int, str]]:
    """Episode index → (x position, phase) for every episode with a policy uncertainty."""
    phase = {r.episode_index: r.phase for run in runs for r in run.rows
             if not math.isnan(r.mean_uncertainty)}
    return {ep: (k, phase[ep]) for k, ep in enumerate(sorted(phase))}
