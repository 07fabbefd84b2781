"""``[policy] uncertainty = "ensemble"`` through the whole daemon, in lockstep (~seconds):
two demonstrations → the background trainer fits K members → cue calibration over the
ensemble's spread on the demonstration states → one autonomous rollout flown on the
ensemble mean, its uncertainty and cue recorded per tick."""

from __future__ import annotations

import asyncio
from dataclasses import replace
from pathlib import Path

import numpy as np

from aerolearn.core.types import EpisodeKind, Source
from aerolearn.cues.levels import CueMemory, CueState, step_cue
from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.settings import load_settings
from aerolearn.data.dataset import episode_files, read_episode
from aerolearn.experiments.replay import replay_columns
from aerolearn.experiments.session import Phase, run_phases
from aerolearn.learning.checkpoint import PolicyStore
from aerolearn.learning.ensemble import EnsembleEstimator
from sitl.world.pad import PadConfig
from sitl.world.starts import paper_starts

K = 3


def test_ensemble_session_trains_calibrates_and_flies(tmp_path: Path) -> None:
    cfg = load_settings("configs/sitl.toml")
    cfg = replace(cfg, session=replace(cfg.session, live_status=False),
                  policy=replace(cfg.policy, uncertainty="ensemble", ensemble_members=K))
    st = paper_starts(seed=cfg.session.starts_seed)
    pad = PadConfig(motion="static")
    phases = [Phase("demo", EpisodeKind.DEMONSTRATION, tuple(st.demos[:2]), "demonstrate",
                    controller="human", pad=pad, train_epochs=5, calibrate_cues=True),
              Phase("rollout", EpisodeKind.AUTONOMOUS, tuple(st.rollouts[:1]), "off", pad=pad)]
    seen = {}

    async def session(d):  # type: ignore[no-untyped-def]
        results = await run_phases(d, phases, seed=0)
        seen["thresholds"], seen["estimator"] = d.thresholds, d.policy.estimator
        return results

    async def go():  # type: ignore[no-untyped-def]
        async with open_daemon(cfg, tmp_path) as d:
            return await d.run(session)

    results = asyncio.run(go())
    assert results is not None and all("live" in t for t in results[0].trainings)
    est, th = seen["estimator"], seen["thresholds"]
    assert isinstance(est, EnsembleEstimator) and len(est.members) == K
    assert th != cfg.cue_levels.initial_thresholds()  # calibrated on the ensemble's spread
    ckpt = PolicyStore(tmp_path / "policies", cfg.policy, cfg.features).load(1)
    assert ckpt.estimator == "ensemble" and len(ckpt.ensemble) == K

    cols = read_episode(episode_files(tmp_path / "dataset")[2])
    pol = cols.source == Source.POLICY
    assert pol.sum() > 100
    u = cols.uncertainty[pol].astype(np.float64)
    assert np.isfinite(u).all() and (u > 0).all()
    # What was recorded is the ensemble's spread at the recorded state (deterministic).
    again = EnsembleEstimator(ckpt.ensemble, pin=False).estimate_batch(cols.state[pol])
    np.testing.assert_allclose(u, again.uncertainty, rtol=1e-3, atol=1e-9)
    # `aerolearn replay` replays the ensemble as flown: its mean is the recorded action.
    rep = replay_columns(cols, ckpt)
    assert rep.mode == f"ensemble of {K} members"
    assert rep.uncertainty is not None
    np.testing.assert_allclose(rep.action[pol], cols.policy_mean[pol], rtol=1e-3, atol=1e-5)
    np.testing.assert_allclose(rep.uncertainty[pol], u, rtol=1e-3, atol=1e-9)
    # The LEDs shown are the debounced cue of that uncertainty at the calibrated thresholds.
    mem = CueMemory(shown=CueState(n_leds=th.n_leds))
    leds = []
    for t_s, ui in zip(cols.t_s[pol], u, strict=True):
        mem, cue = step_cue(mem, float(ui), th, float(t_s), cfg.cue_levels.debounce)
        leds.append(cue.leds)
    agree = np.mean(np.asarray(leds) == cols.cue_leds[pol])
    assert agree > 0.95, agree
    assert int(cols.cue_leds[pol].max()) >= 1  # the cue did light: the test sees levels
