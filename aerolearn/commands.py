"""Bodies of the CLI commands (kept out of cli.py so ``--help`` stays instant)."""

from __future__ import annotations

import asyncio
import json
import shutil
import sys
import time
from dataclasses import replace
from pathlib import Path

from aerolearn.core.config import check_writable_dir
from aerolearn.core.errors import AerolearnError, ConfigError
from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.service import Daemon, EpisodeStats
from aerolearn.daemon.settings import AppConfig, load_settings
from aerolearn.daemon.status import LiveStatus
from aerolearn.data.buffer import ReplayBuffer
from aerolearn.data.dataset import load_dataset
from aerolearn.experiments.session import (
    Phase,
    PhaseResult,
    counters_table,
    moving_protocol,
    print_progress,
    run_phases,
    static_protocol,
    summary_table,
)


def _configure(path: str, data_dir: str | None, seed: int | None) -> AppConfig:
    cfg = load_settings(path)
    run = cfg.run
    if data_dir is not None:
        try:
            run = replace(run, data_dir=data_dir)
        except ConfigError as exc:
            raise ConfigError("--data-dir", exc.detail) from None
    if seed is not None:
        run = replace(run, seed=seed)
    return replace(cfg, run=run)



async def cmd_run(path: str, data_dir: str | None, seed: int | None, fresh: bool) -> int:
    """``aerolearn run``: the whole SITL session (or a hardware session) with live output."""
    return await run_session(_configure(path, data_dir, seed), fresh,
                             data_dir_flag=data_dir is not None)


async def run_session(cfg: AppConfig, fresh: bool = False, *, data_dir_flag: bool = False
                      ) -> int:
    """The session of ``cfg`` with live output; exit status (130: stopped by a signal).
    Also what ``tools/run_px4.py`` runs, with the ports of the PX4 it started.
    ``data_dir_flag``: the data dir came from ``--data-dir`` (errors name the flag)."""
    root = Path(cfg.run.data_dir)
    if fresh and root.exists():
        shutil.rmtree(root)
    key = "--data-dir" if data_dir_flag else "run.data_dir"
    source = "" if data_dir_flag else cfg.source
    for folder in (root, root / "dataset", root / "policies"):
        if folder == root or folder.is_dir():
            check_writable_dir(key, folder, source)
    print(f"aerolearn: {cfg.source} — link {cfg.link_type}, data in {root}", flush=True)
    t0 = time.perf_counter()
    async with open_daemon(cfg) as daemon:
        origin = time.time() - daemon.clock.now()
        print(f"aerolearn: daemon clock t=0 at unix {origin:.3f}", flush=True)
        if daemon.view is not None:
            print(f"aerolearn: ground-station view at {daemon.view.url}", flush=True)
        results = await daemon.run(lambda d: _sitl_session(d, cfg))
    if daemon.recorder.data_lost:  # e.g. a full disk until the end: exit 1, not 0
        print(f"\naerolearn: flight data lost: {daemon.recorder.data_lost}", file=sys.stderr,
              flush=True)
        return 1
    if results is None:
        print("\naerolearn: stopped by signal; data saved in", root, flush=True)
        return 130
    print()
    print(summary_table(results))
    uncertainty_line(results)
    print()
    print(counters_table(results))
    print(f"daemon: {daemon.counters}")
    print(
        f"\nsession finished in {time.perf_counter() - t0:.1f} s wall; data and policies in {root}"
    )
    return 0


async def _sitl_session(d: Daemon, cfg: AppConfig) -> list[PhaseResult]:
    phases = static_protocol(cfg)
    if cfg.session.moving_pad:
        phases += moving_protocol(cfg)
    live = LiveStatus() if cfg.session.live_status else None
    plain = print_progress(sys.stdout)

    def progress(phase: Phase, i: int, stats: EpisodeStats) -> None:
        if live is not None:
            live.clear()
        plain(phase, i, stats)

    def starting(phase: Phase, i: int) -> None:
        if live is not None:
            live.set_phase(phase.name, i + 1, len(phase.starts))

    if live is not None:
        d.on_tick = live.on_tick
    results = await run_phases(d, phases, seed=cfg.run.seed, progress=progress,
                               on_start=starting)
    if live is not None:
        live.clear()
    for r in results:
        for t in r.trainings:
            print(f"  [{r.phase.name}] {t}")
    return results


def check_dataset_dir(root: Path) -> None:
    """Refuse a path that is not a dataset folder written by the daemon."""
    if not (root / "data").is_dir():
        raise AerolearnError(f"{root} is not a dataset folder (no data/ inside)")


def cmd_dataset_info(dataset: str) -> int:
    """``aerolearn dataset info``: the dataset's summary."""
    from aerolearn.data.dataset_info import dataset_info

    check_dataset_dir(Path(dataset))
    print(dataset_info(Path(dataset)))
    return 0


