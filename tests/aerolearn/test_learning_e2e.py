"""The paper's static-pad loop through the whole daemon, lockstep SITL, seed 0.

10 simulated demonstrations → 30 epochs → 6 rollouts from unseen starts → 4 episodes with
cue-driven interventions (30-epoch Policy Update after each) → the 6 rollouts again.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.settings import AppConfig, load_settings
from aerolearn.experiments.session import PhaseResult, run_phases, static_protocol, summarise


@pytest.fixture(scope="module")
def session(
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[AppConfig, Path, dict[str, PhaseResult]]:
    root = tmp_path_factory.mktemp("session")
    cfg = load_settings("configs/sitl.toml")
    cfg = replace(cfg, session=replace(cfg.session, live_status=False))

    async def go() -> list[PhaseResult]:
        async with open_daemon(cfg, root) as d:
            res = await d.run(lambda dd: run_phases(dd, static_protocol(cfg), seed=0))
        assert res is not None
        return res

    import asyncio

    results = asyncio.run(go())
    return cfg, root, {r.phase.name: r for r in results}


def _mean_r_cm(res: PhaseResult) -> float:
    return float(np.mean([100 * e.outcome.r_m for e in res.episodes if e.outcome is not None]))


def test_demo_only_policy_lands_from_unseen_starts(session) -> None:  # type: ignore[no-untyped-def]
    _, _, by = session
    rollout = by["rollout"]
    assert len(rollout.episodes) == 6
    assert all(e.outcome is not None and e.outcome.landed for e in rollout.episodes)
    assert _mean_r_cm(rollout) <= 30.0
    assert summarise(by["demo"]).landed_on_pad == 10


def test_interventions_happen_and_do_not_make_landing_worse(session) -> None:  # type: ignore[no-untyped-def]
    _, _, by = session
    inter = by["intervene"]
    assert sum(e.interventions for e in inter.episodes) >= 1
    assert len(inter.trainings) >= 1 and all("live" in t for t in inter.trainings)
    assert _mean_r_cm(by["rai"]) <= _mean_r_cm(by["rollout"])
    before, after = (summarise(by[k]).mean_uncertainty for k in ("rollout", "rai"))
    # Mean MC-dropout uncertainty on the same 6 starts falls after the Policy Updates
    # (measured 1.19× here, 1.19–1.35× over 5 seeds; not the paper's 5×, see README).
    assert after > 0.0 and before > after
    print(
        f"rollout r {_mean_r_cm(by['rollout']):.1f} cm → R.A.I. {_mean_r_cm(by['rai']):.1f} cm;"
        f" uncertainty {before:.5f} → {after:.5f} ({before / after:.2f}×)"
    )
