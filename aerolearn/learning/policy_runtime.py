"""The flying policy and its life cycle: load, estimate, retrain, validate, swap.

:class:`PolicyRuntime` owns the estimator the tick uses (MC dropout, or the deep
ensemble of :mod:`aerolearn.learning.ensemble` per ``[policy] uncertainty``), the versioned policy
store on disk and the background trainer (a worker process). The daemon's ``trainer``
task is :meth:`PolicyRuntime.run`: it takes training requests from a queue, trains off
the event loop, and — only when the new weights are finite and not worse on held-out
samples — saves them as a new version and swaps the estimator between two ticks (one
reference assignment). A failed or rejected training leaves the previous policy flying.
"""

from __future__ import annotations

import asyncio
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

from aerolearn.core.types import EpisodeKind
from aerolearn.learning.checkpoint import Checkpoint, DataSummary, PolicyStore
from aerolearn.learning.ensemble import EnsembleEstimator
from aerolearn.learning.features import FeatureSpec
from aerolearn.learning.policy import PolicyConfig
from aerolearn.learning.trainer import BackgroundTrainer, TrainerConfig
from aerolearn.learning.uncertainty import Estimate, MCDropoutEstimator

if TYPE_CHECKING:
    from aerolearn.data.buffer import ReplayBuffer

log = logging.getLogger("aerolearn.policy")

Estimator = MCDropoutEstimator | EnsembleEstimator


def make_estimator(ckpt: Checkpoint, previous: Estimator | None = None, *,
                   pin: bool = True) -> Estimator:
    """The estimator a checkpoint flies with: its ensemble if it has members (``[policy]
    uncertainty = "ensemble"``), else MC dropout (sharing ``previous``'s mask bank)."""
    if ckpt.members:
        return EnsembleEstimator(ckpt.ensemble, version=ckpt.version, pin=pin)
    if isinstance(previous, MCDropoutEstimator):
        return previous.with_model(ckpt.model, ckpt.version)
    return MCDropoutEstimator(ckpt.model, version=ckpt.version, pin=pin)


class LearningSettings(Protocol):
    """The part of the daemon's settings the runtime reads (the daemon's ``AppConfig``)."""

    @property
    def policy(self) -> PolicyConfig: ...
    @property
    def features(self) -> FeatureSpec: ...
    @property
    def trainer(self) -> TrainerConfig: ...


@dataclass(frozen=True)
class TrainingReport:
    """What one training request gave."""

    accepted: bool
    reason: str
    version: int
    epochs: int
    n_samples: int
    wall_s: float
    loss_first: float = math.nan
    loss_last: float = math.nan
    val_loss: float = math.nan

    def __str__(self) -> str:
        verdict = f"v{self.version} live" if self.accepted else f"rejected ({self.reason})"
        return (f"trained {self.epochs} epochs on {self.n_samples} samples in "
                f"{self.wall_s:.1f} s: loss {self.loss_first:.4f} → {self.loss_last:.4f}, "
                f"val {self.val_loss:.4f}; {verdict}")


