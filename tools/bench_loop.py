"""Control-tick latency at 50 Hz in real time, with and without the trainer training.

docs/design.md §8 budget: tick (state in → setpoint out) p99 ≤ 2 ms and no missed ticks over
5 minutes with the trainer running. Steps:

1. lockstep (fast): 10 simulated demonstrations + the first training → a data dir, then
   10 wall seconds of policy rollouts back to back (the tick's own cost, never idle);
2. real time, anchor: policy rollouts for ``--anchor-s`` wall seconds, trainer idle;
3. real time, loaded: policy rollouts for ``--loaded-s`` wall seconds while the trainer
   retrains back to back (10 epochs on the demonstrations replicated to ≈ 20k samples).

Prints lateness (wake-up after the scheduled time) and latency (tick start → setpoint
sent and sample recorded) percentiles per step, missed ticks, and ratios against two
machine anchors: a fixed workload of the tick's median CPU time paced at 50 Hz in this
process after the daemon ("machine"), and the same workload in a second process running
*during* the loaded step ("probe"), which sees the same VM pauses at the same time. On a
VM the hypervisor's pauses are charged as CPU time of whatever was running; the probe is
how to tell them from the daemon's own cost.

    .venv/bin/python tools/bench_loop.py [--loaded-s 120] [--anchor-s 30]
"""

from __future__ import annotations

import argparse
import asyncio
import multiprocessing as mp
import os
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from pathlib import Path

for _v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

from aerolearn.core.types import EpisodeKind  # noqa: E402
from aerolearn.daemon.app import open_daemon  # noqa: E402
from aerolearn.daemon.service import Daemon, EpisodeSpec  # noqa: E402
from aerolearn.daemon.settings import AppConfig, load_settings  # noqa: E402
from aerolearn.data.buffer import ReplayBuffer  # noqa: E402
from aerolearn.experiments.session import run_phases, static_protocol  # noqa: E402
from sitl.world.pad import PadConfig  # noqa: E402
from sitl.world.starts import ring_starts  # noqa: E402


def _lockstep_demos(cfg: AppConfig, root: Path) -> dict[str, float]:
    """Demonstrations + first training, then policy rollouts back to back in lockstep with
    per-tick timing: the tick's own cost with the CPU never idle between ticks."""

    async def go() -> dict[str, float]:
        async with open_daemon(cfg, root) as d:

            async def session(dd: Daemon) -> dict[str, float]:
                await run_phases(dd, static_protocol(cfg)[:1], seed=0)
                return await _step(dd, 10.0, None)

            res = await d.run(session)
            assert res is not None
            return res

    return asyncio.run(go())


def _replicated(buf: ReplayBuffer, target: int) -> ReplayBuffer:
    """The buffer's episodes copied until it holds about ``target`` human samples (what the
    trainer trains on), so every refresh is the docs/design.md §8 size."""
    out = ReplayBuffer(buf.state_dim)
    cols = buf.columns()
    reps = max(1, round(target / max(1, buf.human_count)))
    for r in range(reps):
        shifted = replace(cols, episode_index=cols.episode_index + 1000 * (r + 1))
        out.load_episodes(shifted)
    return out


async def _fly_for(d: Daemon, seconds: float, seed: int) -> int:
    t_end = time.monotonic() + seconds
    episodes = 0
    for start in ring_starts(seed, 1000):
        if time.monotonic() >= t_end:
            break
        spec = EpisodeSpec(
            EpisodeKind.AUTONOMOUS,
            start,
            seed=seed + episodes,
            phase="bench",
            pad=PadConfig(),
            pilot_mode="off",
        )
        await d.fly_episode(spec)
        episodes += 1
    return episodes


async def _trainer_load(d: Daemon, data: ReplayBuffer, stop: asyncio.Event) -> int:
    n = 0
    while not stop.is_set():
        await d.policy.train_now(data, d.cfg.trainer.finetune_epochs)
        n += 1
    return n


def _probe_main(conn: Connection, seconds: float, work_s: float) -> None:
    """A second process measuring the machine at the same time as the daemon's tick."""
    conn.send(asyncio.run(_work_anchor(seconds, work_s)))
    conn.close()


def _start_probe(seconds: float, work_s: float) -> tuple[BaseProcess, Connection]:
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_probe_main, args=(child, seconds, work_s), daemon=True)
    proc.start()
    child.close()
    return proc, parent


