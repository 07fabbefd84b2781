"""Episode manager for SITL sessions: the paper's protocol as a list of phases.

A *phase* is a group of episodes flown the same way (demonstrations, pure rollouts,
rollouts with cue-driven interventions, baselines), optionally followed by training.
:func:`static_protocol` is Algorithm 1 on a static pad (docs/design.md §9): 10 demonstrations →
30 epochs → rollouts from 6 other starts → interventions from 4 starts, a Policy Update
of ``intervention_epochs`` (30, Algorithm 1's n_max) after each intervention episode with
new human samples → rollouts again.
:func:`moving_protocol` continues on the moving pad: the stationary policy attempts it,
3 intervention episodes, 10 epochs, the adapted policy attempts it.

Resuming: :func:`run_phases` first looks for the plan's episodes in the dataset (each
episode's note names its phase, controller and seed). The leading run of plan steps already
stored, ended normally, is not flown again: their figures are read back from the stored
ticks, a training the stop cut short (the policy version did not advance) is redone, and
the session says so in one line. An episode interrupted by the stop stays in the dataset,
flagged, and its step is flown again.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TextIO

from aerolearn.core.types import EpisodeKind, HoldReason, Source, StartPose
from aerolearn.daemon.episode import TickWhy
from aerolearn.daemon.service import Daemon, EpisodeSpec, EpisodeStats
from aerolearn.daemon.settings import AppConfig
from aerolearn.data.dataset import EpisodeRecord
from aerolearn.data.why import reasons_text
from aerolearn.learning.uncertainty import Estimate
from sitl.world.pad import PadConfig
from sitl.world.starts import StartSets, paper_starts


@dataclass(frozen=True)
class Phase:
    """Episodes flown alike, then (optionally) a training run."""

    name: str
    kind: EpisodeKind
    starts: tuple[StartPose, ...]
    pilot_mode: str  # demonstrate | supervise | off
    controller: str = "policy"  # policy | human | pid | lqr | mrac
    pad: PadConfig | None = None
    train_epochs: int = 0  # after the phase (0 = no training)
    train_each_episode: bool = False  # fine-tune after every episode with new human data
    calibrate_cues: bool = False


@dataclass
class PhaseResult:
    """What one phase gave: per-episode stats and the training reports."""

    phase: Phase
    episodes: list[EpisodeStats] = field(default_factory=list)
    trainings: list[str] = field(default_factory=list)


def static_protocol(cfg: AppConfig, starts: StartSets | None = None) -> list[Phase]:
    """Demonstrations → training → rollouts → interventions (+ fine-tuning) → rollouts."""
    s = cfg.session
    st = starts or paper_starts(seed=s.starts_seed)
    pad = PadConfig(motion="static")
    tr = cfg.trainer
    phases = [
        Phase(
            "demo",
            EpisodeKind.DEMONSTRATION,
            tuple(st.demos[: s.demos]),
            "demonstrate",
            controller="human",
            pad=pad,
            train_epochs=tr.initial_epochs,
            calibrate_cues=True,
        ),
        Phase("rollout", EpisodeKind.AUTONOMOUS, tuple(st.rollouts[: s.rollouts]), "off", pad=pad),
        Phase(
            "intervene",
            EpisodeKind.AUTONOMOUS,
            tuple(st.interventions[: s.intervention_episodes]),
            "supervise",
            pad=pad,
            train_epochs=tr.intervention_epochs,
            train_each_episode=True,
        ),
    ]
    if s.final_rollouts:
        phases.append(
            Phase("rai", EpisodeKind.AUTONOMOUS, tuple(st.rollouts[: s.rollouts]), "off", pad=pad)
        )
    phases += [  # [session] baselines: the classical controllers from the same rollout starts
        Phase(n, EpisodeKind.BASELINE, tuple(st.rollouts[: s.rollouts]), "off", controller=n,
              pad=pad)
        for n in s.baselines
    ]
    return phases


def moving_protocol(cfg: AppConfig, starts: StartSets | None = None) -> list[Phase]:
    """The stationary policy on a moving pad, 3 interventions + 10 epochs, then again."""
    s = cfg.session
    st = starts or paper_starts(seed=s.starts_seed)
    pad = PadConfig(motion="line", speed_mps=s.moving_speed_mps)
    attempts = tuple(st.rollouts[: s.rollouts])
    inter = tuple((st.interventions * 4)[: s.moving_interventions])
    return [
        Phase("moving_before", EpisodeKind.AUTONOMOUS, attempts, "off", pad=pad),
        Phase(
            "moving_intervene",
            EpisodeKind.AUTONOMOUS,
            inter,
            "supervise",
            pad=pad,
            train_epochs=cfg.trainer.finetune_epochs,
        ),
        Phase("moving_after", EpisodeKind.AUTONOMOUS, attempts, "off", pad=pad),
    ]


ProgressFn = Callable[[Phase, int, EpisodeStats], None]
StartFn = Callable[[Phase, int], None]  # (phase, 0-based episode in it), before it is flown


def plan_specs(phases: Sequence[Phase], seed: int) -> list[list[EpisodeSpec]]:
    """Every phase's episodes as specs; episode seeds count up from ``seed * 100_003``."""
    plan: list[list[EpisodeSpec]] = []
    episode_seed = seed * 100_003
    for phase in phases:
        specs = []
        for start in phase.starts:
            episode_seed += 1
            specs.append(EpisodeSpec(kind=phase.kind, start=start, seed=episode_seed,
                                     phase=phase.name, pad=phase.pad,
                                     pilot_mode=phase.pilot_mode, controller=phase.controller))
        plan.append(specs)
    return plan