class PolicyRuntime:
    """Estimator + store + trainer (see module docstring)."""

    def __init__(self, cfg: LearningSettings, store_dir: str | Path) -> None:
        self.cfg = cfg
        self.store = PolicyStore(store_dir, cfg.policy, cfg.features)
        self.trainer_cfg: TrainerConfig = cfg.trainer
        self.checkpoint: Checkpoint | None = None
        self.estimator: Estimator | None = None
        self._trainer: BackgroundTrainer | None = None
        self._requests: asyncio.Queue[tuple[ReplayBuffer, int, asyncio.Future[TrainingReport]]]
        self._requests = asyncio.Queue()
        self._trainings = 0
        self.reports: list[TrainingReport] = []
        self.training = False  # a training run is in progress (status line)

    @property
    def ready(self) -> bool:
        return self.estimator is not None

    @property
    def version(self) -> int:
        return self.checkpoint.version if self.checkpoint is not None else -1

    async def start(self) -> None:
        """Load the newest good policy (refusing bad ones) and warm up the trainer."""
        scan = await asyncio.to_thread(self.store.latest_good)
        for r in scan.refused:
            log.warning("refused stored policy v%d: %s", r.version, r.reason)
        if scan.checkpoint is not None:
            self._swap(scan.checkpoint)
            log.info("flying stored policy v%d", scan.checkpoint.version)
        self._trainer = BackgroundTrainer(self.trainer_cfg, policy=self.cfg.policy,
                                          features=self.cfg.features)
        await self._trainer.__aenter__()

    def estimate(self, x: tuple[float, ...]) -> Estimate:
        est = self.estimator
        if est is None:
            raise RuntimeError("no policy yet")
        return est.estimate(x)

    async def refresh_masks(self) -> None:
        """New MC-dropout mask bank, drawn off the loop (called between episodes): the MC
        noise is frozen within an episode, fresh across episodes (an ensemble: nothing)."""
        est = self.estimator
        if est is not None:
            await asyncio.to_thread(est.refresh_masks)

    def _swap(self, ckpt: Checkpoint) -> None:
        self.estimator = make_estimator(ckpt, self.estimator)
        self.checkpoint = ckpt

    async def train_now(self, buffer: ReplayBuffer, epochs: int) -> TrainingReport:
        """Queue a training run on ``buffer``'s human samples and wait for its verdict."""
        fut: asyncio.Future[TrainingReport] = asyncio.get_running_loop().create_future()
        self._requests.put_nowait((buffer, epochs, fut))
        return await fut

    async def run(self) -> None:
        """The daemon's trainer task."""
        while True:
            buffer, epochs, fut = await self._requests.get()
            self.training = True
            try:
                report = await self._train(buffer, epochs)
            except Exception as exc:  # never into the daemon: keep the old policy
                log.error("training failed: %s", exc)
                report = TrainingReport(False, f"error: {exc}", self.version, epochs, 0, 0.0)
            finally:
                self.training = False
            self.reports.append(report)
            if not fut.done():
                fut.set_result(report)

    async def _train(self, buffer: ReplayBuffer, epochs: int) -> TrainingReport:
        assert self._trainer is not None, "PolicyRuntime.start() not called"
        x, y = buffer.training_arrays(pad_frame=self.cfg.features.pad_frame)
        if len(x) < 2 * self.trainer_cfg.batch_size:
            why = f"only {len(x)} human samples"
            if self.cfg.features.pad_frame and buffer.human_count > len(x):
                why += (f" with a pad-velocity estimate (of {buffer.human_count}; data "
                        "recorded before dataset format 3 has none, and command_frame = "
                        "'pad' trains on it)")
            return TrainingReport(False, why, self.version, epochs, len(x), 0.0)
        init = self.checkpoint.model if self.checkpoint is not None else None
        init_members = self.checkpoint.members if self.checkpoint is not None else ()
        self._trainings += 1
        seed = self.trainer_cfg.seed + 7919 * self._trainings
        n_demo = len(buffer.training_arrays(kinds=[EpisodeKind.DEMONSTRATION],
                                            pad_frame=self.cfg.features.pad_frame)[0])
        data = DataSummary(n_samples=len(x), n_demonstration=n_demo,
                           n_intervention=len(x) - n_demo, n_episodes=len(buffer.episodes()))
        out = await self._trainer.train(x, y, init=init, init_members=init_members,
                                        epochs=epochs, seed=seed, data=data)
        m = out.metrics
        if not out.accepted or out.checkpoint is None:
            return TrainingReport(False, out.reason, self.version, epochs, len(x), out.wall_s,
                                  m.train_loss_first, m.train_loss_last, m.val_loss)
        version = await asyncio.to_thread(self.store.save, out.checkpoint)
        ckpt = await asyncio.to_thread(self.store.load, version)
        self._swap(ckpt)
        return TrainingReport(True, out.reason, version, epochs, len(x), out.wall_s,
                              m.train_loss_first, m.train_loss_last, m.val_loss)

    def uncertainties(self, states: np.ndarray, max_states: int = 1500) -> np.ndarray:
        """The current estimator's uncertainty on (a subsample of) ``states``."""
        if self.estimator is None or len(states) == 0:
            return np.empty(0)
        step = max(1, len(states) // max_states)
        return self.estimator.estimate_batch(states[::step]).uncertainty

    async def aclose(self) -> None:
        if self._trainer is not None:
            trainer, self._trainer = self._trainer, None
            await trainer.__aexit__(None, None, None)
