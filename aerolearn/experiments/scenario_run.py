"""``aerolearn experiment scenarios``: every controller of a seed flown on every scenario.

Per seed: the paper's protocol in nominal conditions (:func:`run_experiment`: a seed whose
``DIR/seed_XXX/done.json`` exists is reused, a missing one is run and stored as a paper
seed), which gives the demo-trained policy (the version that flew its "Rollout" phase)
and the R.A.I. policy (the version of its "R.A.I." phase). Then, per scenario, each
controller of the suite (those two policies, PID, LQR, MRAC) flies M seeded starts at once
on the batched SITL (:mod:`aerolearn.experiments.evaluate`) with the pad seen through the
camera model (:class:`~aerolearn.experiments.camera.CameraFleet`). The policies fly
their deterministic forward pass on the inputs their store names (``ck.spec``; the
runner does not know the feature set), as ``aerolearn evaluate`` does.

Interventions asked: on every ``cue_every_ticks``-th tick the policy's MC-dropout
uncertainty (a mask bank of ``mc_samples`` passes per policy) is replayed through the
daemon's debounced cue and the simulated supervisor's rule (buzzer, or ≥ takeover_leds
LEDs for takeover_leds_hold_s; :func:`replay_cue`); an episode "asked" if the rule fired.
The thresholds are the daemon's: calibrated from the demo-trained policy on the seed's
demonstration states (≤ 1500), kept for the R.A.I. policy (``recalibrate = "never"``).
Nothing takes over: every episode is flown unsupervised.

Layout under ``DIR/scenarios/``: ``seed_XXX/NAME.json`` (one (seed, scenario): its episodes,
written whole when all its controllers have flown; resume skips it unless the scenario,
the policies or the settings changed — its fingerprint), ``NAME.md|json`` (the table),
``summary.md|json`` and ``scenarios.png`` (see :mod:`aerolearn.experiments.scenario_report`).

``aerolearn evaluate POLICIES --scenario NAME`` flies one scenario the same way (same
fleet, same loop) for a policy store and the baselines, from N starts, and prints the
evaluate table (:func:`evaluate_scenario`).

With ``--ray``: the paper seeds as Ray tasks (:mod:`aerolearn.experiments.ray_engine`), then
one task per (seed, scenario) (:func:`run_scenarios_on_ray`, here so that the Ray engine
does not import the suite).
"""

from __future__ import annotations

import json
import math
import os
import socket
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from aerolearn.control import BASELINES
from aerolearn.core.errors import AerolearnError, ConfigError
from aerolearn.core.types import StartPose
from aerolearn.cues.levels import CueThresholds, calibrate
from aerolearn.daemon.settings import AppConfig
from aerolearn.experiments.camera import CameraFleet
from aerolearn.experiments.evaluate import (
    HEADER,
    SUCCESS_RADIUS_M,
    Actor,
    BatchedFleet,
    Summary,
    baseline_actor,
    check_options,
    checkpoint_actor,
    enveloped,
    policy_inputs,
    store_actors,
    summarise,
)
from aerolearn.experiments.results import read_rows
from aerolearn.experiments.scenarios import REPO, Scenario, Suite, find_scenario, load_suite
from aerolearn.experiments.uncertainty_data import CAL_MAX_STATES, load_session
from aerolearn.experiments.uncertainty_metrics import replay_cue
from aerolearn.learning.checkpoint import Checkpoint
from aerolearn.learning.ensemble import EnsembleEstimator
from aerolearn.learning.policy_runtime import Estimator
from aerolearn.learning.uncertainty import MCDropoutEstimator
from sitl.world.starts import ring_starts

STARTS_SEED = 20_000  # + seed: the scenario starts, distinct from the paper's start sets


@dataclass(frozen=True)
class SeedPolicies:
    """A finished paper seed's two policies and its cue thresholds."""

    demo: Checkpoint
    rai: Checkpoint
    thresholds: CueThresholds


def _phase_version(seed_dir: Path, phase: str) -> int:
    versions = {r.policy_version for r in read_rows(seed_dir / "episodes.csv")
                if r.phase == phase}
    if not versions:
        raise AerolearnError(f"{seed_dir}/episodes.csv: no '{phase}' episodes")
    return max(versions)