async def _step(d: Daemon, seconds: float, load: ReplayBuffer | None,
                probe_work_s: float = 0.0) -> dict[str, float]:
    probe = _start_probe(seconds, probe_work_s) if probe_work_s > 0 else None
    d.timing = []
    missed0 = d.counters.missed_ticks
    stop = asyncio.Event()
    trainer = asyncio.create_task(_trainer_load(d, load, stop)) if load is not None else None
    t0 = time.monotonic()
    episodes = await _fly_for(d, seconds, seed=11 if load is None else 23)
    stop.set()
    trainings = await trainer if trainer is not None else 0
    arr = np.asarray(d.timing)
    d.timing = None
    late_ms, lat_ms, cpu_ms = 1e3 * arr[:, 0], 1e3 * arr[:, 1], 1e3 * arr[:, 2]
    probed: dict[str, float] = {}
    if probe is not None:
        proc, conn = probe
        if await asyncio.to_thread(conn.poll, 60.0):
            probed = {f"probe_{k}": v for k, v in conn.recv().items()}
        await asyncio.to_thread(proc.join, 10.0)
    return probed | {
        "cpu_p50": float(np.percentile(cpu_ms, 50)), "cpu_p99": float(np.percentile(cpu_ms, 99)),
        "wall_s": time.monotonic() - t0,
        "ticks": len(arr),
        "episodes": episodes,
        "trainings": trainings,
        "missed": d.counters.missed_ticks - missed0,
        "lat_p50": float(np.percentile(lat_ms, 50)),
        "lat_p99": float(np.percentile(lat_ms, 99)),
        "lat_max": float(lat_ms.max()),
        "late_p99": float(np.percentile(late_ms, 99)),
        "late_max": float(late_ms.max()),
    }


def _print(name: str, r: dict[str, float]) -> None:
    print(
        f"{name:>8s}: {r['wall_s']:6.1f} s, {r['ticks']:6.0f} ticks, "
        f"{r['episodes']:3.0f} episodes, "
        f"{r['trainings']:3.0f} trainings | latency p50 {r['lat_p50']:.3f} p99 {r['lat_p99']:.3f} "
        f"max {r['lat_max']:.2f} ms | CPU p50 {r['cpu_p50']:.3f} p99 {r['cpu_p99']:.3f} ms | "
        f"lateness p99 {r['late_p99']:.2f} max {r['late_max']:.2f} ms"
        f" | missed ticks {r['missed']:.0f}"
    )


def _fixed_work(target_s: float) -> Callable[[], None]:
    """A deterministic numpy + Python workload calibrated (hot) to ``target_s``; 0: none."""
    if target_s <= 0:
        return lambda: None
    a = np.random.default_rng(0).random((250, 130), dtype=np.float32)
    b = np.random.default_rng(1).random((130, 72), dtype=np.float32)

    def once() -> None:
        np.tanh(a @ b)
        sum(range(300))

    t0 = time.perf_counter()
    for _ in range(200):
        once()
    reps = max(1, round(target_s / ((time.perf_counter() - t0) / 200)))

    def work() -> None:
        for _ in range(reps):
            once()

    return work


