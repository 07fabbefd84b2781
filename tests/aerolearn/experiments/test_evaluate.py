"""Monte-Carlo evaluation: the batched fleet flies what the serial fleet flies, and lands."""

from __future__ import annotations

import asyncio
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from aerolearn.control import BASELINES
from aerolearn.core.types import EpisodeKind
from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.envelope import EnvelopeConfig
from aerolearn.daemon.settings import load_settings
from aerolearn.experiments.evaluate import (
    BatchedFleet,
    ScalarFleet,
    baseline_actor,
    fly,
    policy_actor,
    policy_inputs,
    summarise,
)
from aerolearn.experiments.session import Phase, run_phases
from aerolearn.learning.checkpoint import Checkpoint, DataSummary, PolicyStore, TrainMetrics
from aerolearn.learning.features import FeatureSpec, state_vector
from aerolearn.learning.policy import Model, PolicyConfig
from aerolearn.learning.training import fit
from sitl.sim import PadConfig, SimConfig, WindConfig
from sitl.world.starts import ring_starts

CALM = SimConfig(wind=WindConfig(mean_speed_mps=0.0, gust_std_mps=0.0,
                                 gust_std_vertical_mps=0.0), max_episode_s=30.0)
STATIC = PadConfig(motion="static")


def expert(x: np.ndarray) -> np.ndarray:
    """A simple landing law over (pad x fwd, pad y right, altitude): seek, then descend."""
    fwd, right, alt = x[:, 0], x[:, 1], x[:, 2]
    d = np.hypot(fwd, right)
    down = np.where(d < 0.3, np.minimum(0.5, 0.4 * alt + 0.1), 0.0)
    return np.stack([np.clip(0.8 * fwd, -1, 1), np.clip(0.8 * right, -1, 1), down,
                     np.zeros_like(d)], axis=1)


@pytest.fixture(scope="module")
def model() -> Model:
    rng = np.random.default_rng(0)
    x = np.stack([rng.uniform(-3, 3, 6000), rng.uniform(-3, 3, 6000),
                  rng.uniform(0.05, 2.5, 6000)], axis=1)
    cfg = PolicyConfig()
    res = fit(None, x, expert(x), config=cfg, epochs=15, lr=1e-3, seed=0)
    assert res.finite and res.weights is not None and res.normaliser is not None
    return Model(cfg, res.weights, res.normaliser)


def test_policy_inputs_match_the_daemons_state_vector() -> None:
    fleet = BatchedFleet(CALM, ring_starts(3, 5), 0, STATIC)
    obs = fleet.observe()
    for enc in ("none", "sincos", "raw"):
        spec = FeatureSpec(yaw_encoding=enc)  # type: ignore[arg-type]
        rows = policy_inputs(obs, spec)
        for i in range(5):
            ref = state_vector(obs.pad_rel_heading_m[i], obs.yaw_rad[i], obs.altitude_m[i], spec)
            np.testing.assert_allclose(rows[i], ref, rtol=0, atol=1e-12)


def test_velocity_inputs_agree_between_the_batched_and_serial_fleets() -> None:
    """On a moving pad after 1 s of flight: both fleets give the pad's true velocity and the
    same velocity inputs (the pad-relative ones = pad velocity − vehicle velocity)."""
    moving = PadConfig(motion="line", speed_mps=0.5, heading_rad=0.7)
    starts = ring_starts(5, 4)
    spec = FeatureSpec(velocity="both")
    fleets = (BatchedFleet(CALM, starts, 0, moving), ScalarFleet(CALM, starts, 0, moving))
    for f in fleets:
        for _ in range(50):
            f.command(np.tile([0.5, 0.2, 0.1, 0.0], (4, 1)))
            f.step(0.02)
    b, s = (f.observe() for f in fleets)
    assert b.pad_vel_ned_mps is not None
    np.testing.assert_allclose(b.pad_vel_ned_mps, [[0.5 * math.cos(0.7), 0.5 * math.sin(0.7)]] * 4)
    xb, xs = policy_inputs(b, spec), policy_inputs(s, spec)
    np.testing.assert_allclose(xb, xs, atol=1e-6)
    assert np.abs(xb[:, 3]).max() > 0.1  # the vehicles really move
    for i in range(4):
        ref = state_vector(b.pad_rel_heading_m[i], b.yaw_rad[i], b.altitude_m[i], spec,
                           b.vel_ned_mps[i], b.pad_vel_ned_mps[i])
        np.testing.assert_allclose(xb[i], ref, atol=1e-12)


