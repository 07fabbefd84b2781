"""Cue thresholds follow the policy: calibrated on the demonstrations after the first
training, re-placed at the target buzzer rate after each update when configured."""

from __future__ import annotations

import asyncio
from dataclasses import replace
from pathlib import Path

import numpy as np

from aerolearn.core.types import EpisodeKind
from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.settings import load_settings
from aerolearn.experiments.session import run_phases, static_protocol


def test_thresholds_calibrated_then_recalibrated_to_the_target_rate(tmp_path: Path) -> None:
    cfg = load_settings("configs/sitl.toml")
    cfg = replace(
        cfg,
        session=replace(cfg.session, demos=3, rollouts=1, intervention_episodes=1,
                        final_rollouts=False, live_status=False),
        trainer=replace(cfg.trainer, initial_epochs=3, intervention_epochs=2,
                        finetune_epochs=2),
        policy=replace(cfg.policy, mc_samples=200),
        cue_levels=replace(cfg.cue_levels, recalibrate="every", target_buzzer_rate=0.1),
    )
    seen = []

    async def session(d):  # type: ignore[no-untyped-def]
        phases = static_protocol(cfg)
        await run_phases(d, phases[:1], seed=0)
        seen.append(d.thresholds)
        await run_phases(d, phases[1:], seed=0)
        await d.train(2)
        seen.append(d.thresholds)
        x = d.recorder.buffer.recent_states(EpisodeKind.AUTONOMOUS, 3000)
        return d.policy.uncertainties(x, max_states=len(x))

    async def go():  # type: ignore[no-untyped-def]
        async with open_daemon(cfg, tmp_path) as d:
            return await d.run(session)

    u = asyncio.run(go())
    initial = cfg.cue_levels.initial_thresholds()
    calibrated, recalibrated = seen
    assert calibrated != initial and recalibrated != calibrated
    rate = float(np.mean(u > recalibrated.buzzer_threshold))
    assert abs(rate - 0.1) < 0.03, rate