def completed_prefix(records: dict[int, EpisodeRecord],
                     specs: Sequence[EpisodeSpec]) -> list[EpisodeRecord]:
    """The stored records of the leading plan steps already flown to their end."""
    by_step: dict[tuple[str, str, str], EpisodeRecord] = {}
    for r in sorted(records.values(), key=lambda r: r.episode_index):
        note = dict(kv.split("=", 1) for kv in r.meta.note.split() if "=" in kv)
        if not r.interrupted and r.length:
            key = (note.get("phase", ""), note.get("controller", ""), note.get("seed", ""))
            by_step.setdefault(key, r)
    done = []
    for spec in specs:
        found = by_step.get((spec.phase, spec.controller, str(spec.seed)))
        if found is None:
            break
        done.append(found)
    return done


def stats_from_dataset(d: Daemon, spec: EpisodeSpec, record: EpisodeRecord) -> EpisodeStats:
    """An episode's figures rebuilt from its stored ticks (as the tick path counted them)."""
    st = EpisodeStats(spec=spec, index=record.episode_index,
                      policy_version=record.meta.policy_version, outcome=record.outcome)
    cols = d.recorder.buffer.episode_arrays(record.episode_index)
    nan4 = (math.nan,) * 4
    for src, u, buzz, why, mask, missed in zip(
            cols.source.tolist(), cols.uncertainty.tolist(), cols.cue_buzzer.tolist(),
            cols.hold_reason.tolist(), cols.envelope_clamp_mask.tolist(),
            cols.deadline_missed.tolist(), strict=True):
        est = None if math.isnan(u) else Estimate(nan4, nan4, u, st.policy_version)
        tick = TickWhy(hold_reason=HoldReason(why), envelope_clamp_mask=mask,
                       deadline_missed=bool(missed))
        st.account(Source(src), est, d.dt_s, bool(buzz), tick)
    return st