def recorded_state_names(root: Path) -> list[str] | None:
    """The state names a dataset's meta/info.json lists (None if it lists none)."""
    try:
        info = json.loads((root / "meta" / "info.json").read_text())
        names = info["features"]["observation.state"]["names"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return [str(n) for n in names] if isinstance(names, list) else None


def load_buffer(root: Path, state_dim: int,
                names: tuple[str, ...] | None = None) -> ReplayBuffer:
    """Every episode of a dataset folder in a fresh replay buffer; with ``names`` (the
    configured features' input names) the dataset's recorded state names must match
    (same width is not enough: sincos yaw and pad-relative velocity both give 5)."""
    check_dataset_dir(root)
    have = recorded_state_names(root) if names is not None else None
    if names is not None and have is not None and have != list(names):
        raise AerolearnError(
            f"{root} records states {have}, the configuration's [features] give "
            f"{list(names)}: set [features] yaw_encoding / velocity to what the data was "
            "recorded with")
    buffer = ReplayBuffer(state_dim)
    for cols in load_dataset(root):
        if cols.state_dim != state_dim:
            raise AerolearnError(
                f"{root} holds states of width {cols.state_dim}, the configuration's features "
                f"give {state_dim}: set [features] yaw_encoding / velocity to what the data "
                "was recorded with (see its meta/info.json observation.state names)")
        buffer.load_episodes(cols)
    return buffer


def uncertainty_line(results: list[PhaseResult]) -> None:
    """Print the mean uncertainty before/after interventions and its reduction factor."""
    by = {r.phase.name: r for r in results}
    if "rollout" in by and "rai" in by:
        from aerolearn.experiments.session import summarise

        before = summarise(by["rollout"]).mean_uncertainty
        after = summarise(by["rai"]).mean_uncertainty
        if after > 0:
            print(
                f"mean uncertainty: rollout {before:.5f} → after interventions {after:.5f} "
                f"(reduced {before / after:.2f}×)"
            )


async def cmd_train(dataset: str, out: str, config: str, epochs: int | None) -> int:
    """``aerolearn train``: fit a policy offline on a recorded dataset's human samples."""
    from aerolearn.learning.policy_runtime import PolicyRuntime

    cfg = load_settings(config)
    if epochs is not None and epochs < 1:
        raise ConfigError("--epochs", f"must be >= 1, got {epochs}", value=epochs)
    buffer = load_buffer(Path(dataset), cfg.features.n_inputs, cfg.features.input_names)
    need = 2 * cfg.trainer.batch_size  # what the trainer itself refuses below
    if buffer.human_count < need:
        raise AerolearnError(f"{dataset} holds {buffer.human_count} human samples; training "
                             f"needs at least {need} (2 × [trainer] batch_size): record "
                             "demonstrations or interventions first")
    check_writable_dir("--out", Path(out))
    rt = PolicyRuntime(cfg, out)
    await rt.start()
    try:
        task = asyncio.create_task(rt.run())
        n = epochs if epochs is not None else cfg.trainer.initial_epochs
        print(
            f"training {n} epochs on {buffer.human_count} human samples from {dataset} …",
            flush=True,
        )
        report = await rt.train_now(buffer, n)
        task.cancel()
    finally:
        await rt.aclose()
    print(report)
    if not report.accepted:
        raise AerolearnError(f"training rejected: {report.reason}")
    print(f"policy v{report.version} written to {out}")
    return 0


def cmd_calibrate(dataset: str, policies: str, config: str) -> int:
    """``aerolearn calibrate``: print cue thresholds from the demos' uncertainty."""
    from aerolearn.core.types import EpisodeKind
    from aerolearn.cues.levels import calibrate
    from aerolearn.learning.checkpoint import PolicyStore
    from aerolearn.learning.policy_runtime import make_estimator

    cfg = load_settings(config)
    scan = PolicyStore(policies, cfg.policy, cfg.features).latest_good()
    for r in scan.refused:
        print(f"refused v{r.version}: {r.reason}", file=sys.stderr)
    if scan.checkpoint is None:
        raise AerolearnError(f"no usable policy in {policies}")
    buffer = load_buffer(Path(dataset), cfg.features.n_inputs, cfg.features.input_names)
    x, _ = buffer.training_arrays(kinds=[EpisodeKind.DEMONSTRATION])
    if len(x) < 2:
        raise AerolearnError(f"{dataset} has no demonstration samples to calibrate on")
    est = make_estimator(scan.checkpoint)
    step = max(1, len(x) // 2000)
    u = est.estimate_batch(x[::step]).uncertainty
    lv = cfg.cue_levels
    th = calibrate(u, lv.calibrate_quantiles, lv.calibrate_buzzer_quantile)
    print(f"policy v{scan.checkpoint.version}, {len(u)} demonstration states")
    print("[cue_levels]")
    print(f"led_thresholds = [{', '.join(f'{t:.6g}' for t in th.led_thresholds)}]")
    print(f"buzzer_threshold = {th.buzzer_threshold:.6g}")
    return 0
