"""Benchmark: MC dropout, T = 1000 passes of the paper's 130-72-40 net, one thread.

Times, in the same run and on the same weights and state:
  * aerolearn's estimator — mask bank (float32: the default; and float64), fresh masks;
  * anchor 1: a per-pass Python loop over the torch net in train mode (few reps: ~0.1 s each);
  * anchor 2: one batched torch forward, the state repeated T times, dropout active;
  * the off-tick cost of refreshing the mask bank;
  * the deep ensemble (``[policy] uncertainty = "ensemble"``, K = 5 members of the same net).
Prints median and p99 per row, ratios to both anchors, the ensemble's speed against the
default MC-dropout path of the same run, and the docs/design.md §8 budget.

    OMP_NUM_THREADS=1 .venv/bin/python tools/bench_inference.py [--reps 5000]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy/torch load their thread pools

import argparse  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from aerolearn.learning.ensemble import EnsembleEstimator  # noqa: E402
from aerolearn.learning.features import FeatureSpec, state_vector  # noqa: E402
from aerolearn.learning.policy import Model, Normaliser, PolicyConfig, PolicyNet, init_weights  # noqa: E402
from aerolearn.learning.uncertainty import MCDropoutEstimator, pin_threads  # noqa: E402

T = 1000
K = 5  # ensemble members, the [policy] ensemble_members default
BUDGET_MEDIAN_MS, BUDGET_P99_MS = 0.5, 1.0
DESIGN_ANCHORS = "per-pass loop 88 ms; batched torch 3.0 ms; batched numpy 1.2 ms; floor ≈ 0.3 ms"


def _times_ms(fn: Callable[[], object], reps: int, warmup: int) -> np.ndarray:
    """(reps, 2): wall and this-thread CPU time per call, ms (CPU excludes preemption)."""
    for _ in range(warmup):
        fn()
    out = np.empty((reps, 2))
    for i in range(reps):
        c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
        fn()
        out[i] = (time.perf_counter_ns() - t0) / 1e6, (time.thread_time_ns() - c0) / 1e6
    return out


def _model(seed: int = 1) -> tuple[Model, tuple[float, ...]]:
    cfg = PolicyConfig()
    rng = np.random.default_rng(0)
    spec = FeatureSpec()  # the shipped default inputs
    x = rng.normal(size=(2000, spec.n_inputs)) + 1.0
    y = rng.normal(size=(2000, 4)) * [0.5, 0.5, 0.3, 0.2]
    model = Model(cfg, init_weights(cfg, spec.n_inputs, 4, seed=seed), Normaliser.fit(x, y))
    return model, state_vector((1.2, -0.4, 0.3), 0.7, 2.1, spec)


def _torch_fns(model: Model, state: tuple[float, ...]) -> tuple[Callable[[], object], ...]:
    net = PolicyNet.from_weights(model.config, model.weights).train()
    xs = torch.tensor(model.normaliser.norm_x(np.array([state])), dtype=torch.float32)
    rep = xs.repeat(T, 1)

    def loop() -> object:
        with torch.no_grad():
            outs = torch.stack([net(xs)[0] for _ in range(T)])
        return outs.mean(0), outs.std(0)

    def batched() -> object:
        with torch.no_grad():
            outs = net(rep)
        return outs.mean(0), outs.std(0)

    return loop, batched


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reps", type=int, default=5000, help="reps of the fast paths")
    ap.add_argument("--loop-reps", type=int, default=10, help="reps of the per-pass loop")
    args = ap.parse_args()
    threads = pin_threads()
    model, state = _model()
    bank = MCDropoutEstimator(model, pin=False)
    bank64 = MCDropoutEstimator(model, pin=False, dtype=np.float64)
    fresh = MCDropoutEstimator(model, masks="fresh", pin=False)
    ens = EnsembleEstimator([model, *(_model(seed=2 + k)[0] for k in range(K - 1))], pin=False)
    loop, batched = _torch_fns(model, state)
    r = args.reps
    rows = [
        ("estimator, mask bank, float32 (default)", _times_ms(lambda: bank.estimate(state), r, 99)),
        ("estimator, mask bank, float64", _times_ms(lambda: bank64.estimate(state), r // 2, 100)),
        ("estimator, fresh masks, float32", _times_ms(lambda: fresh.estimate(state), r // 2, 100)),
        ("anchor: torch per-pass loop", _times_ms(loop, args.loop_reps, 2)),
        ("anchor: torch batched forward", _times_ms(batched, max(50, r // 10), 20)),
        ("off tick: refresh_masks()", _times_ms(bank.refresh_masks, max(50, r // 10), 10)),
        (f"ensemble, K={K} members, float32", _times_ms(lambda: ens.estimate(state), r, 99)),
    ]
    loop_med = float(np.median(rows[3][1][:, 0]))
    batch_med = float(np.median(rows[4][1][:, 0]))
    print(f"MC dropout, T={T}, net {model.config.hidden}, threads: {threads}")
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    head = f"{'path (wall ms; cpu = this thread)':42s} {'n':>6s} {'median':>8s} {'p99':>8s}"
    print(f"{head} {'cpu p99':>8s} {'loop/this':>10s} {'batched/this':>12s}")
    for name, t in rows:
        med, p99 = float(np.median(t[:, 0])), float(np.percentile(t[:, 0], 99))
        cpu99 = float(np.percentile(t[:, 1], 99))
        print(f"{name:42s} {len(t):6d} {med:8.3f} {p99:8.3f} {cpu99:8.3f} "
              f"{loop_med / med:9.0f}x {batch_med / med:11.1f}x")
    med, p99 = float(np.median(rows[0][1][:, 0])), float(np.percentile(rows[0][1][:, 0], 99))
    verdict = "MET" if med <= BUDGET_MEDIAN_MS and p99 <= BUDGET_P99_MS else "NOT MET"
    print(f"DESIGN §8 budget: median ≤ {BUDGET_MEDIAN_MS} ms, p99 ≤ {BUDGET_P99_MS} ms → "
          f"default path {med:.3f} / {p99:.3f} ms: {verdict}")
    ens_med = float(np.median(rows[-1][1][:, 0]))
    ens99 = float(np.percentile(rows[-1][1][:, 0], 99))
    print(f"ensemble (K={K}) vs MC dropout bank (T={T}), same run: median {ens_med:.3f} vs "
          f"{med:.3f} ms → {med / ens_med:.1f}x faster (p99 {ens99:.3f} vs {p99:.3f} ms)")
    print(f"DESIGN §8 anchors (measured earlier on this machine): {DESIGN_ANCHORS}")


if __name__ == "__main__":
    main()