async def run_phases(
    d: Daemon, phases: Sequence[Phase], *, seed: int, progress: ProgressFn | None = None,
    resume: bool = True, out: TextIO | None = None, on_start: StartFn | None = None,
) -> list[PhaseResult]:
    """Fly every phase in order; train where a phase asks for it.

    With ``resume`` the plan steps already in the dataset are skipped (module docstring),
    and one line to ``out`` (default stdout) says so. ``on_start`` is told each episode
    about to be flown (the status line's phase n/N)."""
    plan = plan_specs(phases, seed)
    flat = [s for p in plan for s in p]
    done = completed_prefix(d.recorder.episode_records(), flat) if resume else []
    if done:
        print(f"aerolearn: resuming: {len(done)} of {len(flat)} planned episodes already in "
              f"the dataset (episodes {done[0].episode_index}-{done[-1].episode_index}), "
              "continuing after them", file=out or sys.stdout, flush=True)
    results: list[PhaseResult] = []
    k = 0
    for phase, specs in zip(phases, plan, strict=True):
        res = PhaseResult(phase)
        train_at_end = False
        for i, spec in enumerate(specs):
            if k < len(done):  # flown before the restart
                stats = stats_from_dataset(d, spec, done[k])
                k += 1
                res.episodes.append(stats)
                # the stop came before this step's training took effect: train now
                cut_short = k == len(done) and d.policy.version <= stats.policy_version
                if cut_short and phase.train_each_episode and phase.train_epochs \
                        and stats.human_ticks:
                    res.trainings.append(str(await d.train(phase.train_epochs)))
                train_at_end = cut_short and i == len(specs) - 1
                continue
            train_at_end = True
            if on_start is not None:
                on_start(phase, i)
            stats = await d.fly_episode(spec)
            res.episodes.append(stats)
            if progress is not None:
                progress(phase, i, stats)
            if phase.train_each_episode and phase.train_epochs and stats.human_ticks:
                res.trainings.append(
                    str(await d.train(phase.train_epochs))
                )
        if phase.train_epochs and not phase.train_each_episode and (train_at_end
                                                                    or not specs):
            res.trainings.append(
                str(await d.train(phase.train_epochs))
            )
        if phase.calibrate_cues:  # cue thresholds live in memory: again after a restart
            await d.calibrate_cues()
        results.append(res)
    return results


# -- reporting -------------------------------------------------------------------------------


def episode_line(phase: Phase, i: int, st: EpisodeStats) -> str:
    """One line per finished episode for the live log."""
    o = st.outcome
    if o is None:
        land = "no outcome"
    else:
        where = "on pad" if o.on_pad else ("floor" if o.landed else o.reason)
        land = (f"r={100 * o.r_m:5.1f} cm {where:7s} v={o.touchdown_speed_mps:.2f} m/s "
                f"t={o.duration_s:4.1f} s")
    unc = "" if math.isnan(st.mean_uncertainty) else f" unc={st.mean_uncertainty:.4f}"
    inter = (
        f" interventions={st.interventions} ({st.intervention_s:.1f} s)" if st.interventions else ""
    )
    head = f"[{phase.name:>9s} {i + 1:2d}/{len(phase.starts)}] ep {st.index:3d}"
    return f"{head} {land}{unc}{inter} v{st.policy_version}"


@dataclass(frozen=True)
class PhaseSummary:
    """Aggregate figures of one phase, in the paper's units (cm)."""

    name: str
    n: int
    landed_on_pad: int
    mean_x_cm: float
    mean_y_cm: float
    mean_r_cm: float
    std_x_cm: float
    std_y_cm: float
    std_r_cm: float
    touchdown_mps: float
    time_to_land_s: float
    mean_uncertainty: float
    interventions: int
    intervention_s: float


