"""Benchmark: what the ground-station view costs the daemon (aerolearn/daemon/view*.py).

Per tick, the tick's whole part of the view (a ViewFrame built and offered to the slot);
per message (``rate_hz`` times a second, on the view's task), the tick message built and
JSON-encoded. Anchor, same run: ``make_sample``, the record the tick already builds every
tick. Also the message size.

    .venv/bin/python tools/bench_view.py [--n 200000]
"""

from __future__ import annotations

import argparse
import json
import timeit
from collections.abc import Callable

from aerolearn.core.types import (
    CueState,
    EpisodeKind,
    Sample,
    Source,
    StartPose,
    TargetState,
    VehicleState,
    VelocityCommand,
)
from aerolearn.cues.levels import CueThresholds
from aerolearn.daemon.arbiter import Decision
from aerolearn.daemon.episode import EpisodeSpec, EpisodeStats, make_sample
from aerolearn.daemon.telemetry import Snapshot
from aerolearn.daemon.view_state import ViewFrame, ViewSlot, tick_message
from aerolearn.learning.uncertainty import Estimate


def _inputs() -> tuple[Sample, Snapshot, CueState, CueThresholds, EpisodeSpec, Decision,
                       Estimate]:
    spec = EpisodeSpec(EpisodeKind.AUTONOMOUS, StartPose(2.0, 1.0, 1.5, 0.3), 0, "rollout")
    v = VehicleState(1.0, (1.0, 2.0, -1.5), (0.1, 0.0, 0.2), 0.3, 1.5)
    snap = Snapshot(v, TargetState(1.0, (1.0, 0.5, 1.5)), 1.5, 0.01, 0.02, False, False, -0.1)
    cue, thr = CueState(leds=1, uncertainty=0.012), CueThresholds((0.01, 0.02, 0.04), 0.08)
    decision = Decision(Source.POLICY, VelocityCommand(0.1, 0.2, 0.3), None, False, False,
                        "automatic")
    est = Estimate(mean=(0.1, 0.2, 0.3, 0.0), std=(0.01, 0.01, 0.01, 0.01), uncertainty=0.012,
                   version=1)
    sample = make_sample(1.0, EpisodeStats(spec, 0), (1.0, 0.5, 1.5), decision.command,
                         decision, est, cue, 1, ((1.0, 2.0, -1.5), (0.0, 0.0, 0.0)))
    return sample, snap, cue, thr, spec, decision, est


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200_000, help="calls per timing (default 200000)")
    n = ap.parse_args().n
    sample, snap, cue, thr, spec, decision, est = _inputs()
    stats = EpisodeStats(spec, 0)
    slot = ViewSlot()

    def anchor() -> None:
        make_sample(1.0, stats, (1.0, 0.5, 1.5), decision.command, decision, est, cue, 1, None)

    def hook() -> None:
        slot.offer(ViewFrame(sample, snap, decision.reason, cue, thr, spec, 0.0))

    def best_us(f: Callable[[], object], number: int) -> float:
        return min(timeit.repeat(f, number=number, repeat=5)) / number * 1e6

    a_us, h_us = best_us(anchor, n), best_us(hook, n)
    taken = slot.take()
    assert taken is not None
    m = max(1, n // 10)
    e_us = best_us(lambda: json.dumps(tick_message(*taken)), m)
    size = len(json.dumps(tick_message(*taken)))
    print(f"anchor make_sample (every tick already): {a_us:.2f} µs")
    print(f"view, tick's part (ViewFrame + offer):   {h_us:.2f} µs = {h_us / a_us:.2f}× anchor")
    print(f"view, one message (build + JSON):        {e_us:.1f} µs = {e_us / a_us:.1f}× anchor;"
          f" {size} bytes; at 10 Hz {e_us * 10 / 1e4:.3f} % of a core")


if __name__ == "__main__":
    main()
