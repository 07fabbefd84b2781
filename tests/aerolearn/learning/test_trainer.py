"""The background trainer: refreshes in a worker process, failures come back as verdicts."""

import asyncio
import os
import signal

import numpy as np
import pytest

from aerolearn.learning.checkpoint import DataSummary
from aerolearn.learning.features import FeatureSpec
from aerolearn.learning.trainer import BackgroundTrainer, TrainerConfig


def _data(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    pad = rng.uniform(-2, 2, size=(n, 2))
    yaw = rng.uniform(-0.5, 0.5, size=n)
    x = np.column_stack([pad, np.sin(yaw), np.cos(yaw), rng.uniform(0.5, 3.0, n)])
    y = np.column_stack([np.tanh(0.6 * pad[:, 0]), np.tanh(0.6 * pad[:, 1]),
                         0.3 * np.ones(n), -0.5 * yaw]) + 0.02 * rng.normal(size=(n, 4))
    return x, y


async def test_refreshes_twice_on_one_worker_and_failures_keep_previous_weights() -> None:
    x, y = _data(1200, 0)
    cfg = TrainerConfig(initial_epochs=4, finetune_epochs=2, timeout_s=60)
    async with BackgroundTrainer(cfg, features=FeatureSpec("sincos")) as tr:
        pid = tr.worker_pid
        first = await tr.train(x, y, seed=1, data=DataSummary(1200, 1200, 0, 10))
        assert first.accepted and first.checkpoint is not None, first.reason
        m = first.metrics
        assert m.epochs == 4 and m.train_loss_last < m.train_loss_first
        assert first.checkpoint.version == 0 and first.checkpoint.data.n_episodes == 10
        prev = first.checkpoint.model
        snapshot = [w.copy() for w, _ in prev.weights.layers]

        x2, y2 = _data(300, 1)
        second = await tr.train(np.vstack([x, x2]), np.vstack([y, y2]), init=prev, seed=2)
        assert second.accepted, second.reason
        assert second.metrics.epochs == 2 and np.isfinite(second.metrics.val_loss_previous)
        assert second.checkpoint.model.normaliser == prev.normaliser

        y_nan = y.copy()
        y_nan[5, 0] = np.nan
        nan_out = await tr.train(x, y_nan, init=prev, seed=3)
        assert not nan_out.accepted and nan_out.checkpoint is None and "NaN" in nan_out.reason

        boom = await tr.train(x, y[:, :3], init=prev, seed=4)  # raises inside the worker
        assert not boom.accepted and "trainer error: ValueError" in boom.reason

        third = await tr.train(x, y, init=prev, epochs=1, seed=5)
        assert third.accepted, third.reason
        assert tr.worker_pid == pid and tr.restarts == 0  # same worker throughout
        assert all(np.array_equal(w, s) for (w, _), s in zip(prev.weights.layers, snapshot,
                                                             strict=True))


async def test_wrong_width_is_refused_before_the_worker() -> None:
    x, y = _data(200, 2)
    tr = BackgroundTrainer(TrainerConfig(), features=FeatureSpec("raw"))  # no worker needed
    out = await tr.train(x, y)
    await tr.aclose()
    assert not out.accepted and "needs 4 columns" in out.reason and tr.worker_pid is None


async def test_killed_hung_or_cancelled_worker_is_replaced() -> None:
    x, y = _data(2000, 3)
    cfg = TrainerConfig(timeout_s=3.0, finetune_epochs=1)
    async with BackgroundTrainer(cfg, features=FeatureSpec("sincos")) as tr:
        # killed mid-job
        task = asyncio.create_task(tr.train(x, y, epochs=10_000))
        await asyncio.sleep(0.5)
        os.kill(tr.worker_pid, signal.SIGKILL)
        died = await task
        assert not died.accepted and "died" in died.reason and tr.restarts == 1
        # hung (far longer than timeout_s)
        hung = await tr.train(x, y, epochs=10_000)
        assert not hung.accepted and "timed out" in hung.reason and tr.restarts == 2
        # cancelled by the caller
        task = asyncio.create_task(tr.train(x, y, epochs=10_000))
        await asyncio.sleep(0.5)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        # and the trainer still works afterwards
        ok = await tr.train(x, y, epochs=1)
        assert ok.accepted, ok.reason
        assert tr.restarts == 3