def seed_policies(seed_dir: Path, cfg: AppConfig, samples: int) -> SeedPolicies:
    """The demo-trained and R.A.I. policies of a paper seed, and v1's cue thresholds."""
    session = load_session(seed_dir, cfg)
    by_version = {ck.version: ck for ck in session.versions}
    demo_v, rai_v = _phase_version(seed_dir, "rollout"), _phase_version(seed_dir, "rai")
    for v in (demo_v, rai_v):
        if v not in by_version:
            raise AerolearnError(f"{seed_dir}/policies: version {v} does not load")
    demo = by_version[demo_v]
    step = max(1, len(session.demo_x) // CAL_MAX_STATES)
    u = _estimator(demo, samples, cfg).estimate_batch(session.demo_x[::step]).uncertainty
    lv = cfg.cue_levels
    return SeedPolicies(demo, by_version[rai_v],
                        calibrate(u, lv.calibrate_quantiles, lv.calibrate_buzzer_quantile))


def _estimator(ck: Checkpoint, samples: int, cfg: AppConfig) -> Estimator:
    """The checkpoint's own estimator: its ensemble, or MC dropout with ``samples`` passes."""
    if ck.members:
        return EnsembleEstimator(ck.ensemble, version=ck.version, pin=False, dtype=np.float64)
    return MCDropoutEstimator(ck.model, version=ck.version, samples=samples, masks="bank",
                              seed=cfg.policy.seed + ck.version, pin=False)


def scenario_starts(sc: Scenario, seed: int, n: int) -> list[StartPose]:
    """N seeded starts on the scenario's start ring, around its pad's start."""
    r = sc.starts
    return ring_starts(seed, n, r.r_min_m, r.r_max_m, r.alt_min_m, r.alt_max_m,
                       pad_ne_m=sc.pad.start_ne_m)


def make_fleet(sc: Scenario, starts: list[Any], seed: int, stale_s: float) -> CameraFleet:
    """The batched SITL of a scenario (payload settled or added at the start), with camera."""
    inner = BatchedFleet(sc.sim, starts, seed, sc.pad)
    p = sc.payload
    if p.active and p.when == "settled":
        inner.sim.reset(seed=seed, starts=starts, pad=sc.pad,
                        payload=(p.mass_kg, p.cg_offset_frd_m))
    elif p.active:
        inner.sim.set_payload(p.mass_kg, p.cg_offset_frd_m)
    return CameraFleet(inner, sc.sim.sensors, seed=seed, stale_s=stale_s)


def fly_controller(fleet: CameraFleet, actor: Actor, cfg: AppConfig, *,
                   policy: Checkpoint | None = None, est: Estimator | None = None,
                   every: int = 2) -> tuple[list[Any], list[tuple[np.ndarray, np.ndarray]]]:
    """Fly until all are done; per vehicle the (t, u) of its scored ticks (policies)."""
    dt, n = 1.0 / cfg.run.tick_hz, fleet.n
    scored: list[list[tuple[float, float]]] = [[] for _ in range(n)]
    tick = 0
    while not fleet.done.all() and tick < 10_000_000:
        obs = fleet.observe()
        act = actor(obs, dt)
        if est is not None and policy is not None and tick % every == 0:
            idx = np.flatnonzero(~fleet.done & ~fleet.stale(obs.t_s))
            if len(idx):
                u = est.estimate_batch(policy_inputs(obs, policy.spec)[idx]).uncertainty
                for i, ui in zip(idx, u, strict=True):
                    scored[int(i)].append((obs.t_s, float(ui)))
        fleet.command(enveloped(act, obs, cfg.envelope))
        fleet.step(dt)
        tick += 1
    tracks = [(np.array([t for t, _ in s]), np.array([u for _, u in s])) for s in scored]
    return fleet.outcomes(), tracks


def _rows(sc: Scenario, seed: int, name: str, starts: list[Any], outcomes: list[Any],
          tracks: list[tuple[np.ndarray, np.ndarray]] | None, fleet: CameraFleet,
          cfg: AppConfig, th: CueThresholds | None) -> list[dict[str, Any]]:
    rows = []
    for i, (st, o) in enumerate(zip(starts, outcomes, strict=True)):
        landed = bool(o is not None and o.landed)
        on_pad = bool(landed and o.on_pad)
        nan = math.nan
        row: dict[str, Any] = {
            "scenario": sc.name, "seed": seed, "controller": name, "episode": i,
            "start_north_m": st.north_m, "start_east_m": st.east_m,
            "start_alt_m": st.altitude_m, "reason": "flying" if o is None else o.reason,
            "landed": landed, "on_pad": on_pad,
            "success": bool(on_pad and o.r_m <= SUCCESS_RADIUS_M),
            "r_cm": 100.0 * o.r_m if landed else nan,
            "x_cm": 100.0 * o.x_m if landed else nan, "y_cm": 100.0 * o.y_m if landed else nan,
            "touchdown_mps": o.touchdown_speed_mps if landed else nan,
            "duration_s": o.duration_s if o is not None else nan,
            "stale_share": float(fleet.stale_ticks[i] / max(1, fleet.ticks[i])),
            "asked": None, "first_ask_s": nan, "mean_uncertainty": nan}
        if tracks is not None and th is not None and len(tracks[i][0]):
            t, u = tracks[i]
            rep = replay_cue(t, u, th, cfg.cue_levels.debounce,
                             takeover_leds=cfg.pilot.takeover_leds,
                             hold_s=cfg.pilot.takeover_leds_hold_s)
            row |= {"asked": rep.asked, "first_ask_s": rep.first_ask_s,
                    "mean_uncertainty": float(u.mean())}
        rows.append(row)
    return rows


def fly_scenario(sc: Scenario, seed: int, pol: SeedPolicies, suite: Suite, cfg: AppConfig
                 ) -> list[dict[str, Any]]:
    """Every controller of the suite on M starts of one scenario; one row per episode."""
    st = suite.settings
    starts = scenario_starts(sc, STARTS_SEED + seed, st.starts)
    rows: list[dict[str, Any]] = []
    for name in st.controllers:
        fleet = make_fleet(sc, starts, seed, cfg.telemetry.stale_s)
        if name in ("demo", "rai"):
            ck = pol.demo if name == "demo" else pol.rai
            outs, tracks = fly_controller(fleet, checkpoint_actor(ck), cfg, policy=ck,
                                          est=_estimator(ck, st.mc_samples, cfg),
                                          every=st.cue_every_ticks)
            rows += _rows(sc, seed, name, starts, outs, tracks, fleet, cfg, pol.thresholds)
        else:
            outs, _ = fly_controller(fleet, baseline_actor(BASELINES[name], fleet.n), cfg)
            rows += _rows(sc, seed, name, starts, outs, None, fleet, cfg, None)
    return rows


def fingerprint(sc: Scenario, suite: Suite, pol: SeedPolicies) -> str:
    st = suite.settings
    return sc.fingerprint({"starts_n": st.starts, "controllers": list(st.controllers),
                           "mc_samples": st.mc_samples, "every": st.cue_every_ticks,
                           "demo": [pol.demo.version, pol.demo.created_unix_s],
                           "rai": [pol.rai.version, pol.rai.created_unix_s],
                           "thresholds": [list(pol.thresholds.led_thresholds),
                                          pol.thresholds.buzzer_threshold]})


def _write_json(path: Path, data: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=1, allow_nan=True))
    os.replace(tmp, path)


