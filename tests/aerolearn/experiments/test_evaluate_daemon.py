"""``aerolearn evaluate`` against the whole daemon: the same policy flown from the same starts
by the batched evaluator (truth inputs, deterministic forward pass) and by the daemon in
lockstep SITL (camera, altitude filter, arbiter, envelope, MC-dropout mean of T passes).

The daemon's path has sensing the evaluator leaves out, so the two agree within a
tolerance, not bit for bit: every start lands on the pad in both, and the landing errors
agree per start within 5 cm and on average within 4 cm. Measured (8 starts, lockstep, so
deterministic): daemon 4.6–5.9 cm, evaluator 7.8–8.0 cm, at most 3.3 cm apart, means 5.4
vs 7.8 cm. The evaluator's deterministic forward pass is not the daemon's mean of T
dropout passes; that and the camera account for the few centimetres.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from aerolearn.core.types import EpisodeKind
from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.settings import load_settings
from aerolearn.experiments.evaluate import BatchedFleet, fly, policy_actor
from aerolearn.experiments.session import Phase, run_phases
from aerolearn.learning.checkpoint import Checkpoint, DataSummary, PolicyStore, TrainMetrics
from aerolearn.learning.policy import Model
from aerolearn.learning.training import fit
from sitl.sim import PadConfig, WindConfig
from sitl.world.starts import ring_starts

N_STARTS = 8
PER_START_CM = 5.0  # |r_daemon - r_evaluate| for every start
MEAN_CM = 4.0  # |mean r_daemon - mean r_evaluate|


def _expert(x: np.ndarray) -> np.ndarray:
    """Seek the pad, descend once within 0.3 m (as in test_evaluate.py)."""
    fwd, right, alt = x[:, 0], x[:, 1], x[:, 2]
    d = np.hypot(fwd, right)
    down = np.where(d < 0.3, np.minimum(0.5, 0.4 * alt + 0.1), 0.0)
    return np.stack([np.clip(0.8 * fwd, -1, 1), np.clip(0.8 * right, -1, 1), down,
                     np.zeros_like(d)], axis=1)


def test_evaluate_agrees_with_the_daemon_on_the_same_starts(tmp_path: Path) -> None:
    cfg = load_settings("configs/sitl.toml")
    still = WindConfig(mean_speed_mps=0.0, gust_std_mps=0.0, gust_std_vertical_mps=0.0)
    calm = replace(cfg.link.sim, wind=still, max_episode_s=30.0)
    cfg = replace(cfg, link=replace(cfg.link, sim=calm),
                  session=replace(cfg.session, live_status=False))
    rng = np.random.default_rng(0)
    x = np.stack([rng.uniform(-3, 3, 6000), rng.uniform(-3, 3, 6000),
                  rng.uniform(0.05, 2.5, 6000)], axis=1)
    res = fit(None, x, _expert(x), config=cfg.policy, epochs=15, lr=1e-3, seed=0)
    assert res.weights is not None and res.normaliser is not None
    model = Model(cfg.policy, res.weights, res.normaliser)
    ck = Checkpoint(model, cfg.features, 1, time.time(), DataSummary(6000, 5400, 600, 0),
                    TrainMetrics(epochs=15))
    PolicyStore(tmp_path / "policies", cfg.policy, cfg.features).save(ck)

    starts = tuple(ring_starts(11, N_STARTS))
    pad = PadConfig(motion="static")
    batched = fly(BatchedFleet(calm, list(starts), 0, pad), policy_actor(model, cfg.features),
                  cfg.envelope)

    async def go() -> Any:
        async with open_daemon(cfg, tmp_path) as d:
            assert d.policy.ready
            return await d.run(lambda dd: run_phases(
                dd, [Phase("eval", EpisodeKind.AUTONOMOUS, starts, "off", pad=pad)], seed=0))

    (phase,) = asyncio.run(go())
    daemon = [e.outcome for e in phase.episodes]
    assert len(daemon) == N_STARTS
    r_d = np.array([100.0 * o.r_m for o in daemon if o is not None and o.on_pad])
    r_b = np.array([100.0 * o.r_m for o in batched if o is not None and o.on_pad])
    assert len(r_d) == len(r_b) == N_STARTS, (daemon, batched)
    diff = np.abs(r_d - r_b)
    msg = (f"r daemon {np.round(r_d, 1)} cm, evaluate {np.round(r_b, 1)} cm, |diff| max "
           f"{diff.max():.1f}, mean r {r_d.mean():.1f} vs {r_b.mean():.1f}")
    print(msg)
    assert diff.max() <= PER_START_CM, msg
    assert abs(r_d.mean() - r_b.mean()) <= MEAN_CM, msg
