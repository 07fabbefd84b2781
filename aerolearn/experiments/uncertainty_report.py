"""``aerolearn experiment uncertainty``: does the uncertainty predict failure, and do the cues?

Flies the session's demo-trained (v1) and R.A.I. (newest) policies from N seeded starts,
scores the visited states with every predictor of :mod:`aerolearn.experiments.uncertainty_data`
and writes ``report.md``, ``metrics.csv``, ``episodes.csv`` and ``roc.png`` into ``--out``:

* AUROC of the per-episode max and mean score for *bad* = not landed, off the pad or
  r > 15 cm (:func:`~aerolearn.experiments.uncertainty_metrics.auroc`);
* Spearman ρ between the per-tick score and the per-tick action error against the simulated
  demonstrator, pooled over all scored ticks and averaged within episodes;
* the cue's false-alarm rate (asks on a good episode) and miss rate (silent on a bad one) at
  the thresholds calibrated on the demonstrations — the rollouts are unsupervised, so each is
  the counterfactual "what if nobody had taken over" of the same start — with the start
  transient counted and suppressed (the first ``ignore_before_s``), the share of ticks the
  cue is on and the share of large-error ticks (top decile of the action error) it covers.
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from aerolearn.core.types import StartPose
from aerolearn.cues.levels import CueThresholds, calibrate
from aerolearn.daemon.settings import AppConfig
from aerolearn.experiments.uncertainty_data import (
    Rollouts,
    Scorer,
    Session,
    distance_scorer,
    ensemble_scorer,
    fly_scored,
    load_session,
    mc_scorer,
    speed_scorer,
    train_ensemble,
    training_rows,
)
from aerolearn.experiments.uncertainty_metrics import (
    auroc,
    auroc_se,
    cue_rates,
    replay_cue,
    roc_points,
    spearman,
    within_spearman,
)
from aerolearn.learning.checkpoint import Checkpoint

PREDICTORS = ("mc_bank", "mc_fresh", "ensemble", "distance", "speed")


@dataclass(frozen=True)
class ReportConfig:
    """How much to fly and sample (the CLI's options)."""

    n: int = 300  # starts per policy
    seed: int = 1  # seed of the starts (the session's own use seed 0's paper_starts)
    every: int = 5  # score every k-th tick (10 Hz at 50 Hz)
    samples: int = 1000  # MC-dropout passes T
    members: int = 5  # ensemble size
    ensemble_epochs: int = 0  # 0: the session's epochs per version
    ignore_before_s: float = 2.0  # start transient suppressed in the second cue rates
    large_error_quantile: float = 0.9
    max_episode_s: float = 0.0  # 0: the config's [link.sim] max_episode_s
    cal_n: int = 100  # held-out autonomous calibration flights per policy (0: none)

    def __post_init__(self) -> None:
        from aerolearn.core.config import check_range

        check_range("--n", self.n, 2, 1_000_000)
        check_range("--every", self.every, 1, 1000)
        check_range("--samples", self.samples, 2, 100_000)
        check_range("--members", self.members, 2, 100)
        check_range("--ensemble-epochs", self.ensemble_epochs, 0, 100_000)
        check_range("--cal-n", self.cal_n, 0, 1_000_000)


@dataclass
class Scored:
    """One predictor's scores on one policy's rollouts."""

    policy: str
    predictor: str
    rollouts: Rollouts
    u: np.ndarray  # per scored tick
    thresholds: CueThresholds  # from v1 on the demonstration states
    heldout: CueThresholds | None = None  # from this policy's held-out autonomous flights

    def per_episode(self, fn: str) -> np.ndarray:
        """Per-episode max, mean or first (the start alone) of the scores."""
        n = len(self.rollouts.bad)
        out = np.full(n, np.nan)
        for e in range(n):
            u = self.u[self.rollouts.episode == e]
            if len(u):
                out[e] = u.max() if fn == "max" else u.mean() if fn == "mean" else u[0]
        return out


def _predictors(session: Session, ck: Checkpoint, cfg: AppConfig, rc: ReportConfig,
                cache: dict[int, Scorer]) -> dict[str, Scorer]:
    if ck.version not in cache:
        cache[ck.version] = ensemble_scorer(train_ensemble(
            session, ck, cfg, members=rc.members, seed=cfg.trainer.seed + 1,
            epochs=rc.ensemble_epochs or None))
    n = training_rows(session, ck)
    return {
        "mc_bank": mc_scorer(ck.model, rc.samples, "bank", cfg.policy.seed + ck.version),
        "mc_fresh": mc_scorer(ck.model, rc.samples, "fresh", cfg.policy.seed + ck.version),
        "ensemble": cache[ck.version],
        "distance": distance_scorer(session.human_x[:n], ck.model),
        "speed": speed_scorer(ck.model),
    }


def _thresholds(session: Session, v1: Checkpoint, cfg: AppConfig, rc: ReportConfig,
                cache: dict[int, Scorer]) -> dict[str, CueThresholds]:
    """Each predictor's thresholds from v1 on the demonstration states (daemon's recipe)."""
    step = max(1, len(session.demo_x) // 1500)
    x, ep = session.demo_x[::step], session.demo_episode[::step]
    preds = _predictors(session, v1, cfg, rc, cache)
    preds["distance"] = distance_scorer(session.demo_x, v1.model, session.demo_episode)
    lv = cfg.cue_levels
    return {k: calibrate(p(x, ep), lv.calibrate_quantiles, lv.calibrate_buzzer_quantile)
            for k, p in preds.items()}


def roles(session: Session) -> list[tuple[str, Checkpoint]]:
    """The policies the report flies: v1 and, if there is a later one, the newest."""
    v1, newest = session.versions[0], session.versions[-1]
    out = [(f"demo v{v1.version}", v1)]
    if newest.version != v1.version:
        out.append((f"R.A.I. v{newest.version}", newest))
    return out


@dataclass(frozen=True)
class RoleScores:
    """One role's scores, the cue thresholds not yet applied (plain data: it pickles)."""

    policy: str
    rollouts: Rollouts
    u: dict[str, np.ndarray]  # predictor -> per scored tick
    heldout: dict[str, CueThresholds | None]
    thresholds: dict[str, CueThresholds] | None  # v1's role: every predictor's; else None


def score_role(session: Session, index: int, cfg: AppConfig, rc: ReportConfig,
               cache: dict[int, Scorer], log: bool = True,
               t0: float | None = None) -> RoleScores:
    """Fly role ``index`` of :func:`roles` and score it with every predictor; v1's role
    also calibrates the cue thresholds (v1's ensemble is trained once, into ``cache``)."""
    from sitl.sim import SimConfig
    from sitl.world.starts import ring_starts

    t0 = time.perf_counter() if t0 is None else t0
    name, ck = roles(session)[index]
    thresholds = _thresholds(session, ck, cfg, rc, cache) if index == 0 else None
    sim = getattr(cfg.link, "sim", None) or SimConfig()
    if rc.max_episode_s > 0:
        sim = replace(sim, max_episode_s=rc.max_episode_s)

    def fly(st: list[StartPose]) -> Rollouts:
        return fly_scored(ck.model, ck, sim, st, seed=rc.seed, envelope=cfg.envelope,
                          pilot=cfg.pilot, tick_hz=cfg.run.tick_hz, every=rc.every)

    ro = fly(ring_starts(rc.seed, rc.n))
    cal = fly(ring_starts(rc.seed + 1000, rc.cal_n)) if rc.cal_n >= 2 else None
    if log:
        print(f"  {name}: {len(ro.bad)} episodes, {int(ro.bad.sum())} bad, "
              f"{len(ro.x)} scored ticks ({time.perf_counter() - t0:.0f} s)", flush=True)
    u: dict[str, np.ndarray] = {}
    heldout: dict[str, CueThresholds | None] = {}
    for pname, scorer in _predictors(session, ck, cfg, rc, cache).items():
        heldout[pname] = None if cal is None else _heldout(scorer, cal, cfg, rc.ignore_before_s)
        u[pname] = scorer(ro.x, ro.episode)
    if log:
        print(f"  {name}: scored ({time.perf_counter() - t0:.0f} s)", flush=True)
    return RoleScores(name, ro, u, heldout, thresholds)


def assemble(parts: list[RoleScores]) -> list[Scored]:
    """Every (policy, predictor) pair in role order, at v1's cue thresholds."""
    (thresholds,) = [p.thresholds for p in parts if p.thresholds is not None]
    return [Scored(p.policy, k, p.rollouts, p.u[k], thresholds[k], p.heldout[k])
            for p in parts for k in p.u]


def run_report(data_dir: Path, cfg: AppConfig, rc: ReportConfig,
               log: bool = True) -> list[Scored]:
    """Fly, score and return every (policy, predictor) pair (see the module docstring)."""
    session = load_session(data_dir, cfg)
    cache: dict[int, Scorer] = {}
    t0 = time.perf_counter()
    return assemble([score_role(session, i, cfg, rc, cache, log, t0)
                     for i in range(len(roles(session)))])


def _heldout(scorer: Scorer, cal: Rollouts, cfg: AppConfig, skip_s: float) -> CueThresholds:
    """Thresholds at the same quantiles of the scores on held-out autonomous flights,
    past the start transient (every episode of the batched fleet starts at t = 0)."""
    u = scorer(cal.x, cal.episode)[cal.t_s >= skip_s]
    lv = cfg.cue_levels
    return calibrate(u, lv.calibrate_quantiles, lv.calibrate_buzzer_quantile)


def metrics_row(s: Scored, cfg: AppConfig, rc: ReportConfig) -> dict[str, float | str | int]:
    """Every figure of one (policy, predictor) pair."""
    ro, err = s.rollouts, s.rollouts.action_error
    large = err > np.quantile(err, rc.large_error_quantile)
    row: dict[str, float | str | int] = {
        "policy": s.policy, "predictor": s.predictor, "episodes": len(ro.bad),
        "bad": int(ro.bad.sum()), "auroc_max": auroc(s.per_episode("max"), ro.bad),
        "auroc_mean": auroc(s.per_episode("mean"), ro.bad),
        "auroc_first": auroc(s.per_episode("first"), ro.bad),
        "auroc_se": max(auroc_se(float(a), int(ro.bad.sum()), int((~ro.bad).sum())) for a in (
            auroc(s.per_episode("max"), ro.bad), auroc(s.per_episode("mean"), ro.bad))),
        "spearman_tick": spearman(s.u, err),
        "spearman_within": within_spearman(s.u, err, ro.episode)}
    cases = [("", 0.0, s.thresholds), ("_late", rc.ignore_before_s, s.thresholds)]
    if s.heldout is not None:
        cases.append(("_heldout", rc.ignore_before_s, s.heldout))
    for tag, skip, th in cases:
        asked, on = _cue(s, cfg, skip, th)
        rates = cue_rates(asked, ro.bad, on, large)
        row |= {f"false_alarm{tag}": rates.false_alarm, f"miss{tag}": rates.miss,
                f"cue_on{tag}": rates.on_share, f"large_err_covered{tag}":
                rates.large_error_covered}
    return row


def _cue(s: Scored, cfg: AppConfig, skip_s: float, th: CueThresholds,
         ) -> tuple[np.ndarray, np.ndarray]:
    ro = s.rollouts
    asked = np.zeros(len(ro.bad), dtype=bool)
    on = np.zeros(len(s.u), dtype=bool)
    for e in range(len(ro.bad)):
        m = ro.episode == e
        if not m.any():
            continue
        rep = replay_cue(ro.t_s[m], s.u[m], th, cfg.cue_levels.debounce,
                         takeover_leds=cfg.pilot.takeover_leds,
                         hold_s=cfg.pilot.takeover_leds_hold_s, ignore_before_s=skip_s)
        asked[e], on[m] = rep.asked, rep.on
    return asked, on


def write_report(scored: list[Scored], out: Path, cfg: AppConfig, rc: ReportConfig,
                 source: str) -> list[dict[str, float | str | int]]:
    """report.md, metrics.csv, episodes.csv and roc.png into ``out``; returns the rows."""
    out.mkdir(parents=True, exist_ok=True)
    rows = [metrics_row(s, cfg, rc) for s in scored]
    _csv(out / "metrics.csv", rows)
    _csv(out / "episodes.csv", _episode_rows(scored))
    _figure(scored, out / "roc.png")
    (out / "report.md").write_text(_markdown(rows, rc, source))
    return rows


def _csv(path: Path, rows: list[dict[str, float | str | int]]) -> None:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows({k: f"{v:.6g}" if isinstance(v, float) else v for k, v in r.items()}
                    for r in rows)


def _episode_rows(scored: list[Scored]) -> list[dict[str, float | str | int]]:
    rows: dict[tuple[str, int], dict[str, float | str | int]] = {}
    for s in scored:
        mx, mean = s.per_episode("max"), s.per_episode("mean")
        for e in range(len(s.rollouts.bad)):
            r = rows.setdefault((s.policy, e), {
                "policy": s.policy, "episode": e, "bad": int(s.rollouts.bad[e]),
                "r_cm": float(s.rollouts.r_cm[e]), "ending": s.rollouts.reason[e]})
            r[f"{s.predictor}_max"], r[f"{s.predictor}_mean"] = float(mx[e]), float(mean[e])
    return list(rows.values())


def _figure(scored: list[Scored], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    policies = list(dict.fromkeys(s.policy for s in scored))
    fig, axes = plt.subplots(1, len(policies), figsize=(5.2 * len(policies), 4.6),
                             squeeze=False)
    for ax, pol in zip(axes[0], policies, strict=True):
        for s in (s for s in scored if s.policy == pol):
            score = s.per_episode("mean")
            fpr, tpr = roc_points(score, s.rollouts.bad)
            ax.plot(fpr, tpr, label=f"{s.predictor} ({auroc(score, s.rollouts.bad):.2f})")
        ax.plot([0, 1], [0, 1], color="0.7", lw=0.8, ls="--")
        ax.set(title=f"{pol}: episode-mean score", xlabel="false-positive rate",
               ylabel="true-positive rate (bad episodes)", xlim=(0, 1), ylim=(0, 1.01))
        ax.legend(loc="lower right", fontsize=8, title="AUROC")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fmt(v: float | str | int) -> str:
    if isinstance(v, float):
        return "–" if math.isnan(v) else f"{v:.2f}"
    return str(v)


def _table(rows: list[dict[str, float | str | int]], cols: list[str]) -> list[str]:
    return ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols),
            *("| " + " | ".join(_fmt(r[c]) for c in cols) + " |" for r in rows)]


def _markdown(rows: list[dict[str, float | str | int]], rc: ReportConfig, source: str) -> str:
    score_cols = ["policy", "predictor", "episodes", "bad", "auroc_max", "auroc_mean",
                  "auroc_first", "auroc_se", "spearman_tick", "spearman_within"]
    cue_cols = ["policy", "predictor", "false_alarm", "miss", "false_alarm_late", "miss_late",
                "cue_on_late", "large_err_covered_late", "false_alarm_heldout",
                "miss_heldout", "cue_on_heldout", "large_err_covered_heldout"]
    cue_cols = [c for c in cue_cols if c in rows[0]]
    lines = [
        "# Uncertainty as a failure predictor", "",
        f"Session: `{source}`. {rc.n} seeded ring starts (seed {rc.seed}) per policy, static "
        f"pad, unsupervised, deterministic forward pass; every {rc.every}th tick scored; "
        f"MC dropout T = {rc.samples}; ensemble of {rc.members} members "
        f"({'the session' + chr(39) + 's' if not rc.ensemble_epochs else rc.ensemble_epochs}"
        " epochs per version, other seeds). Bad = not landed, off the pad or r > 15 cm. "
        "Cue: the daemon's debounced levels at thresholds calibrated on v1's scores of the "
        "demonstration states, asking = buzzer or ≥ 3 LEDs for 1 s (the simulated "
        "supervisor's rule); `_late` ignores the "
        f"first {rc.ignore_before_s:g} s; `_heldout` calibrates each policy's thresholds at "
        f"the same quantiles on {rc.cal_n} held-out unsupervised flights of its own (other "
        f"starts, seed {rc.seed + 1000}, past the first {rc.ignore_before_s:g} s) and ignores "
        "the start transient too. `auroc_first` scores only the first tick: what the start "
        "alone tells; `auroc_se` is the larger Hanley–McNeil standard error of the max/mean "
        "AUROC. Large error = top "
        f"{1 - rc.large_error_quantile:.0%} of the per-tick action error.", "",
        *_table(rows, score_cols), "", "Cues (rates over episodes; `cue_on` over ticks):", "",
        *_table(rows, cue_cols)]
    lines += ["", "Best predictor by episode-mean AUROC:"]
    for pol in dict.fromkeys(str(r["policy"]) for r in rows):
        ok = [r for r in rows if r["policy"] == pol and not math.isnan(float(r["auroc_mean"]))]
        if ok:
            best = max(ok, key=lambda r: float(r["auroc_mean"]))
            lines.append(f"- {pol}: **{best['predictor']}** ({float(best['auroc_mean']):.2f})")
    lines += ["", "![ROC curves](roc.png)", ""]
    return "\n".join(lines)