def scenario_doc(sc: Scenario, seed: int, pol: SeedPolicies, suite: Suite,
                 cfg: AppConfig) -> dict[str, Any]:
    """Fly one (seed, scenario) and return its ``seed_XXX/NAME.json`` document."""
    t0 = time.perf_counter()
    rows = fly_scenario(sc, seed, pol, suite, cfg)
    return {"scenario": sc.name, "seed": seed, "fingerprint": fingerprint(sc, suite, pol),
            "description": sc.description, "demo_version": pol.demo.version,
            "rai_version": pol.rai.version, "wall_s": time.perf_counter() - t0,
            "episodes": rows}


def todo_scenarios(out: Path, seed: int, suite: Suite, pol: SeedPolicies,
                   log: Callable[[str], None] = print) -> list[Scenario]:
    """The seed's scenarios with no result, or one whose fingerprint changed."""
    folder = out / "scenarios" / f"seed_{seed:03d}"
    todo = []
    for sc in suite.scenarios:
        path = folder / f"{sc.name}.json"
        if path.exists():
            if json.loads(path.read_text()).get("fingerprint") == fingerprint(sc, suite, pol):
                continue
            log(f"  seed {seed} {sc.name}: scenario or policies changed; flying it again")
        todo.append(sc)
    return todo


