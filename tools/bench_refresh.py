"""Benchmark: policy refresh after an intervention, through the BackgroundTrainer.

Measures the time from "intervention ended" (X, Y and the flying model handed to
``BackgroundTrainer.train``) to new, validated weights back in the parent, for 10 epochs
on 20k samples (docs/design.md §8 budget: ≤ 3 s), median of a few runs on one warm worker.
Anchor, same run: the same fit + validate in-process. While the trainer works, a 50 Hz
asyncio ticker measures how late the event loop wakes (the tick must not starve).

    OMP_NUM_THREADS=1 .venv/bin/python tools/bench_refresh.py [--runs 5]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import asyncio  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from aerolearn.learning.features import FeatureSpec  # noqa: E402
from aerolearn.learning.policy import Model  # noqa: E402
from aerolearn.learning.trainer import BackgroundTrainer, TrainerConfig  # noqa: E402
from aerolearn.learning.training import fit, validate  # noqa: E402

N_SAMPLES, EPOCHS, BUDGET_S, TICK_S = 20_000, 10, 3.0, 0.02


def _data(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    pad = rng.uniform(-2, 2, size=(n, 2))
    yaw = rng.uniform(-np.pi, np.pi, size=n)
    x = np.column_stack([pad, np.sin(yaw), np.cos(yaw), rng.uniform(0.3, 3.0, n)])
    y = np.column_stack([np.tanh(0.6 * pad[:, 0]), np.tanh(0.6 * pad[:, 1]),
                         0.3 * np.exp(-np.hypot(pad[:, 0], pad[:, 1])), -0.3 * np.sin(yaw)])
    return x, y + 0.03 * rng.normal(size=y.shape)


async def _ticker(stop: asyncio.Event, lateness_ms: list[float]) -> None:
    """A 50 Hz loop like the arbiter's; records how late each wake-up is."""
    loop = asyncio.get_running_loop()
    next_t = loop.time() + TICK_S
    while not stop.is_set():
        await asyncio.sleep(max(0.0, next_t - loop.time()))
        lateness_ms.append((loop.time() - next_t) * 1e3)
        next_t += TICK_S


def _in_process(prev: Model, x: np.ndarray, y: np.ndarray, runs: int) -> list[float]:
    walls = []
    for i in range(runs):
        t0 = time.perf_counter()
        res = fit(prev, x, y, epochs=EPOCHS, seed=100 + i)
        validate(res.model, prev, x[res.val_index], y[res.val_index], 0.1)
        walls.append(time.perf_counter() - t0)
    return walls


async def _through_trainer(
    prev: Model, x: np.ndarray, y: np.ndarray, runs: int, nice: int
) -> float:
    stop, idle = asyncio.Event(), []
    tick = asyncio.create_task(_ticker(stop, idle))
    await asyncio.sleep(3.0)
    stop.set()
    await tick
    print(f"50 Hz ticker, no trainer (baseline): {len(idle)} ticks, lateness median "
          f"{np.median(idle):.2f} ms, p99 {np.percentile(idle, 99):.2f} ms, max {max(idle):.2f} ms")
    t0 = time.perf_counter()
    cfg = TrainerConfig(timeout_s=60.0, worker_nice=nice)
    async with BackgroundTrainer(cfg, features=FeatureSpec("sincos")) as tr:  # _data's width
        print(f"worker spawn + warm-up: {time.perf_counter() - t0:.2f} s (once, at daemon start)")
        walls, fits, late = [], [], []
        for i in range(runs):
            stop = asyncio.Event()
            lateness: list[float] = []
            tick = asyncio.create_task(_ticker(stop, lateness))
            out = await tr.train(x, y, init=prev, epochs=EPOCHS, seed=100 + i)
            stop.set()
            await tick
            walls.append(out.wall_s)
            fits.append(out.metrics.fit_wall_s)
            late.extend(lateness)
            print(f"  run {i + 1}: {out.wall_s:.2f} s (fit in worker {fits[-1]:.2f} s) "
                  f"accepted={out.accepted}: {out.reason}")
    med = float(np.median(walls))
    print(f"refresh via BackgroundTrainer: median {med:.2f} s, min {min(walls):.2f}, "
          f"max {max(walls):.2f} (IPC + validation overhead median "
          f"{float(np.median(np.subtract(walls, fits))):.3f} s)")
    print(f"50 Hz ticker during refreshes: {len(late)} ticks, lateness median "
          f"{np.median(late):.2f} ms, p99 {np.percentile(late, 99):.2f} ms, max {max(late):.2f} ms")
    verdict = "MET" if med <= BUDGET_S else "NOT MET"
    print(f"DESIGN §8 budget: ≤ {BUDGET_S} s to new weights → {med:.2f} s: {verdict}")
    return med


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--nice", type=int, default=0, help="TrainerConfig.worker_nice")
    args = ap.parse_args()
    torch.set_num_threads(1)
    x, y = _data(N_SAMPLES, 0)
    prev = fit(None, x, y, epochs=2, seed=0).model  # the policy flying before the refresh
    print(f"refresh: {EPOCHS} epochs on {N_SAMPLES} samples, batch 64, worker nice {args.nice}, "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    trainer_med = asyncio.run(_through_trainer(prev, x, y, args.runs, args.nice))
    walls = _in_process(prev, x, y, max(2, args.runs // 2))
    med = float(np.median(walls))
    print(f"anchor, same fit + validate in-process: median {med:.2f} s "
          f"(min {min(walls):.2f}, max {max(walls):.2f}); trainer/in-process = "
          f"{trainer_med / med:.2f}x")


if __name__ == "__main__":
    main()
