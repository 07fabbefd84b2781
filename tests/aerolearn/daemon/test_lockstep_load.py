"""Lockstep does not depend on the wall clock: a CPU hog beside a short session changes
nothing in its dataset, and a stop during a cue calibration does not wait for the batch.

The session is the static protocol cut short (2 demonstrations → 2 epochs → 1 rollout →
1 supervised episode + 1 epoch → 1 rollout), with an inference deadline of 1 µs: in real
time that deadline is missed on every tick, so any wall-clock deadline logic left in
lockstep would change the flights at once, loaded or not.
"""

from __future__ import annotations

import asyncio
import hashlib
import logging
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from aerolearn.core.types import EpisodeKind
from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.service import Daemon
from aerolearn.daemon.settings import AppConfig, load_settings
from aerolearn.data.dataset import episode_files, read_episode, read_episode_record
from aerolearn.experiments.session import run_phases, static_protocol

HOG_S = 240.0  # upper bound on the hog's life; it is killed as soon as the session is done


def _cfg() -> AppConfig:
    cfg = load_settings("configs/sitl.toml")
    return replace(
        cfg,
        run=replace(cfg.run, inference_deadline_s=1e-6),
        link=replace(cfg.link, stall_warn_s=1.0),
        session=replace(cfg.session, demos=2, rollouts=1, intervention_episodes=1,
                        live_status=False),
        trainer=replace(cfg.trainer, initial_epochs=2, intervention_epochs=1),
        policy=replace(cfg.policy, mc_samples=100),
    )


def _session(root: Path) -> Daemon:
    cfg = _cfg()

    async def go() -> Daemon:
        async with open_daemon(cfg, root) as d:
            res = await d.run(lambda dd: run_phases(dd, static_protocol(cfg), seed=0))
        assert res is not None and sum(len(r.episodes) for r in res) == 5
        return d

    return asyncio.run(go())


def _digest(root: Path) -> tuple[str, list[str]]:
    """sha256 over every episode's states and actions (bytes), and the outcomes."""
    h = hashlib.sha256()
    outcomes = []
    files = sorted(episode_files(root / "dataset").items())
    assert len(files) == 5
    for _, path in files:
        cols = read_episode(path)
        assert len(cols.state) > 0
        h.update(np.ascontiguousarray(cols.state).tobytes())
        h.update(np.ascontiguousarray(cols.action).tobytes())
        outcomes.append(repr(read_episode_record(path).outcome))
    return h.hexdigest(), outcomes


@contextmanager
def cpu_hog(seconds: float) -> Iterator[list[subprocess.Popen[bytes]]]:
    """One busy-looping process per core, each ending by itself after ``seconds``."""
    code = f"import time\nt = time.monotonic() + {seconds}\nwhile time.monotonic() < t: pass\n"
    procs = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(os.cpu_count() or 2)]
    try:
        yield procs
    finally:
        for p in procs:
            p.kill()
            p.wait(timeout=10)


@pytest.fixture(scope="module")
def quiet(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Daemon]:
    root = tmp_path_factory.mktemp("quiet")
    return root, _session(root)


def test_lockstep_dataset_is_bit_identical_beside_a_cpu_hog(
        quiet: tuple[Path, Daemon], tmp_path: Path) -> None:
    quiet_root, quiet_d = quiet
    with cpu_hog(HOG_S) as procs:
        loaded = _session(tmp_path)
        assert all(p.poll() is None for p in procs)  # the hog really ran beside it all along
    assert _digest(tmp_path) == _digest(quiet_root)
    assert loaded.counters.inference_misses == quiet_d.counters.inference_misses == 0
    assert loaded.failsafe_requests_s == quiet_d.failsafe_requests_s


def test_stop_during_cue_calibration_abandons_the_rest_of_the_batch(
        quiet: tuple[Path, Daemon], tmp_path: Path, caplog: Any) -> None:
    """SIGTERM (``request_stop``) while the thresholds are computed: the daemon stops after
    the chunk in progress instead of waiting in a thread for the whole batch."""
    root = tmp_path / "run"
    shutil.copytree(quiet[0], root)
    cfg = _cfg()
    calls: list[int] = []

    async def go() -> Any:
        async with open_daemon(cfg, root) as d:
            assert d.policy.ready and len(d.recorder.buffer) > 200
            inner = d.policy.uncertainties
            loop = asyncio.get_running_loop()

            def counted(x: np.ndarray, max_states: int = 1500) -> np.ndarray:
                calls.append(len(x))
                if len(calls) == 1:  # a SIGTERM arriving while the first chunk is computed
                    loop.call_soon_threadsafe(d.request_stop)
                return inner(x, max_states)

            d.policy.uncertainties = counted  # type: ignore[method-assign]
            return await d.run(lambda dd: dd.calibrate_cues()), d

    with caplog.at_level(logging.WARNING):
        result, d = asyncio.run(go())
    assert result is None and d.stopped
    n_states = len(d.recorder.buffer.training_arrays(kinds=[EpisodeKind.DEMONSTRATION])[0])
    assert n_states > 2 * 64  # the batch had more than two chunks
    assert calls == [64]  # one chunk computed, the rest abandoned
    assert d.thresholds == cfg.cue_levels.initial_thresholds()
