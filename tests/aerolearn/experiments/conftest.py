"""Shared sessions: a finished quick session (v1 and a R.A.I. version) for the uncertainty
report's tests, and a lockstep runner of hand-made phases for the learning tests."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import pytest

from aerolearn.commands import run_session
from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.settings import load_settings
from aerolearn.experiments.experiment import quick_config
from aerolearn.experiments.session import Phase, PhaseResult, run_phases
from aerolearn.learning.features import FeatureSpec
from sitl.world.starts import StartSets, paper_starts

PhaseRunner = Callable[[Path, FeatureSpec, Callable[[StartSets], list[Phase]]],
                       list[PhaseResult]]


@pytest.fixture(scope="session")
def uncertainty_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Data dir of the quick protocol with one rollout (~7 s): dataset/ and policies/."""
    root = tmp_path_factory.mktemp("uncert") / "session"
    cfg = quick_config(load_settings("configs/sitl.toml"))
    cfg = replace(cfg, run=replace(cfg.run, data_dir=str(root)),
                  session=replace(cfg.session, rollouts=1))
    assert asyncio.run(run_session(cfg)) == 0
    return root


def _run_phases(root: Path, spec: FeatureSpec,
                phases: Callable[[StartSets], list[Phase]]) -> list[PhaseResult]:
    """``phases(paper starts)`` flown in lockstep on ``configs/sitl.toml`` with features
    ``spec``, seed 0, 100 MC passes, 30 s episodes; data under ``root``."""
    cfg = load_settings("configs/sitl.toml")
    cfg = replace(cfg, features=spec, run=replace(cfg.run, data_dir=str(root), seed=0),
                  trainer=replace(cfg.trainer, seed=0),
                  policy=replace(cfg.policy, mc_samples=100),
                  session=replace(cfg.session, live_status=False),
                  link=replace(cfg.link, sim=replace(cfg.link.sim, max_episode_s=30.0)))
    plan = phases(paper_starts(seed=cfg.session.starts_seed))

    async def fly() -> list[PhaseResult] | None:
        async with open_daemon(cfg) as d:
            return await d.run(lambda dd: run_phases(dd, plan, seed=0))

    results = asyncio.run(fly())
    assert results is not None
    return results


@pytest.fixture(scope="session")
def lockstep_phases() -> PhaseRunner:
    """:func:`_run_phases`, for tests that fly their own phase plan."""
    return _run_phases