async def _work_anchor(seconds: float, work_s: float, dt_s: float = 0.02) -> dict[str, float]:
    """Anchor: a fixed ``work_s`` of CPU per 50 Hz tick (0: a bare sleep), paced and
    counted like the daemon's tick. Whatever this shows (vCPU pauses, steal, timer
    slack) is the machine's, not the daemon's."""
    loop, work = asyncio.get_running_loop(), _fixed_work(work_s)
    wall, cpu, late, missed = list[float](), list[float](), list[float](), 0
    t = loop.time() + dt_s
    while len(wall) < seconds / dt_s:
        await asyncio.sleep(max(0.0, t - loop.time()))
        late.append(1e3 * (loop.time() - t))
        w0, c0 = time.perf_counter(), time.thread_time()
        work()
        wall.append(1e3 * (time.perf_counter() - w0))
        cpu.append(1e3 * (time.thread_time() - c0))
        t += dt_s
        behind = loop.time() - t
        if behind > dt_s:
            missed += int(behind / dt_s)
            t += int(behind / dt_s) * dt_s
    return {
        "wall_s": seconds, "ticks": len(wall), "missed": missed,
        "lat_p50": float(np.percentile(wall, 50)), "lat_p99": float(np.percentile(wall, 99)),
        "lat_max": float(np.max(wall)),
        "cpu_p50": float(np.percentile(cpu, 50)), "cpu_p99": float(np.percentile(cpu, 99)),
        "late_p50": float(np.percentile(late, 50)), "late_p99": float(np.percentile(late, 99)),
        "late_max": float(np.max(late)), "episodes": 0, "trainings": 0,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--anchor-s", type=float, default=30.0)
    ap.add_argument("--loaded-s", type=float, default=120.0)
    ap.add_argument("--config", default="configs/sitl.toml")
    ap.add_argument("--priority", type=int, default=0,
                    help="[run] realtime_priority for the daemon (SCHED_FIFO 1-99; 0 = off)")
    ap.add_argument("--pin", action="store_true",
                    help="daemon on CPU 0, trainer worker on CPU 1 ([run] cpus, "
                         "[trainer] worker_cpus)")
    args = ap.parse_args()
    base = load_settings(args.config)
    base = replace(base, session=replace(base.session, live_status=False))
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        t0 = time.perf_counter()
        hot = _lockstep_demos(base, root)
        print(f"lockstep demos + first training + 10 s of rollouts: "
              f"{time.perf_counter() - t0:.1f} s", flush=True)
        rt = replace(
            base,
            link=replace(base.link, pacing="realtime"),
            run=replace(base.run, inference_deadline_s=0.01, realtime_priority=args.priority,
                        cpus=(0,) if args.pin else ()),
            trainer=replace(base.trainer, worker_cpus=(1,) if args.pin else ()),
        )

        async def go() -> tuple[dict[str, float], dict[str, float]]:
            async with open_daemon(rt, root) as d:
                load = _replicated(d.recorder.buffer, 20_000)
                print(
                    f"trainer load: {load.human_count} human samples × "
                    f"{rt.trainer.finetune_epochs} epochs per refresh, back to back",
                    flush=True,
                )

                async def both(dd: Daemon) -> tuple[dict[str, float], dict[str, float]]:
                    anchor = await _step(dd, args.anchor_s, None)
                    loaded = await _step(dd, args.loaded_s, load, anchor["cpu_p50"] / 1e3)
                    return anchor, loaded

                res = await d.run(both)
                assert res is not None
                return res

        anchor, loaded = asyncio.run(go())
    bare = asyncio.run(_work_anchor(10.0, 0.0))
    work = asyncio.run(_work_anchor(args.anchor_s, anchor["cpu_p50"] / 1e3))
    print(f"machine anchor: a bare 50 Hz asyncio sleep wakes late by p50 "
          f"{bare['late_p50']:.2f} ms, p99 {bare['late_p99']:.2f} ms (scheduling jitter of "
          "this machine, no work at all)")
    _print("machine", work)
    probe = {k[6:]: v for k, v in loaded.items() if k.startswith("probe_")}
    if probe:
        _print("probe", probe)
    print(f"  (machine: a fixed numpy + Python workload per 50 Hz tick, sized hot to the "
          f"tick's {anchor['cpu_p50']:.2f} ms median, nothing else running, after the daemon; "
          "probe: the same in a second process during the loaded step — what this VM adds "
          "by itself; their own p50 shows what the sizing gave)")
    _print("lockstep", hot)
    print("  (lockstep: the same ticks back to back, simulated time, no idle between ticks: "
          "the tick's own cost; its lateness is in simulated time)")
    _print("anchor", anchor)
    _print("loaded", loaded)
    print(
        f"ratio loaded/anchor: latency p99 {loaded['lat_p99'] / anchor['lat_p99']:.2f}×, "
        f"p50 {loaded['lat_p50'] / anchor['lat_p50']:.2f}×"
    )
    for name, ref in (("machine", work), ("probe", probe)):
        if ref:
            print(
                f"ratio loaded/{name}: latency p99 {loaded['lat_p99'] / ref['lat_p99']:.2f}×, "
                f"p50 {loaded['lat_p50'] / ref['lat_p50']:.2f}×; missed per minute "
                f"{60 * loaded['missed'] / loaded['wall_s']:.1f} vs "
                f"{60 * ref['missed'] / ref['wall_s']:.1f}"
            )
    print(
        "budget (docs/design.md §8): tick p99 ≤ 2 ms, no missed ticks over 5 min with the trainer "
        f"running → p99 {loaded['lat_p99']:.3f} ms, missed {loaded['missed']:.0f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
