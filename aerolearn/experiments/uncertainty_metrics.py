"""Scores of an uncertainty signal as a failure predictor: AUROC, rank correlation, cue rates.

Pure numpy functions over already-computed scores, kept apart from the rollouts and the
estimators (:mod:`aerolearn.experiments.uncertainty_report`) so each can be checked on its
own against an independent computation (``tests/.../test_uncertainty_report.py``).

* :func:`auroc` is the Mann–Whitney statistic: the probability that a randomly chosen bad
  episode scores higher than a randomly chosen good one, ties counting one half.
* :func:`spearman` is the Pearson correlation of average ranks (ties share their mean rank).
* :func:`replay_cue` runs the daemon's debounced cue (:func:`aerolearn.cues.levels.step_cue`)
  over one episode's uncertainty and applies the simulated supervisor's takeover rule
  (buzzer, or ≥ ``takeover_leds`` LEDs for ``hold_s``): whether the cue *asks* for help.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from aerolearn.cues.levels import CueDebounce, CueMemory, CueThresholds, step_cue

Arr = NDArray[np.float64]


def average_ranks(values: Sequence[float] | Arr) -> Arr:
    """Ranks 1..n, ties sharing the mean of the ranks they span."""
    v = np.asarray(values, dtype=np.float64)
    order = np.argsort(v, kind="mergesort")
    sv = v[order]
    ranks = np.empty(len(v))
    i = 0
    while i < len(v):
        j = i
        while j + 1 < len(v) and sv[j + 1] == sv[i]:
            j += 1
        ranks[order[i:j + 1]] = 0.5 * (i + j) + 1.0
        i = j + 1
    return ranks


def auroc(scores: Sequence[float] | Arr, bad: Sequence[bool] | NDArray[np.bool_]) -> float:
    """P(score of a bad case > score of a good case) + ½ P(tie); NaN without both classes."""
    s = np.asarray(scores, dtype=np.float64)
    y = np.asarray(bad, dtype=bool)
    n_bad, n_good = int(y.sum()), int((~y).sum())
    if n_bad == 0 or n_good == 0:
        return math.nan
    r = average_ranks(s)
    return float((r[y].sum() - n_bad * (n_bad + 1) / 2.0) / (n_bad * n_good))


def auroc_se(a: float, n_bad: int, n_good: int) -> float:
    """Hanley & McNeil's (1982) standard error of an AUROC ``a`` from n_bad and n_good cases."""
    if math.isnan(a) or n_bad == 0 or n_good == 0:
        return math.nan
    q1, q2 = a / (2.0 - a), 2.0 * a * a / (1.0 + a)
    var = (a * (1 - a) + (n_bad - 1) * (q1 - a * a) + (n_good - 1) * (q2 - a * a))
    return math.sqrt(max(var, 0.0) / (n_bad * n_good))


def roc_points(scores: Sequence[float] | Arr,
               bad: Sequence[bool] | NDArray[np.bool_]) -> tuple[Arr, Arr]:
    """(false-positive rate, true-positive rate) as the threshold falls through the scores."""
    s = np.asarray(scores, dtype=np.float64)
    y = np.asarray(bad, dtype=bool)
    thresholds = np.unique(s)[::-1]
    n_bad, n_good = max(1, int(y.sum())), max(1, int((~y).sum()))
    tpr = [0.0] + [float((y & (s >= t)).sum()) / n_bad for t in thresholds]
    fpr = [0.0] + [float((~y & (s >= t)).sum()) / n_good for t in thresholds]
    return np.array(fpr), np.array(tpr)


def spearman(a: Sequence[float] | Arr, b: Sequence[float] | Arr) -> float:
    """Spearman's ρ (Pearson of average ranks); NaN when either side is constant or n < 3."""
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if len(x) != len(y):
        raise ValueError(f"lengths differ: {len(x)} vs {len(y)}")
    if len(x) < 3:
        return math.nan
    rx, ry = average_ranks(x) - (len(x) + 1) / 2.0, average_ranks(y) - (len(y) + 1) / 2.0
    den = math.sqrt(float(rx @ rx) * float(ry @ ry))
    return float(rx @ ry) / den if den > 0 else math.nan


def within_spearman(a: Arr, b: Arr, groups: NDArray[np.int64], min_n: int = 10) -> float:
    """Mean of the per-group Spearman ρ (groups with ≥ ``min_n`` rows and a defined ρ)."""
    rhos = []
    for g in np.unique(groups):
        m = groups == g
        if m.sum() >= min_n:
            rho = spearman(a[m], b[m])
            if math.isfinite(rho):
                rhos.append(rho)
    return float(np.mean(rhos)) if rhos else math.nan


@dataclass(frozen=True, slots=True)
class CueReplay:
    """One episode's cue: whether (and when) it asked, and which ticks it was "on"."""

    asked: bool
    first_ask_s: float
    on: NDArray[np.bool_]  # buzzer or ≥ takeover_leds LEDs at that tick


def replay_cue(t_s: Arr, u: Arr, thresholds: CueThresholds, debounce: CueDebounce, *,
               takeover_leds: int = 3, hold_s: float = 1.0, ignore_before_s: float = 0.0,
               ) -> CueReplay:
    """The debounced cue over one episode and the supervisor's rule on it.

    Ticks before ``ignore_before_s`` (from the episode's first tick) neither ask nor count
    as "on" (suppressing the start transient); the cue state still evolves through them.
    """
    mem = CueMemory()
    on = np.zeros(len(u), dtype=bool)
    leds_since, first = math.inf, math.nan
    t0 = float(t_s[0]) if len(t_s) else 0.0
    for i, (t, ui) in enumerate(zip(t_s, u, strict=True)):
        mem, cue = step_cue(mem, float(ui), thresholds, float(t), debounce)
        if t - t0 < ignore_before_s:
            continue
        lit = takeover_leds > 0 and cue.leds >= takeover_leds
        leds_since = min(leds_since, float(t)) if lit else math.inf
        on[i] = cue.buzzer or lit
        if math.isnan(first) and (cue.buzzer or cue.alert or t - leds_since >= hold_s):
            first = float(t) - t0
    return CueReplay(not math.isnan(first), first, on)


@dataclass(frozen=True, slots=True)
class CueRates:
    """False alarms (asks on good episodes), misses (silence on bad ones), tick coverage."""

    false_alarm: float
    miss: float
    on_share: float  # of all scored ticks
    large_error_covered: float  # share of large-error ticks with the cue on


def cue_rates(asked: NDArray[np.bool_], bad: NDArray[np.bool_], on: NDArray[np.bool_],
              large_error: NDArray[np.bool_]) -> CueRates:
    """Rates over episodes (``asked``, ``bad``) and ticks (``on``, ``large_error``)."""
    def share(num: NDArray[np.bool_], den: NDArray[np.bool_]) -> float:
        return float((num & den).sum() / den.sum()) if den.sum() else math.nan

    return CueRates(share(asked, ~bad), share(~asked, bad), float(on.mean()) if len(on) else
                    math.nan, share(on, large_error))
