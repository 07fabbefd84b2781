"""``aerolearn experiment paper``: the paper's protocol in lockstep SITL, over several seeds.

Per seed (docs/design.md §9), all through the daemon with the simulated pilot:

static pad   demonstrations (10) → 30 epochs → "Rollout" (6 other starts) → cue-driven
             interventions (4 starts, 30-epoch Policy Update after each) → "R.A.I." (same 6)
             → baselines PID, MRAC, LQR from the same 6 starts
moving pad   baselines and the stationary policy attempt it (0.25 m/s) → 3 intervention
             episodes → 10 epochs → the adapted policy attempts it

Layout of ``--out DIR``::

    DIR/seed_000/dataset/      every episode of the seed (Parquet + meta), see data.dataset
    DIR/seed_000/policies/     every policy version of the seed
    DIR/seed_000/episodes.csv  one row per episode (phase, condition, outcome, uncertainty, …)
    DIR/seed_000/done.json     written last: the seed is complete (resume skips it)
    DIR/results.csv|md         the tables, per seed and aggregated; DIR/*.png the figures

Resuming: finished seeds (``done.json``) are kept; a seed without it continues in its own
folder from the episodes already in its dataset — per episode and phase, not from scratch
(see :func:`aerolearn.experiments.session.run_phases`): nothing is flown twice.

``--ray`` / ``--ray-address``: the same seeds as Ray tasks, one per seed, the same layout
(:mod:`aerolearn.experiments.ray_engine`); serial stays the default.
"""

from __future__ import annotations

import asyncio
import csv
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Protocol

from aerolearn.core.types import EpisodeKind
from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.service import Daemon
from aerolearn.daemon.settings import AppConfig, load_settings
from aerolearn.experiments.results import EpisodeRow, write_results
from aerolearn.experiments.session import (
    Phase,
    PhaseResult,
    moving_protocol,
    run_phases,
    static_protocol,
)
from sitl.world.pad import PadConfig
from sitl.world.starts import paper_starts

CONDITION = {  # phase name → condition label in the paper's table
    "demo": "Demo",
    "rollout": "Rollout",
    "intervene": "Interventions",
    "rai": "R.A.I.",
    "pid": "PID",
    "mrac": "MRAC",
    "lqr": "LQR",
    "moving_pid": "PID",
    "moving_mrac": "MRAC",
    "moving_lqr": "LQR",
    "moving_before": "Policy (stationary)",
    "moving_intervene": "Interventions",
    "moving_after": "Policy (adapted)",
}


def paper_phases(cfg: AppConfig, seed: int) -> list[Phase]:
    """Every phase of one seed, in flying order."""
    starts = paper_starts(seed=cfg.session.starts_seed + seed)
    static = static_protocol(cfg, starts)
    rollouts = tuple(starts.rollouts[: cfg.session.rollouts])
    still = PadConfig(motion="static")
    moving = PadConfig(motion="line", speed_mps=cfg.session.moving_speed_mps)
    base = [
        Phase(n, EpisodeKind.BASELINE, rollouts, "off", controller=n, pad=still)
        for n in ("pid", "mrac", "lqr")
    ]
    mbase = [
        Phase(f"moving_{n}", EpisodeKind.BASELINE, rollouts, "off", controller=n, pad=moving)
        for n in ("pid", "mrac", "lqr")
    ]
    return [*static, *base, *mbase, *moving_protocol(cfg, starts)]


def quick_config(cfg: AppConfig) -> AppConfig:
    """The reduced protocol of the tests and smoke runs: few starts, few epochs."""
    return replace(
        cfg,
        session=replace(
            cfg.session,
            demos=3,
            rollouts=2,
            intervention_episodes=1,
            moving_interventions=1,
            live_status=False,
        ),
        trainer=replace(cfg.trainer, initial_epochs=3, intervention_epochs=2, finetune_epochs=2),
        policy=replace(cfg.policy, mc_samples=200),
        link=replace(cfg.link, sim=replace(cfg.link.sim, max_episode_s=25.0)),
    )


@dataclass(frozen=True)
class SeedSummary:
    """Written to ``done.json`` when a seed has finished."""

    seed: int
    episodes: int
    wall_s: float
    trainings: tuple[str, ...]


class Progress:
    """A one-line progress bar with an ETA (plain lines when not on a TTY)."""

    def __init__(self, total: int, seeds: int, stream=sys.stderr) -> None:  # type: ignore[no-untyped-def]
        self.total, self.seeds, self.stream = total, seeds, stream
        self.done = 0
        self.t0 = time.monotonic()
        self.tty = stream.isatty()

    def step(self, seed: int, phase: str) -> None:
        self.done += 1
        frac = self.done / self.total
        el = time.monotonic() - self.t0
        eta = el / frac - el if frac > 0 else math.nan
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        line = (
            f"[{bar}] {self.done}/{self.total} episodes  seed {seed}  {phase:<16s} "
            f"{el:5.0f} s elapsed, eta {eta:4.0f} s"
        )
        if self.tty:
            self.stream.write("\r" + line)
        elif self.done % 10 == 0 or self.done == self.total:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")