def summarise(res: PhaseResult) -> PhaseSummary:
    """μ/σ of the landing position and the rest, over the episodes that touched down."""
    outs = [e.outcome for e in res.episodes if e.outcome is not None and e.outcome.landed]
    xs = [100 * o.x_m for o in outs]
    ys = [100 * o.y_m for o in outs]
    rs = [100 * o.r_m for o in outs]
    uncs = [e.mean_uncertainty for e in res.episodes if not math.isnan(e.mean_uncertainty)]
    return PhaseSummary(
        name=res.phase.name,
        n=len(res.episodes),
        landed_on_pad=sum(1 for o in outs if o.on_pad),
        mean_x_cm=_mean(xs),
        mean_y_cm=_mean(ys),
        mean_r_cm=_mean(rs),
        std_x_cm=_std(xs),
        std_y_cm=_std(ys),
        std_r_cm=_std(rs),
        touchdown_mps=_mean([o.touchdown_speed_mps for o in outs]),
        time_to_land_s=_mean([o.duration_s for o in outs]),
        mean_uncertainty=_mean(uncs),
        interventions=sum(e.interventions for e in res.episodes),
        intervention_s=sum(e.intervention_s for e in res.episodes),
    )


def _mean(v: Sequence[float]) -> float:
    return sum(v) / len(v) if v else math.nan


def _std(v: Sequence[float]) -> float:
    if len(v) < 2:
        return math.nan if not v else 0.0
    m = _mean(v)
    return math.sqrt(sum((a - m) ** 2 for a in v) / (len(v) - 1))


def summary_table(results: Sequence[PhaseResult]) -> str:
    """The closing table: one row per phase."""
    head = (
        f"{'phase':>16s} {'n':>3s} {'on pad':>6s} {'μx cm':>7s} {'μy cm':>7s} {'μr cm':>7s} "
        f"{'σr cm':>7s} {'v_td':>5s} {'t s':>5s} {'uncert.':>9s} {'interv.':>7s}"
    )
    lines = [head, "-" * len(head)]
    for r in results:
        if not r.episodes:
            continue
        s = summarise(r)
        lines.append(
            f"{s.name:>16s} {s.n:3d} {s.landed_on_pad:3d}/{s.n:<2d} "
            f"{s.mean_x_cm:7.1f} {s.mean_y_cm:7.1f} "
            f"{s.mean_r_cm:7.1f} {s.std_r_cm:7.1f} {s.touchdown_mps:5.2f} {s.time_to_land_s:5.1f} "
            f"{s.mean_uncertainty:9.5f} {s.interventions:3d}/{s.intervention_s:4.1f}s"
        )
    return "\n".join(lines)


def counters_table(results: Sequence[PhaseResult]) -> str:
    """The closing tick counters: per phase, ticks by authority, deadline misses, envelope
    clamps and the hold reasons (from the recorded ticks, resumed episodes included)."""
    head = (f"{'phase':>16s} {'ticks':>6s} {'policy':>6s} {'human':>6s} {'base.':>6s} "
            f"{'hold':>6s} {'misses':>6s} {'clamps':>6s}  hold reasons")
    lines = [head, "-" * len(head)]
    for r in results:
        if not r.episodes:
            continue
        src: dict[Source, int] = {}
        reasons: dict[HoldReason, int] = {}
        for e in r.episodes:
            for k, n in e.source_ticks.items():
                src[k] = src.get(k, 0) + n
            for h, n in e.hold_reasons.items():
                reasons[h] = reasons.get(h, 0) + n
        lines.append(
            f"{r.phase.name:>16s} {sum(e.ticks for e in r.episodes):6d} "
            f"{src.get(Source.POLICY, 0):6d} {src.get(Source.HUMAN, 0):6d} "
            f"{src.get(Source.BASELINE, 0):6d} {src.get(Source.FAILSAFE, 0):6d} "
            f"{sum(e.deadline_missed_ticks for e in r.episodes):6d} "
            f"{sum(e.clamped_ticks for e in r.episodes):6d}  {reasons_text(reasons)}")
    return "\n".join(lines)


def print_progress(out: TextIO = sys.stdout) -> ProgressFn:
    """A progress callback that prints :func:`episode_line` to ``out``."""

    def _p(phase: Phase, i: int, st: EpisodeStats) -> None:
        print(episode_line(phase, i, st), file=out, flush=True)

    return _p
