"""SITL speed: real-time factor of one vehicle and vehicle-steps/s of the batched model.

Each figure is the median of several runs and is printed next to an anchor measured in the
same run on the same machine — a minimal point-mass loop at 500 Hz (plain floats for the
scalar figure, numpy for the batched one) — so a slow or busy machine shows up in the
anchor too. Budget (docs/design.md §8): ≥ 200× real time for one vehicle at 500 Hz with every
effect on; ≥ 1000 vehicles in one vectorised step.

Usage: python tools/bench_sitl.py [--runs 5] [--sim-s 20]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"  # pin BLAS threads before numpy is imported

import argparse  # noqa: E402
import functools  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402

from aerolearn.core.types import StartPose, VelocityCommand  # noqa: E402
from sitl.batched import BatchedSim  # noqa: E402
from sitl.sim import SimConfig, Simulator  # noqa: E402

HZ = 500.0


def median_rate(fn: Callable[[], float], runs: int) -> float:
    """Median over ``runs`` of fn(), which returns a rate (higher is faster)."""
    return statistics.median(fn() for _ in range(runs))


def anchor_point_mass(sim_s: float) -> float:
    """Real-time factor of a bare point mass with gravity, drag and a P altitude hold."""
    h, z, v = 1.0 / HZ, -1.0, 0.0
    n = int(sim_s * HZ)
    t0 = time.perf_counter()
    for _ in range(n):
        a = 9.80665 - 9.80665 * (1.0 + 2.0 * (-1.0 - z) - v) - 0.3 * v
        v = v + a * h
        z = z + v * h
    return sim_s / (time.perf_counter() - t0)


def scalar_rtf(sim_s: float, read_sensors: bool) -> float:
    """One vehicle, default config (every effect on), daemon-like 50 Hz command/read loop."""
    sim = Simulator(SimConfig(max_episode_s=sim_s + 10.0))
    sim.reset(seed=1, start=StartPose(-2.0, 1.0, 2.0, 0.3))
    ticks = int(sim_s * 50)
    t0 = time.perf_counter()
    for i in range(ticks):
        sim.set_velocity_setpoint(VelocityCommand(0.3 if i % 200 < 100 else -0.3, 0.1, 0.0, 0.1))
        sim.step(0.02)
        if read_sensors:
            sim.vehicle_state()
            sim.target_state()
    return sim_s / (time.perf_counter() - t0)


def anchor_numpy_point_mass(n: int, steps: int) -> float:
    """Vehicle-steps/s of the same point mass vectorised over ``n`` vehicles."""
    h = 1.0 / HZ
    z, v = np.full(n, -1.0), np.zeros(n)
    t0 = time.perf_counter()
    for _ in range(steps):
        a = 9.80665 - 9.80665 * (1.0 + 2.0 * (-1.0 - z) - v) - 0.3 * v
        v = v + a * h
        z = z + v * h
    return n * steps / (time.perf_counter() - t0)


def batched_rate(n: int, steps: int) -> float:
    """Vehicle-steps/s of the batched SITL with every effect on."""
    rng = np.random.default_rng(0)
    starts = [StartPose(float(a), float(b), 2.0) for a, b in rng.uniform(-4, 4, (n, 2))]
    sim = BatchedSim(SimConfig(), n=n)
    sim.reset(seed=1, starts=starts)
    sim.set_velocity_setpoints(np.tile([0.3, 0.1, 0.0, 0.1], (n, 1)))
    t0 = time.perf_counter()
    sim.step(steps / HZ)
    return n * steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--sim-s", type=float, default=20.0, help="simulated seconds per scalar run")
    args = ap.parse_args()
    anchor = median_rate(functools.partial(anchor_point_mass, args.sim_s), args.runs)
    print(f"anchor: scalar point-mass loop at 500 Hz: {anchor:9.0f}x real time")
    for read in (False, True):
        rtf = median_rate(functools.partial(scalar_rtf, args.sim_s, read), args.runs)
        what = "step + 50 Hz sensor reads" if read else "step only"
        verdict = "meets" if rtf >= 200 else "MISSES"
        print(f"scalar SITL, 500 Hz, all effects, {what:26s}: {rtf:7.1f}x real time "
              f"({rtf / anchor:.4f} of anchor; {verdict} the 200x budget)")
    for n in (1, 100, 1000):
        steps = 500 if n < 1000 else 250
        base = median_rate(functools.partial(anchor_numpy_point_mass, n, steps), args.runs)
        rate = median_rate(functools.partial(batched_rate, n, steps), args.runs)
        print(f"batched SITL N={n:5d}: {rate:11.0f} vehicle-steps/s = {rate / HZ:8.1f} "
              f"sim-s per wall-s  (numpy point-mass anchor {base:11.0f}; ratio {rate / base:.4f})")


if __name__ == "__main__":
    main()