def store_doc(out: Path, doc: dict[str, Any], log: Callable[[str], None] = print) -> None:
    """Write one (seed, scenario) document (atomically) and say what it holds."""
    folder = out / "scenarios" / f"seed_{doc['seed']:03d}"
    folder.mkdir(parents=True, exist_ok=True)
    _write_json(folder / f"{doc['scenario']}.json", doc)
    rows = doc["episodes"]
    log(f"  seed {doc['seed']} {doc['scenario']}: {len(rows)} episodes, "
        f"{sum(r['success'] for r in rows)} within 15 cm ({doc['wall_s']:.1f} s)")


def run_seed_scenarios(out: Path, seed: int, suite: Suite, cfg: AppConfig,
                       log: Callable[[str], None] = print) -> int:
    """Fly the seed's missing (or changed) scenarios; returns how many were flown."""
    pol = seed_policies(out / f"seed_{seed:03d}", cfg, suite.settings.mc_samples)
    todo = todo_scenarios(out, seed, suite, pol, log)
    for sc in todo:
        store_doc(out, scenario_doc(sc, seed, pol, suite, cfg), log)
    return len(todo)


def run_scenarios(cfg: AppConfig, out: Path, seeds: int, suite: Suite, *,
                  ray_address: str | None = None, use_ray: bool = False,
                  ) -> list[dict[str, Any]]:
    """Paper seeds (reused or run), then every (seed, scenario) missing, then the report.
    With ``use_ray``: the paper seeds as one Ray task each, then one task per (seed,
    scenario) (:func:`run_scenarios_on_ray`)."""
    from aerolearn.experiments.experiment import run_experiment, run_serial
    from aerolearn.experiments.scenario_report import write_report

    if seeds < 1:
        raise ConfigError("--seeds", f"got {seeds}; must be >= 1", value=seeds)
    if not use_ray:
        run_experiment(cfg, out, seeds, engine=run_serial)
        for s in range(seeds):
            run_seed_scenarios(out, s, suite, cfg)
        return write_report(out, suite)
    from aerolearn.experiments.ray_engine import RayEngine

    run_experiment(cfg, out, seeds, engine=RayEngine.checked(ray_address))
    jobs = []
    for s in range(seeds):
        pol = seed_policies(out / f"seed_{s:03d}", cfg, suite.settings.mc_samples)
        jobs += [(s, sc.name) for sc in todo_scenarios(out, s, suite, pol)]
    for doc in run_scenarios_on_ray(cfg, out, jobs, suite, ray_address):
        store_doc(out, doc)
    return write_report(out, suite)


# ---- `aerolearn evaluate --scenario`: one scenario, N starts, the evaluate table --------

def evaluate_scenario(actors: dict[str, Callable[[int], Actor]], sc: Scenario, cfg: AppConfig,
                      *, n: int, seed: int) -> list[Summary]:
    """Each named actor flown on the scenario as the suite flies it (:func:`make_fleet`,
    :func:`fly_controller`: its SITL config, pad, payload and camera) from N seeded starts
    on its ring (:func:`scenario_starts`); one summary each."""
    starts = scenario_starts(sc, seed, n)
    out = []
    for name, make in actors.items():
        t0 = time.perf_counter()
        fleet = make_fleet(sc, starts, seed, cfg.telemetry.stale_s)
        outcomes, _ = fly_controller(fleet, make(n), cfg)
        out.append(summarise(name, outcomes, time.perf_counter() - t0))
    return out


def cmd_evaluate_scenario(policies: str, config: str, scenario: str, suite_name: str, *,
                          n: int, seed: int, baselines: Sequence[str]) -> int:
    """``aerolearn evaluate POLICIES --scenario NAME [--suite S]``: the table of
    :func:`evaluate_scenario`; the suite and the scenario are checked before the store."""
    from aerolearn.daemon.settings import load_settings
    from sitl.sim import SimConfig

    check_options(n, baselines)
    cfg = load_settings(config)
    suite = load_suite(suite_name, getattr(cfg.link, "sim", None) or SimConfig(), REPO)
    sc = find_scenario(suite, scenario)
    actors = store_actors(policies, cfg, baselines)
    print(f"aerolearn evaluate: {n} starts (seed {seed}), scenario {sc.name} of suite "
          f"{suite.name} ({sc.description}), batched SITL, pad through the camera model",
          flush=True)
    print(HEADER)
    for s in evaluate_scenario(actors, sc, cfg, n=n, seed=seed):
        print(s.row(), flush=True)
    return 0