@pytest.mark.parametrize("who", ["policy", "pid"])
def test_batched_outcomes_agree_with_the_serial_path(model: Model, who: str) -> None:
    """Same starts, same actor, same envelope: outcomes equal to 1e-6 m (rounding only)."""
    starts = ring_starts(11, 6)
    env = EnvelopeConfig()

    def actor(n: int):  # type: ignore[no-untyped-def]
        return (policy_actor(model, FeatureSpec()) if who == "policy"
                else baseline_actor(BASELINES["pid"], n))

    batched = fly(BatchedFleet(CALM, starts, 0, STATIC), actor(6), env)
    serial = fly(ScalarFleet(CALM, starts, 0, STATIC), actor(6), env)
    assert all(o is not None for o in batched)
    for b, s in zip(batched, serial, strict=True):
        assert b is not None and s is not None
        assert (b.reason, b.landed, b.on_pad) == (s.reason, s.landed, s.on_pad)
        assert b.x_m == pytest.approx(s.x_m, abs=1e-6) and b.y_m == pytest.approx(s.y_m, abs=1e-6)
        assert b.duration_s == pytest.approx(s.duration_s, abs=1e-9)


def test_the_policy_and_the_baselines_land_from_many_starts(model: Model) -> None:
    starts = ring_starts(5, 32)
    for name, make in (("policy", lambda n: policy_actor(model, FeatureSpec())),
                       ("lqr", lambda n: baseline_actor(BASELINES["lqr"], n))):
        s = summarise(name, fly(BatchedFleet(CALM, starts, 2, STATIC), make(32),
                                EnvelopeConfig()), 0.0)
        assert s.n == 32 and s.on_pad >= 30, s
        assert math.isfinite(s.mean_r_cm) and s.mean_r_cm < 15.0, s


def test_the_vectorised_envelope_equals_the_daemons(model: Model) -> None:
    from aerolearn.experiments.evaluate import Observations, enveloped, enveloped_serial

    rng = np.random.default_rng(4)
    n = 4000
    pos = np.stack([rng.uniform(-8, 8, n), rng.uniform(-8, 8, n), rng.uniform(-7, 0, n)], 1)
    alt = np.where(rng.random(n) < 0.05, np.nan, -pos[:, 2] + rng.uniform(-0.2, 0.2, n))
    obs = Observations(0.0, np.zeros((n, 3)), rng.uniform(-4, 4, n), alt, pos,
                       rng.normal(0, 1, (n, 3)))
    cmd = rng.normal(0, 1.5, (n, 4))
    cmd[rng.random(n) < 0.03, rng.integers(0, 4)] = np.nan
    for cfg in (EnvelopeConfig(), EnvelopeConfig(descend_outside_fence=True, home_north_m=1.0)):
        np.testing.assert_allclose(enveloped(cmd, obs, cfg), enveloped_serial(cmd, obs, cfg),
                                   rtol=0, atol=1e-12)


def test_evaluate_agrees_with_the_daemon_on_the_same_starts(model: Model,
                                                            tmp_path: Path) -> None:
    """The whole daemon (lockstep SITL: camera, altitude filter, arbiter, envelope, the
    mean of T dropout passes) and the evaluator (truth inputs, deterministic forward pass)
    fly the same policy from the same starts. They agree within a tolerance, not bit for
    bit: every start lands on the pad in both, the landing errors within 5 cm per start and
    4 cm on average. Measured (lockstep, so deterministic): daemon 4.6–5.9 cm, evaluator
    7.8–8.0 cm, at most 3.3 cm apart; the dropout mean and the camera account for it."""
    cfg = load_settings("configs/sitl.toml")
    still = WindConfig(mean_speed_mps=0.0, gust_std_mps=0.0, gust_std_vertical_mps=0.0)
    calm = replace(cfg.link.sim, wind=still, max_episode_s=30.0)
    cfg = replace(cfg, link=replace(cfg.link, sim=calm),
                  session=replace(cfg.session, live_status=False))
    ck = Checkpoint(model, cfg.features, 1, time.time(), DataSummary(6000, 5400, 600, 0),
                    TrainMetrics(epochs=15))
    PolicyStore(tmp_path / "policies", cfg.policy, cfg.features).save(ck)

    starts = tuple(ring_starts(11, 8))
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
    assert len(daemon) == 8
    r_d = np.array([100.0 * o.r_m for o in daemon if o is not None and o.on_pad])
    r_b = np.array([100.0 * o.r_m for o in batched if o is not None and o.on_pad])
    assert len(r_d) == len(r_b) == 8, (daemon, batched)
    diff = np.abs(r_d - r_b)
    msg = (f"r daemon {np.round(r_d, 1)} cm, evaluate {np.round(r_b, 1)} cm, |diff| max "
           f"{diff.max():.1f}, mean r {r_d.mean():.1f} vs {r_b.mean():.1f}")
    print(msg)
    assert diff.max() <= 5.0, msg
    assert abs(r_d.mean() - r_b.mean()) <= 4.0, msg