def _rows(seed: int, results: Sequence[PhaseResult]) -> list[EpisodeRow]:
    rows = []
    for res in results:
        pad = res.phase.pad
        for st in res.episodes:
            o = st.outcome
            rows.append(
                EpisodeRow(
                    seed=seed,
                    phase=res.phase.name,
                    condition=CONDITION.get(res.phase.name, res.phase.name),
                    pad="static" if pad is None or pad.motion == "static" else "moving",
                    episode_index=st.index,
                    controller=res.phase.controller,
                    start_north_m=st.spec.start.north_m,
                    start_east_m=st.spec.start.east_m,
                    start_alt_m=st.spec.start.altitude_m,
                    landed=bool(o and o.landed),
                    on_pad=bool(o and o.landed and o.on_pad),
                    x_cm=100 * o.x_m if o else math.nan,
                    y_cm=100 * o.y_m if o else math.nan,
                    r_cm=100 * o.r_m if o else math.nan,
                    touchdown_mps=o.touchdown_speed_mps if o else math.nan,
                    duration_s=o.duration_s if o else math.nan,
                    reason=o.reason if o else "none",
                    mean_uncertainty=st.mean_uncertainty,
                    interventions=st.interventions,
                    intervention_s=st.intervention_s,
                    policy_version=st.policy_version,
                )
            )
    return rows


class EpisodeProgress(Protocol):
    def step(self, seed: int, phase: str) -> None: ...


def seed_dir(out: Path, seed: int) -> Path:
    return out / f"seed_{seed:03d}"


async def run_seed(cfg: AppConfig, seed: int, root: Path,
                   progress: EpisodeProgress) -> SeedSummary:
    """Fly (or resume) one seed in its folder ``root``; ``done.json`` is written last."""
    phases = paper_phases(cfg, seed)
    t0 = time.perf_counter()
    seed_cfg = replace(
        cfg,
        run=replace(cfg.run, seed=seed, data_dir=str(root)),
        trainer=replace(cfg.trainer, seed=seed),
    )
    async with open_daemon(seed_cfg, root) as d:

        def step(phase: Phase, i: int, st: object) -> None:
            progress.step(seed, phase.name)

        async def session(dd: Daemon) -> list[PhaseResult]:
            return await run_phases(dd, phases, seed=seed, progress=step)

        results = await d.run(session)
    if results is None:
        raise KeyboardInterrupt
    rows = _rows(seed, results)
    with (root / "episodes.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(asdict(rows[0])))
        w.writeheader()
        w.writerows(asdict(r) for r in rows)
    trainings = tuple(t for r in results for t in r.trainings)
    summary = SeedSummary(seed, len(rows), time.perf_counter() - t0, trainings)
    (root / "done.json").write_text(json.dumps(asdict(summary), indent=1))
    return summary


def n_episodes(cfg: AppConfig) -> int:
    return sum(len(p.starts) for p in paper_phases(cfg, 0))


def todo_seeds(out: Path, seeds: int) -> list[int]:
    """Seeds 0..seeds-1 whose folder has no ``done.json`` yet."""
    return [s for s in range(seeds) if not (seed_dir(out, s) / "done.json").exists()]


SeedEngine = Callable[[AppConfig, Path, list[int]], list[SeedSummary]]


def run_serial(cfg: AppConfig, out: Path, todo: list[int]) -> list[SeedSummary]:
    """The default engine: the seeds one after the other in this process."""
    progress = Progress(n_episodes(cfg) * len(todo), len(todo))
    summaries = []
    for s in todo:  # an interrupted seed resumes in its folder (run_phases skips what is done)
        summaries.append(asyncio.run(run_seed(cfg, s, seed_dir(out, s), progress)))
    progress.close()
    return summaries


def run_experiment(cfg: AppConfig, out: Path, seeds: int, *,
                   engine: SeedEngine = run_serial) -> list[SeedSummary]:
    """Run (or resume) every seed, then write the tables and the figures.

    ``engine`` flies the unfinished seeds into their folders: serial by default, or one
    Ray task per seed (:class:`aerolearn.experiments.ray_engine.RayEngine`)."""
    out.mkdir(parents=True, exist_ok=True)
    summaries = engine(cfg, out, todo_seeds(out, seeds))
    write_results(out, seeds)
    from aerolearn.experiments.plots import plot_experiment

    plot_experiment(out)
    return summaries


def cmd_experiment(config: str, out: str, seeds: int, *, quick: bool = False,
                   engine: SeedEngine = run_serial) -> int:
    cfg = load_settings(config)
    if quick:
        cfg = quick_config(cfg)
    cfg = replace(cfg, session=replace(cfg.session, live_status=False))
    t0 = time.perf_counter()
    summaries = run_experiment(cfg, Path(out), seeds, engine=engine)
    for s in summaries:
        print(f"seed {s.seed}: {s.episodes} episodes in {s.wall_s:.1f} s")
    print((Path(out) / "results.md").read_text())
    print(f"experiment finished in {time.perf_counter() - t0:.1f} s; outputs in {out}")
    return 0
