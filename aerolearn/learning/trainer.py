"""Background trainer: :func:`aerolearn.learning.training.fit` in a persistent worker process.

Why a process, not a thread: the training loop is Python-level (one optimiser step per
64-sample batch), so a thread would hold the GIL for most of every 5 ms switch interval and
wreck the 50 Hz tick's p99 ≤ 2 ms budget (docs/design.md §8). One worker, started with the
``spawn`` context (no forked copy of the event loop, its sockets or its threads), one torch
thread and one BLAS thread inside (environment set for the child at start), optionally
niced. It is warmed at start — torch imported and a tiny fit run — so the first refresh
does not pay that cost.

:meth:`BackgroundTrainer.train` ships (X, Y, previous model) to the worker, which fits and
then validates against the previous model on the held-out split; only an accepted result
becomes a :class:`~aerolearn.learning.checkpoint.Checkpoint` (version 0: unsaved — the caller saves
it to its :class:`~aerolearn.learning.checkpoint.PolicyStore`). Every failure — worker exception,
NaN data or loss, worse weights, worker death, timeout — comes back as
``accepted=False`` with the reason; nothing raises into the daemon except cancellation.
A dead, hung or cancelled worker is killed and a fresh one spawned (it warms up while the
caller carries on; the next ``train`` waits for it).

With ``[policy] uncertainty = "ensemble"`` the worker fits K = ``ensemble_members`` members
in the same job: member k from the previous policy's member k (or fresh), on the same data
with the same recipe, seed ``seed + 104729 k`` (member 0 is exactly the MC-dropout path's
fit, as the uncertainty report's ensemble). The validation gate judges member 0 against
the previous member 0, as for a single policy; every member must be finite.

As always with ``spawn``, the program's main module must be import-safe (its work under
``if __name__ == "__main__":``); the worker re-imports it.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures import wait as futures_wait
from contextlib import contextmanager
from dataclasses import dataclass
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from typing import Any

import numpy as np
from numpy.typing import NDArray

from aerolearn.core.config import check_cpus, check_positive, check_range
from aerolearn.core.errors import ConfigError, TrainerError
from aerolearn.core.realtime import set_cpus
from aerolearn.learning.checkpoint import Checkpoint, DataSummary, TrainMetrics
from aerolearn.learning.features import FeatureSpec
from aerolearn.learning.policy import Model, PolicyConfig
from aerolearn.learning.training import FitResult, Verdict, fit, validate

_THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


@dataclass(frozen=True, slots=True)
class TrainerConfig:
    """[trainer] section: epochs, optimiser, validation and worker limits."""

    initial_epochs: int = 30
    # After each static-pad intervention episode: Algorithm 1's Policy Update runs to the
    # same n_max = 30 as on the demonstrations (the paper gives 10 epochs only for the
    # moving-pad adaptation, ``finetune_epochs``). Measured (README): 10 epochs leave the
    # bent-by-corrections network unconsolidated and the MC-dropout spread ~flat.
    intervention_epochs: int = 30
    finetune_epochs: int = 10
    batch_size: int = 64
    lr: float = 1e-4
    weight_decay: float = 0.0
    val_fraction: float = 0.1
    tolerance: float = 0.1  # accept if val loss ≤ previous × (1 + tolerance)
    refit_normaliser: bool = False
    # Lower bound on each output's normalisation scale (physical units: m/s, m/s, m/s,
    # rad/s), 10 % of the default gamepad full scale. See Normaliser.fit.
    out_std_floor: tuple[float, ...] = (0.1, 0.1, 0.05, 0.08)
    timeout_s: float = 120.0  # one train() round trip
    start_timeout_s: float = 120.0  # worker spawn + warm-up
    worker_nice: int = 0  # added niceness of the worker (0 = same priority)
    worker_cpus: tuple[int, ...] = ()  # pin the worker to these CPUs (empty: all)
    seed: int = 0

    def __post_init__(self) -> None:
        check_range("initial_epochs", self.initial_epochs, 1, 100_000)
        if len(self.out_std_floor) != 4:
            raise ConfigError("out_std_floor", f"needs 4 entries (forward, right, down, yaw "
                              f"rate), got {len(self.out_std_floor)}", value=self.out_std_floor)
        for i, v in enumerate(self.out_std_floor):
            check_positive(f"out_std_floor[{i}]", v)
        check_range("finetune_epochs", self.finetune_epochs, 1, 100_000)
        check_range("intervention_epochs", self.intervention_epochs, 1, 100_000)
        check_range("batch_size", self.batch_size, 1, 1_000_000)
        check_range("lr", self.lr, 1e-7, 1.0, "Adam learning rate; the paper's is 1e-4")
        check_range("weight_decay", self.weight_decay, 0.0, 1.0)
        check_range("val_fraction", self.val_fraction, 0.01, 0.5,
                    "the validation gate needs held-out samples")
        check_range("tolerance", self.tolerance, 0.0, 1.0,
                    "accepts val loss up to (1 + tolerance) × the last; 1 already allows "
                    "doubling, more disables the gate")
        check_range("timeout_s", self.timeout_s, 1.0, 3600.0, "s for one training")
        check_range("start_timeout_s", self.start_timeout_s, 1.0, 600.0,
                    "s to spawn and warm up the worker")
        check_range("worker_nice", self.worker_nice, 0, 19)
        check_cpus("worker_cpus", self.worker_cpus)
        check_range("seed", self.seed, 0, None, "seeds are non-negative")


@dataclass(frozen=True, slots=True)
class TrainOutcome:
    """Result of one refresh. ``checkpoint`` is set only when accepted (version 0, unsaved)."""

    accepted: bool
    checkpoint: Checkpoint | None
    reason: str
    metrics: TrainMetrics
    wall_s: float


@dataclass(frozen=True, slots=True)
class _Job:
    x: NDArray[Any]
    y: NDArray[Any]
    init: Model | None
    policy: PolicyConfig
    cfg: TrainerConfig
    epochs: int
    seed: int
    init_members: tuple[Model, ...] = ()  # the previous ensemble's members 1…K-1


@dataclass(frozen=True, slots=True)
class _Reply:
    fit: FitResult | None
    verdict: Verdict | None
    error: str
    members: tuple[Model, ...] = ()  # ensemble members 1…K-1 (fitted after member 0)

MEMBER_SEED_STRIDE = 104729  # as aerolearn.experiments.uncertainty_data.train_ensemble


# ---- worker side -----------------------------------------------------------------------

def _fit_member(job: _Job, init: Model | None, k: int) -> FitResult:
    return fit(
        init, job.x, job.y, config=job.policy, epochs=job.epochs,
        batch_size=job.cfg.batch_size, lr=job.cfg.lr, seed=job.seed + MEMBER_SEED_STRIDE * k,
        val_fraction=job.cfg.val_fraction, weight_decay=job.cfg.weight_decay,
        refit_normaliser=job.cfg.refit_normaliser, out_std_floor=job.cfg.out_std_floor,
    )


def _fit_members(job: _Job) -> tuple[tuple[Model, ...], str]:
    """Members 1…K-1 of an ensemble job (none for MC dropout); a reason if one failed."""
    if job.policy.uncertainty != "ensemble":
        return (), ""
    k_total = job.policy.ensemble_members
    inits = job.init_members if len(job.init_members) == k_total - 1 else (None,) * (k_total - 1)
    out = []
    for k, init in enumerate(inits, start=1):
        res = _fit_member(job, init, k)
        if not res.finite:
            return (), f"ensemble member {k}: {res.reason}"
        out.append(res.model)
    return tuple(out), ""


def _run_job(job: _Job) -> _Reply:
    try:
        res = _fit_member(job, job.init, 0)
        if not res.finite:
            return _Reply(res, None, "")
        idx = res.val_index if len(res.val_index) else np.arange(len(job.x))
        verdict = validate(res.model, job.init, job.x[idx], job.y[idx], job.cfg.tolerance)
        if not verdict.accepted:
            return _Reply(res, verdict, "")
        members, failed = _fit_members(job)
        if failed:
            return _Reply(None, None, failed)
        return _Reply(res, verdict, "", members)
    except Exception as exc:  # reported to the parent, the worker lives on
        return _Reply(None, None, f"{type(exc).__name__}: {exc}")


def _warm_up() -> None:
    """Import torch and exercise fit/validate once, so the first real job runs warm."""
    rng = np.random.default_rng(0)
    x = rng.normal(size=(256, 5))
    _run_job(_Job(x, np.tanh(x[:, :4]), None, PolicyConfig(), TrainerConfig(), 1, 0))


def _worker_main(conn: Connection, nice: int, cpus: tuple[int, ...] = ()) -> None:
    """Entry point of the worker process: warm up, then serve jobs until EOF or None."""
    import torch

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's; it ends us
    if nice:
        os.nice(nice)
    if cpus:
        set_cpus(cpus)
    torch.set_num_threads(1)
    _warm_up()
    conn.send(("ready", os.getpid()))
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        conn.send(_run_job(job))


# ---- parent side -----------------------------------------------------------------------

@contextmanager
def _single_thread_env() -> Iterator[None]:
    """Set thread-count variables to 1 while a child is spawned (it inherits environ)."""
    saved = {k: os.environ.get(k) for k in _THREAD_ENV}
    os.environ.update({k: "1" for k in _THREAD_ENV})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _nan_metrics(epochs: int, seed: int) -> TrainMetrics:
    return TrainMetrics(epochs=epochs, seed=seed)


def _metrics(res: FitResult, verdict: Verdict | None, epochs: int, seed: int) -> TrainMetrics:
    losses = res.train_loss_per_epoch
    return TrainMetrics(
        epochs=epochs,
        train_loss_first=losses[0] if losses else math.nan,
        train_loss_last=losses[-1] if losses else math.nan,
        val_loss=verdict.val_loss_new if verdict else res.val_loss,
        val_loss_previous=verdict.val_loss_old if verdict else math.nan,
        n_train=res.n_train,
        n_val=len(res.val_index),
        fit_wall_s=res.wall_s,
        seed=seed,
    )


class BackgroundTrainer:
    """Async shell over one training worker process; see the module docstring.

    Blocking calls (spawn, pipe reads, joins) run on the trainer's own two-thread pool.
    A pipe read in flight is tracked, so a worker is only closed after that read returned.
    """

    def __init__(
        self,
        cfg: TrainerConfig = TrainerConfig(),  # noqa: B008 - frozen, immutable default
        *,
        policy: PolicyConfig = PolicyConfig(),  # noqa: B008
        features: FeatureSpec = FeatureSpec(),  # noqa: B008
    ) -> None:
        self.cfg, self.policy, self.features = cfg, policy, features
        self._pool = ThreadPoolExecutor(max_workers=2, thread_name_prefix="aerolearn-trainer")
        self._proc: BaseProcess | None = None
        self._conn: Connection | None = None
        self._inflight: Future[Any] | None = None
        self._ready = False
        self._broken = False  # killed on cancellation; reaped and respawned by the next train
        self._lock = asyncio.Lock()
        self.restarts = 0

    @property
    def worker_pid(self) -> int | None:
        return self._proc.pid if self._proc is not None else None

    async def __aenter__(self) -> BackgroundTrainer:
        await self._call(self._spawn)
        try:
            await self._wait_ready()
        except (TimeoutError, EOFError, OSError, RuntimeError) as exc:
            await self.aclose()
            raise TrainerError(f"training worker did not start: {exc!r}") from exc
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    def _call(self, fn: Callable[..., Any], *args: Any, inflight: bool = False) -> Any:
        cf = self._pool.submit(fn, *args)
        if inflight:
            self._inflight = cf
        return asyncio.wrap_future(cf)

    def _spawn(self) -> None:
        ctx = multiprocessing.get_context("spawn")
        parent, child = ctx.Pipe(duplex=True)
        proc = ctx.Process(
            target=_worker_main, args=(child, self.cfg.worker_nice, self.cfg.worker_cpus),
            name="aerolearn-trainer", daemon=True,
        )
        with _single_thread_env():
            proc.start()
        child.close()
        self._proc, self._conn, self._ready, self._broken = proc, parent, False, False

    def _reap(self) -> None:
        """Kill the worker, wait for any pipe read in flight to end, close the pipe."""
        proc, conn, inflight = self._proc, self._conn, self._inflight
        self._proc, self._conn, self._inflight, self._ready = None, None, None, False
        if proc is not None:
            if proc.is_alive():
                proc.kill()
            proc.join(timeout=5.0)
        if inflight is not None:
            futures_wait([inflight], timeout=5.0)
        if conn is not None:
            conn.close()

    async def _restart(self) -> None:
        self.restarts += 1
        await self._call(self._reap)
        await self._call(self._spawn)

    async def _wait_ready(self) -> None:
        if self._ready:
            return
        conn = self._conn
        if conn is None:
            raise RuntimeError("trainer worker not started")
        async with asyncio.timeout(self.cfg.start_timeout_s):
            msg = await self._call(conn.recv, inflight=True)
        if not (isinstance(msg, tuple) and msg[0] == "ready"):
            raise RuntimeError(f"trainer worker sent {msg!r} instead of ready")
        self._ready = True

    @staticmethod
    def _roundtrip(conn: Connection, job: _Job) -> _Reply:
        conn.send(job)
        reply = conn.recv()
        if not isinstance(reply, _Reply):
            raise RuntimeError(f"trainer worker sent {reply!r}")
        return reply

    async def train(
        self,
        x: NDArray[Any],
        y: NDArray[Any],
        *,
        init: Model | None = None,
        init_members: tuple[Model, ...] = (),
        epochs: int | None = None,
        seed: int | None = None,
        data: DataSummary | None = None,
    ) -> TrainOutcome:
        """Fit (from ``init`` or fresh), validate, and report; never raises but on cancel."""
        t0 = time.perf_counter()
        n_epochs = epochs or (self.cfg.initial_epochs if init is None else self.cfg.finetune_epochs)
        seed_ = self.cfg.seed if seed is None else seed
        x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)

        def fail(reason: str) -> TrainOutcome:
            return TrainOutcome(False, None, reason, _nan_metrics(n_epochs, seed_),
                                time.perf_counter() - t0)

        if x.ndim != 2 or x.shape[1] != self.features.n_inputs:
            return fail(f"data has shape {x.shape}; feature spec "
                        f"{self.features.yaw_encoding!r} needs {self.features.n_inputs} columns")
        job = _Job(x, y, init, self.policy, self.cfg, n_epochs, seed_, init_members)
        async with self._lock:
            try:
                reply = await self._run(job)
            except TimeoutError:
                await self._restart()
                return fail(f"training worker timed out (job limit {self.cfg.timeout_s} s, start "
                            f"limit {self.cfg.start_timeout_s} s); worker restarted")
            except Exception as exc:  # EOF/broken pipe (death) or anything unforeseen
                code = self._proc.exitcode if self._proc is not None else None
                await self._restart()
                return fail(f"trainer worker died or failed ({exc!r}, exit code {code}); "
                            "worker restarted")
        try:
            return self._outcome(reply, job, data or DataSummary(n_samples=len(x)), t0)
        except Exception as exc:  # a malformed result must not reach the daemon either
            return fail(f"trainer result unusable: {exc!r}")

    async def _run(self, job: _Job) -> _Reply:
        """Round trip of one job; worker (re)start has its own timeout, the job ``timeout_s``."""
        try:
            if self._broken or self._proc is None:
                await self._restart()
            await self._wait_ready()
            conn = self._conn
            if conn is None:
                raise RuntimeError("trainer worker not started")
            async with asyncio.timeout(self.cfg.timeout_s):
                reply: _Reply = await self._call(self._roundtrip, conn, job, inflight=True)
            return reply
        except asyncio.CancelledError:
            if self._proc is not None and self._proc.is_alive():
                self._proc.kill()  # its reply would desynchronise the pipe
            self._broken = True
            raise

    def _outcome(self, reply: _Reply, job: _Job, data: DataSummary, t0: float) -> TrainOutcome:
        wall = time.perf_counter() - t0
        res, verdict = reply.fit, reply.verdict
        if res is None:
            return TrainOutcome(False, None, f"trainer error: {reply.error}",
                                _nan_metrics(job.epochs, job.seed), wall)
        metrics = _metrics(res, verdict, job.epochs, job.seed)
        if not res.finite:
            return TrainOutcome(False, None, res.reason, metrics, wall)
        if verdict is None or not verdict.accepted:
            reason = verdict.reason if verdict else "not validated"
            return TrainOutcome(False, None, f"rejected: {reason}", metrics, wall)
        if self.policy.uncertainty == "ensemble" and (
                len(reply.members) != self.policy.ensemble_members - 1):
            return TrainOutcome(False, None, "ensemble members missing", metrics, wall)
        ckpt = Checkpoint(res.model, self.features, 0, time.time(), data, metrics,
                          reply.members)
        return TrainOutcome(True, ckpt, verdict.reason, metrics, wall)

    async def aclose(self) -> None:
        """Ask the worker to exit; kill it if it does not within a few seconds."""
        conn, proc = self._conn, self._proc
        if conn is not None and proc is not None and proc.is_alive() and not self._broken:
            with contextlib.suppress(OSError):
                conn.send(None)
            await self._call(proc.join, 5.0)
        await self._call(self._reap)
        self._pool.shutdown(wait=False)
