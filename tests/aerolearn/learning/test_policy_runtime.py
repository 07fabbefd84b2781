"""The flying policy's life cycle: bad checkpoints refused, failed training changes nothing."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from aerolearn.core.types import EpisodeKind, Sample, Source
from aerolearn.daemon.settings import AppConfig, load_settings
from aerolearn.data.buffer import ReplayBuffer
from aerolearn.learning.features import FeatureSpec
from aerolearn.learning.policy_runtime import PolicyRuntime


def _cfg() -> AppConfig:
    cfg = load_settings("configs/sitl.toml")
    return replace(cfg, trainer=replace(cfg.trainer, initial_epochs=3, finetune_epochs=2),
                   policy=replace(cfg.policy, mc_samples=64),
                   features=FeatureSpec("sincos"))  # 5 inputs, as the synthetic data below


def _buffer(n: int, action_scale: float = 1.0, seed: int = 0) -> ReplayBuffer:
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(5)
    for i in range(n):
        x = rng.normal(size=5)
        a = tuple(float(v) for v in action_scale * np.tanh(x[:4]))
        buf.append(Sample(t_s=0.02 * i, episode_index=0, frame_index=i,
                          kind=EpisodeKind.DEMONSTRATION, source=Source.HUMAN,
                          state=tuple(float(v) for v in x), action=a, human_action=a))
    return buf


async def _train(rt: PolicyRuntime, buf: ReplayBuffer, epochs: int):
    import asyncio

    task = asyncio.create_task(rt.run())
    try:
        return await rt.train_now(buf, epochs)
    finally:
        task.cancel()


async def test_failed_training_keeps_the_flying_policy(tmp_path: Path) -> None:
    rt = PolicyRuntime(_cfg(), tmp_path / "policies")
    await rt.start()
    try:
        first = await _train(rt, _buffer(600), 3)
        assert first.accepted and rt.version == first.version == 1
        flying = rt.estimator
        x = (0.1, -0.2, 0.0, 1.0, 1.2)
        before = flying.estimate(x)
        # Human actions of 1e30: finite in the buffer, but the loss blows up.
        bad = await _train(rt, _buffer(600, action_scale=1e30, seed=1), 2)
        assert not bad.accepted
        assert rt.version == 1 and rt.estimator is flying
        assert rt.estimate(x).mean == before.mean
        assert rt.store.versions() == [1]
    finally:
        await rt.aclose()


async def test_corrupt_newest_checkpoint_is_refused_and_last_good_kept(tmp_path: Path) -> None:
    store = tmp_path / "policies"
    rt = PolicyRuntime(_cfg(), store)
    await rt.start()
    try:
        assert (await _train(rt, _buffer(600), 3)).accepted
        assert (await _train(rt, _buffer(600, seed=2), 2)).accepted
    finally:
        await rt.aclose()
    weights = next((store / "v000002").glob("*.safetensors"))
    raw = bytearray(weights.read_bytes())
    raw[len(raw) // 2] ^= 0xFF  # one flipped byte
    weights.write_bytes(bytes(raw))

    again = PolicyRuntime(_cfg(), store)
    await again.start()
    try:
        assert again.ready and again.version == 1
        refused = again.store.latest_good().refused
        assert [r.version for r in refused] == [2] and refused[0].reason
        est = again.estimate((0.0, 0.0, 0.0, 1.0, 1.0))
        assert all(math.isfinite(v) for v in est.mean)
    finally:
        await again.aclose()
