"""The paper experiment on Ray against the serial run: the speed-up, measured in one run.

    python tools/bench_ray.py [--seeds 4] [--full] [--address HOST:PORT]

Runs the same experiment (the reduced ``--quick`` protocol unless ``--full``) twice in this
process, into two temporary folders: serially, then as one Ray task per seed on a local Ray
with this machine's CPUs (or the cluster at ``--address``). Prints the wall time of each,
the speed-up ratio, the Ray start-up and shutdown overhead on its own (an empty session:
init + one no-op task + shutdown) and the speed-up with that overhead taken out, and checks
that every seed's episode hashes and per-episode rows, and the tables, agree between the
two runs. Threads are pinned to one.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

from aerolearn.daemon.settings import AppConfig, load_settings  # noqa: E402
from aerolearn.experiments.experiment import quick_config, run_experiment  # noqa: E402
from aerolearn.experiments.ray_engine import RayEngine, ray_session  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def numbers(out: Path, seeds: int) -> tuple[list[list[str]], list[bytes], bytes]:
    """Per seed the stored episodes' sha256 in order and ``episodes.csv``; ``results.csv``."""
    seed = [out / f"seed_{s:03d}" for s in range(seeds)]
    hashes = [[json.loads(line)["sha256"] for line in
               (d / "dataset/meta/episodes.jsonl").read_text().splitlines()] for d in seed]
    return hashes, [(d / "episodes.csv").read_bytes() for d in seed], (
        out / "results.csv").read_bytes()


def timed(cfg: AppConfig, out: Path, seeds: int, engine: object = None) -> float:
    t0 = time.perf_counter()
    if engine is None:
        run_experiment(cfg, out, seeds)
    else:
        run_experiment(cfg, out, seeds, engine=engine)  # type: ignore[arg-type]
    return time.perf_counter() - t0


def ray_overhead_s(address: str | None) -> float:
    """Ray start, one trivial task through a worker, shutdown."""
    t0 = time.perf_counter()
    with ray_session(address) as (ray, _cpus):
        ray.get(ray.remote(num_cpus=1)(lambda: 0).remote())
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4, help="seeds (default: %(default)s)")
    ap.add_argument("--full", action="store_true", help="the full protocol (default: --quick)")
    ap.add_argument("--address", default=None, help="a Ray cluster (default: a local Ray)")
    args = ap.parse_args()
    cfg = load_settings(str(REPO / "configs" / "sitl.toml"))
    cfg = cfg if args.full else quick_config(cfg)
    cfg = replace(cfg, session=replace(cfg.session, live_status=False))
    engine = RayEngine.checked(args.address)
    with tempfile.TemporaryDirectory(prefix="bench_ray-") as tmp:
        serial_s = timed(cfg, Path(tmp) / "serial", args.seeds)
        ray_s = timed(cfg, Path(tmp) / "ray", args.seeds, engine)
        a, b = (numbers(Path(tmp) / d, args.seeds) for d in ("serial", "ray"))
    overhead = ray_overhead_s(args.address)
    where = args.address or f"local Ray, {os.cpu_count()} CPUs"
    print(f"{args.seeds} seeds, {'full' if args.full else 'quick'} protocol, {where}")
    print(f"serial            {serial_s:7.1f} s")
    print(f"ray               {ray_s:7.1f} s   speed-up {serial_s / ray_s:.2f}x")
    print(f"ray start+stop    {overhead:7.1f} s   (empty session: init, one task, shutdown)")
    net = ray_s - overhead
    print(f"ray minus that    {net:7.1f} s   speed-up {serial_s / net:.2f}x")
    for what, i in (("episode hashes", 0), ("episodes.csv", 1)):
        same = [x == y for x, y in zip(a[i], b[i], strict=True)]
        print(f"{what} identical per seed: {sum(same)}/{len(same)}")
    print(f"results.csv identical: {'yes' if a[2] == b[2] else 'NO'}")


if __name__ == "__main__":
    main()
