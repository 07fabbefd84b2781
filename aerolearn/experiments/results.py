"""The experiment's tables: per-episode rows → per-seed and aggregated statistics.

Statistics follow the paper's Table 1: μ and σ of the landing position x, y and of the
radial error r, in cm, over the episodes that touched down (on or off the pad). Added:
landing success (touchdown on the pad) over all attempts, touchdown speed, time to land,
mean MC-dropout uncertainty per episode (policy ticks only) and its reduction factor
Rollout → R.A.I., and the number and duration of interventions. Across seeds we give the
mean and standard deviation of the per-seed values ("spread").
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

PAPER = {  # Ganesh et al., Table 1: (μx, μy, μr), (σx, σy, σr) in cm
    "PID": ((-6.73, 2.57, 17.99), (15.35, 11.39, 6.27)),
    "MRAC": ((-9.03, 0.73, 11.74), (10.85, 5.34, 8.92)),
    "LQR": ((-6.23, -10.08, 15.08), (5.91, 12.00, 8.64)),
    "Demo": ((-7.61, -5.34, 12.73), (5.53, 8.48, 4.30)),
    "Rollout": ((1.85, 23.83, 26.82), (3.51, 18.56, 13.35)),
    "R.A.I.": ((-6.82, -3.02, 5.26), (6.28, 8.83, 1.10)),
}
STATIC_ORDER = ("PID", "MRAC", "LQR", "Demo", "Rollout", "R.A.I.")
MOVING_ORDER = ("PID", "MRAC", "LQR", "Policy (stationary)", "Policy (adapted)")


@dataclass(frozen=True)
class EpisodeRow:
    """One flown episode, as written to ``episodes.csv``."""

    seed: int
    phase: str
    condition: str
    pad: str  # static | moving
    episode_index: int
    controller: str
    start_north_m: float
    start_east_m: float
    start_alt_m: float
    landed: bool
    on_pad: bool
    x_cm: float
    y_cm: float
    r_cm: float
    touchdown_mps: float
    duration_s: float
    reason: str
    mean_uncertainty: float
    interventions: int
    intervention_s: float
    policy_version: int


def read_rows(path: Path) -> list[EpisodeRow]:
    """Parse an ``episodes.csv`` back into rows."""
    types = {f.name: f.type for f in fields(EpisodeRow)}
    rows = []
    with path.open(newline="") as fh:
        for raw in csv.DictReader(fh):
            kw: dict[str, Any] = {}
            for k, v in raw.items():
                t = types[k]
                kw[k] = (
                    (v == "True")
                    if t == "bool"
                    else int(v)
                    if t == "int"
                    else (float(v) if t == "float" else v)
                )
            rows.append(EpisodeRow(**kw))
    return rows


def mean(v: Sequence[float]) -> float:
    v = [a for a in v if not math.isnan(a)]
    return sum(v) / len(v) if v else math.nan


def std(v: Sequence[float]) -> float:
    v = [a for a in v if not math.isnan(a)]
    if len(v) < 2:
        return math.nan if not v else 0.0
    m = mean(v)
    return math.sqrt(sum((a - m) ** 2 for a in v) / (len(v) - 1))


@dataclass(frozen=True)
class ConditionStats:
    """One condition (e.g. "Rollout") over some episodes."""

    condition: str
    pad: str
    attempts: int
    on_pad: int
    mu: tuple[float, float, float]  # x, y, r (cm), touched-down episodes
    sigma: tuple[float, float, float]
    touchdown_mps: float
    time_to_land_s: float
    mean_uncertainty: float
    interventions: int
    intervention_s: float


def condition_stats(rows: Iterable[EpisodeRow], condition: str, pad: str) -> ConditionStats:
    sel = [r for r in rows if r.condition == condition and r.pad == pad]
    down = [r for r in sel if r.landed]
    cols = ([r.x_cm for r in down], [r.y_cm for r in down], [r.r_cm for r in down])
    return ConditionStats(
        condition=condition,
        pad=pad,
        attempts=len(sel),
        on_pad=sum(r.on_pad for r in sel),
        mu=tuple(mean(c) for c in cols),  # type: ignore[arg-type]
        sigma=tuple(std(c) for c in cols),  # type: ignore[arg-type]
        touchdown_mps=mean([r.touchdown_mps for r in down]),
        time_to_land_s=mean([r.duration_s for r in down]),
        mean_uncertainty=mean([r.mean_uncertainty for r in sel]),
        interventions=sum(r.interventions for r in sel),
        intervention_s=sum(r.intervention_s for r in sel),
    )


def seed_rows(out: Path, seeds: int) -> dict[int, list[EpisodeRow]]:
    found = {}
    for s in range(seeds):
        p = out / f"seed_{s:03d}" / "episodes.csv"
        if p.exists():
            found[s] = read_rows(p)
    return found


def reduction_factor(rows: Sequence[EpisodeRow]) -> float:
    """Mean uncertainty on the Rollout episodes / on the R.A.I. episodes."""
    before = condition_stats(rows, "Rollout", "static").mean_uncertainty
    after = condition_stats(rows, "R.A.I.", "static").mean_uncertainty
    return before / after if after > 0 else math.nan


def _f(v: float, nd: int = 2) -> str:
    return "—" if math.isnan(v) else f"{v:.{nd}f}"


def static_table(per_seed: dict[int, list[EpisodeRow]]) -> list[str]:
    pooled = [r for rows in per_seed.values() for r in rows]
    lines = [
        "| condition | μx | μy | μr | σx | σy | σr | μr across seeds (mean ± sd) | "
        "on pad | v_td m/s | t land s | uncertainty | paper μx μy μr | paper σx σy σr |",
        "|---|" + "---|" * 13,
    ]
    for c in STATIC_ORDER:
        st = condition_stats(pooled, c, "static")
        per = [condition_stats(rows, c, "static").mu[2] for rows in per_seed.values()]
        pm, ps = PAPER[c]
        lines.append(
            f"| {c} | {_f(st.mu[0])} | {_f(st.mu[1])} | {_f(st.mu[2])} | {_f(st.sigma[0])} | "
            f"{_f(st.sigma[1])} | {_f(st.sigma[2])} | {_f(mean(per))} ± {_f(std(per))} | "
            f"{st.on_pad}/{st.attempts} | {_f(st.touchdown_mps)} | {_f(st.time_to_land_s, 1)} | "
            f"{_f(st.mean_uncertainty, 5)} | {pm[0]} {pm[1]} {pm[2]} | {ps[0]} {ps[1]} {ps[2]} |"
        )
    return lines


def moving_table(per_seed: dict[int, list[EpisodeRow]]) -> list[str]:
    pooled = [r for rows in per_seed.values() for r in rows]
    lines = [
        "| condition (moving pad) | on pad | seeds with ≥ half on pad | μr cm | σr cm | "
        "uncertainty |",
        "|---|---|---|---|---|---|",
    ]
    for c in MOVING_ORDER:
        st = condition_stats(pooled, c, "moving")
        good = sum(
            1
            for rows in per_seed.values()
            if (s := condition_stats(rows, c, "moving")).attempts and s.on_pad * 2 >= s.attempts
        )
        lines.append(
            f"| {c} | {st.on_pad}/{st.attempts} | {good}/{len(per_seed)} | "
            f"{_f(st.mu[2])} | {_f(st.sigma[2])} | {_f(st.mean_uncertainty, 5)} |"
        )
    return lines


def per_seed_table(per_seed: dict[int, list[EpisodeRow]]) -> list[str]:
    lines = [
        "| seed | Rollout μr | R.A.I. μr | R.A.I. < Rollout | uncertainty Rollout → R.A.I. "
        "(factor) | interventions (static) | adapted policy on moving pad |",
        "|---|---|---|---|---|---|---|",
    ]
    for s, rows in sorted(per_seed.items()):
        ro, rai = (condition_stats(rows, c, "static") for c in ("Rollout", "R.A.I."))
        inter = condition_stats(rows, "Interventions", "static")
        adapted = condition_stats(rows, "Policy (adapted)", "moving")
        lines.append(
            f"| {s} | {_f(ro.mu[2])} | {_f(rai.mu[2])} | "
            f"{'yes' if rai.mu[2] < ro.mu[2] else 'no'} | "
            f"{_f(ro.mean_uncertainty, 5)} → {_f(rai.mean_uncertainty, 5)} "
            f"({_f(reduction_factor(rows))}×) | "
            f"{inter.interventions} ({inter.intervention_s:.1f} s) | "
            f"{adapted.on_pad}/{adapted.attempts} |"
        )
    return lines


def write_results(out: Path, seeds: int) -> None:
    """``results.csv`` (one row per seed × condition, plus 'all') and ``results.md``."""
    per_seed = seed_rows(out, seeds)
    if not per_seed:
        raise FileNotFoundError(f"no finished seed under {out}")
    with (out / "results.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            [
                "seed",
                "pad",
                "condition",
                "attempts",
                "on_pad",
                "mu_x_cm",
                "mu_y_cm",
                "mu_r_cm",
                "sigma_x_cm",
                "sigma_y_cm",
                "sigma_r_cm",
                "touchdown_mps",
                "time_to_land_s",
                "mean_uncertainty",
                "interventions",
                "intervention_s",
                "paper_mu_r_cm",
                "paper_sigma_r_cm",
            ]
        )
        groups = [
            *((str(s), rows) for s, rows in sorted(per_seed.items())),
            ("all", [r for rows in per_seed.values() for r in rows]),
        ]
        for label, rows in groups:
            for pad, order in (
                ("static", (*STATIC_ORDER, "Interventions")),
                ("moving", (*MOVING_ORDER, "Interventions")),
            ):
                for c in order:
                    st = condition_stats(rows, c, pad)
                    paper = PAPER.get(c) if pad == "static" else None
                    w.writerow(
                        [
                            label,
                            pad,
                            c,
                            st.attempts,
                            st.on_pad,
                            *st.mu,
                            *st.sigma,
                            st.touchdown_mps,
                            st.time_to_land_s,
                            st.mean_uncertainty,
                            st.interventions,
                            st.intervention_s,
                            paper[0][2] if paper else "",
                            paper[1][2] if paper else "",
                        ]
                    )
    factors = [reduction_factor(rows) for rows in per_seed.values()]
    md = [
        f"# Paper reproduction in SITL — {len(per_seed)} seed(s)",
        "",
        "Landing position of the vehicle relative to the pad centre (cm), over episodes "
        "that touched down; 'on pad' counts touchdowns on the pad over all attempts.",
        "",
        "## Static pad",
        "",
        *static_table(per_seed),
        "",
        f"Uncertainty reduction Rollout → R.A.I. per seed: "
        f"{', '.join(_f(f) for f in factors)}× (mean {_f(mean(factors))}×; paper ≈ 5×).",
        "",
        "## Moving pad (0.25 m/s)",
        "",
        *moving_table(per_seed),
        "",
        "## Per seed",
        "",
        *per_seed_table(per_seed),
        "",
    ]
    (out / "results.md").write_text("\n".join(md))
