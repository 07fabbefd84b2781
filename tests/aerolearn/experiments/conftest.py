"""A finished quick session (v1 and a R.A.I. version) for the uncertainty report's tests."""

from __future__ import annotations

import asyncio
from dataclasses import replace
from pathlib import Path

import pytest

from aerolearn.commands import run_session
from aerolearn.daemon.settings import load_settings
from aerolearn.experiments.experiment import quick_config


@pytest.fixture(scope="session")
def uncertainty_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Data dir of the quick protocol with one rollout (~7 s): dataset/ and policies/."""
    root = tmp_path_factory.mktemp("uncert") / "session"
    cfg = quick_config(load_settings("configs/sitl.toml"))
    cfg = replace(cfg, run=replace(cfg.run, data_dir=str(root)),
                  session=replace(cfg.session, rollouts=1))
    assert asyncio.run(run_session(cfg)) == 0
    return root