# ---- the scenario suite: one task per (seed, scenario) ---------------------------------

@dataclass(frozen=True)
class ScenarioPayload:
    """A (seed, scenario) task's result: its ``seed_XXX/NAME.json`` document."""

    doc: dict[str, Any]
    host: str
    task_s: float


def scenario_task(cfg: AppConfig, seed: int, name: str, suite: Suite,
                  files: dict[str, bytes]) -> ScenarioPayload:
    """Fly one scenario of a finished paper seed (its folder as ``files``) on a worker."""
    from aerolearn.experiments.experiment import seed_dir
    from aerolearn.experiments.ray_engine import THREAD_ENV, unpack_dir

    t0 = time.perf_counter()
    os.environ.update(THREAD_ENV)
    sc = find_scenario(suite, name)
    with tempfile.TemporaryDirectory(prefix=f"aerolearn-seed{seed:03d}-{name}-") as tmp:
        root = seed_dir(Path(tmp), seed)
        unpack_dir(files, root)
        pol = seed_policies(root, cfg, suite.settings.mc_samples)
        doc = scenario_doc(sc, seed, pol, suite, cfg)
    return ScenarioPayload(doc, socket.gethostname(), time.perf_counter() - t0)


def run_scenarios_on_ray(cfg: AppConfig, out: Path, jobs: list[tuple[int, str]], suite: Suite,
                         address: str | None, stream: TextIO = sys.stderr,
                         ) -> Iterator[dict[str, Any]]:
    """One task per (seed, scenario) in ``jobs``; yields each document as its task returns
    (the caller stores it at once: resumable per task). Each seed folder goes to the
    object store once and is shared by that seed's tasks. Stopping early (the caller, or
    Ctrl-C) cancels the tasks still running."""
    from aerolearn.experiments.experiment import seed_dir
    from aerolearn.experiments.ray_engine import drain, pack_dir, ray_session

    if not jobs:
        return
    with ray_session(address) as (ray, cpus):
        task = ray.remote(num_cpus=1)(scenario_task)
        cfg_ref, suite_ref = ray.put(cfg), ray.put(suite)
        folders = {s: ray.put(pack_dir(seed_dir(out, s))) for s in sorted({s for s, _ in jobs})}
        pending = {task.remote(cfg_ref, s, name, suite_ref, folders[s]): (s, f"seed {s} {name}")
                   for s, name in jobs}
        for pay in drain(ray, pending, cpus, stream):
            yield pay.doc


def cmd_scenarios(config: str, out: str, seeds: int, suite_name: str, *,
                  quick: bool = False, use_ray: bool = False,
                  ray_address: str | None = None) -> int:
    """``aerolearn experiment scenarios``: the suite is checked before anything flies."""
    from dataclasses import replace

    from aerolearn.daemon.settings import load_settings
    from aerolearn.experiments.experiment import quick_config
    from sitl.sim import SimConfig

    cfg = load_settings(config)
    if quick:
        cfg = quick_config(cfg)
    cfg = replace(cfg, session=replace(cfg.session, live_status=False))
    suite = load_suite(suite_name, getattr(cfg.link, "sim", None) or SimConfig(), REPO)
    t0 = time.perf_counter()
    print(f"scenario suite {suite.name}: {len(suite.scenarios)} scenarios, "
          f"{suite.settings.starts} starts x {len(suite.settings.controllers)} controllers, "
          f"{seeds} seed(s)", flush=True)
    run_scenarios(cfg, Path(out), seeds, suite, use_ray=use_ray, ray_address=ray_address)
    print((Path(out) / "scenarios" / "summary.md").read_text())
    print(f"scenarios finished in {time.perf_counter() - t0:.1f} s; outputs in "
          f"{Path(out) / 'scenarios'}")
    return 0
