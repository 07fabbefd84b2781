"""A longer MAVLink fuzz run from the command line, with its counts.

Runs the fault suite's fuzzer (tests/faults/mavlink_fuzz.py, fuzz_targets.py) against one
target on UDP loopback: ``px4`` (the SITL's PX4-like vehicle, flying OFFBOARD) or
``rosflight`` (the SITL's ROSflight board, ``--dialect``). Prints datagrams sent, dropped
and accepted by kind, the flood's kernel drops, violations (a non-finite or absurd setpoint
kept, a wild flight), and whether the target stayed up, kept its heartbeat and answered a
well-formed request. Exit 0 when every check held, 1 otherwise, 2 for a bad option.

Usage: python tools/fuzz_mavlink.py [--target px4|rosflight] [-n 50000] [--seed 0]
       [--flood 5000] [--dialect 1|2]
"""

from __future__ import annotations

import argparse
import asyncio
import importlib.util
import sys
import time
from pathlib import Path
from typing import Any

FAULTS = Path(__file__).resolve().parents[1] / "tests" / "faults"


def _load(name: str) -> Any:
    spec = importlib.util.spec_from_file_location(name, FAULTS / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--target", choices=("px4", "rosflight"), default="px4",
                    help="what to fuzz (default: px4)")
    ap.add_argument("-n", type=int, default=50000, help="paced datagrams (default: 50000)")
    ap.add_argument("--seed", type=int, default=0, help="fuzzer seed (default: 0)")
    ap.add_argument("--flood", type=int, default=5000,
                    help="datagrams flooded afterwards (default: 5000)")
    ap.add_argument("--dialect", choices=("1", "2"), default="2",
                    help="ROSflight dialect of --target rosflight (default: 2)")
    args = ap.parse_args(argv)
    if args.n < 1 or args.flood < 0:
        ap.error("-n must be >= 1 and --flood >= 0")
    _load("mavlink_fuzz")
    targets = _load("fuzz_targets")
    t0 = time.perf_counter()
    if args.target == "px4":
        report = asyncio.run(targets.fuzz_px4(args.n, args.seed, flood_n=args.flood))
    else:
        report = asyncio.run(targets.fuzz_board(args.n, args.seed, dialect=args.dialect,
                                                flood_n=args.flood))
    wall = time.perf_counter() - t0
    print(f"target {args.target} seed {args.seed}: {wall:.1f} s wall")
    for line in report.lines():
        print(line)
    for v in report.violations[:5]:
        print("violation:", v)
    for c in report.tally.missed[:5]:
        print("not counted:", c.kind, c.what)
    ok = (not report.tally.missed and not report.violations and report.alive and
          report.answered and report.heartbeats_after >= 2)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
