"""Monte-Carlo evaluation throughput: the batched SITL against the serial path, same run.

    python tools/bench_evaluate.py [--n 200] [--episode-s 20]

Flies one policy (random weights: the cost of a forward pass does not depend on them)
from N seeded starts, once on :class:`~aerolearn.experiments.evaluate.BatchedFleet` and
once on :class:`~aerolearn.experiments.evaluate.ScalarFleet` (one scalar Simulator per
start, the same actor and envelope), and prints episodes per second of each and the ratio.
Both paths run every episode to ``--episode-s`` (a hover policy never lands), so they do
the same amount of simulated flight. Threads are pinned to one.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from aerolearn.daemon.envelope import EnvelopeConfig  # noqa: E402
from aerolearn.experiments.evaluate import (  # noqa: E402
    BatchedFleet,
    ScalarFleet,
    fly,
    policy_actor,
)
from aerolearn.learning.features import FeatureSpec  # noqa: E402
from aerolearn.learning.policy import Model, Normaliser, PolicyConfig, init_weights  # noqa: E402
from sitl.sim import PadConfig, SimConfig  # noqa: E402
from sitl.world.starts import ring_starts  # noqa: E402


def hover_model() -> Model:
    """The paper's network, outputs scaled to zero: every vehicle hovers to the timeout."""
    cfg = PolicyConfig()
    norm = Normaliser((0.0,) * 3, (1.0,) * 3, (0.0,) * 4, (1e-9,) * 4)
    return Model(cfg, init_weights(cfg, 3, 4, seed=0), norm)


def run(fleet_cls: type, n: int, episode_s: float) -> float:
    cfg = SimConfig(max_episode_s=episode_s)
    fleet = fleet_cls(cfg, ring_starts(0, n), 0, PadConfig(motion="static"))
    t0 = time.perf_counter()
    outcomes = fly(fleet, policy_actor(hover_model(), FeatureSpec()), EnvelopeConfig())
    wall = time.perf_counter() - t0
    assert all(o is not None and o.reason == "timeout" for o in outcomes), "expected timeouts"
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200, help="starts (default: %(default)s)")
    ap.add_argument("--episode-s", type=float, default=20.0,
                    help="simulated seconds per episode (default: %(default)s)")
    a = ap.parse_args()
    torch.set_num_threads(1)
    print(f"threads: torch {torch.get_num_threads()}, numpy {np.__version__}")
    serial = run(ScalarFleet, a.n, a.episode_s)
    batched = run(BatchedFleet, a.n, a.episode_s)
    sim_s = a.n * a.episode_s
    print(f"serial  (anchor): {a.n / serial:8.1f} episodes/s  {sim_s / serial:9.0f} sim-s/wall-s")
    print(f"batched         : {a.n / batched:8.1f} episodes/s  {sim_s / batched:9.0f} sim-s/wall-s")
    print(f"batched / serial: {serial / batched:.1f}x")


if __name__ == "__main__":
    main()
