"""SITL demo: the simulated pilot lands on a static, then a moving pad, from seeded starts.

Wired by the CLI to ``aerolearn sitl demo`` (and ``make run``); runs in lockstep, much
faster than real time, and prints one row per landing plus a summary per pad.
"""

from __future__ import annotations

import sys
from typing import TextIO

from aerolearn.core.types import LandingOutcome, StartPose
from aerolearn.gamepads.mapping import StickShape
from sitl.pilot import PilotConfig, SimulatedPilot
from sitl.runner import fly_episode
from sitl.sim import PadConfig, SimConfig, Simulator
from sitl.world.starts import ring_starts

HEADER = (f"{'pad':<7}{'#':>3}  {'start N,E,alt m':<18}{'x cm':>7}{'y cm':>7}{'r cm':>7}"
          f"{'v m/s':>7}  {'on pad':<7}{'T s':>6}  reason")


def format_row(label: str, i: int, start: StartPose, o: LandingOutcome | None) -> str:
    """One table row; an episode without an outcome shows dashes."""
    where = f"{start.north_m:+.1f},{start.east_m:+.1f},{start.altitude_m:.1f}"
    head = f"{label:<7}{i:>3}  {where:<18}"
    if o is None:
        return head + f"{'-':>7}{'-':>7}{'-':>7}{'-':>7}  {'-':<7}{'-':>6}  no outcome"
    return head + (f"{o.x_m * 100:>7.1f}{o.y_m * 100:>7.1f}{o.r_m * 100:>7.1f}"
                   f"{o.touchdown_speed_mps:>7.2f}  {'yes' if o.on_pad else 'no':<7}"
                   f"{o.duration_s:>6.1f}  {o.reason}")


def format_summary(label: str, outcomes: list[LandingOutcome | None]) -> str:
    """Landings on the pad out of attempts, and their mean radial error."""
    good = [o for o in outcomes if o is not None and o.landed and o.on_pad]
    mean_r = sum(o.r_m for o in good) / len(good) * 100 if good else float("nan")
    return f"{label}: {len(good)}/{len(outcomes)} on the pad, mean r {mean_r:.1f} cm"


def run_demo(seed: int = 0, n: int = 3, out: TextIO = sys.stdout) -> list[LandingOutcome]:
    """Fly ``n`` seeded landings on a static and ``n`` on a 0.25 m/s pad; print a table."""
    shape = StickShape()
    sim = Simulator(SimConfig())
    pilot = SimulatedPilot(PilotConfig(), shape, seed)
    starts = ring_starts(seed, n)
    results: list[LandingOutcome] = []
    print(HEADER, file=out)
    summaries = []
    for label, pad in (("static", PadConfig()), ("moving", PadConfig(motion="line"))):
        flown: list[LandingOutcome | None] = []
        for i, start in enumerate(starts):
            res = fly_episode(sim, pilot, shape, start, seed=seed * 1000 + i, pad=pad)
            print(format_row(label, i, start, res.outcome), file=out)
            flown.append(res.outcome)
            if res.outcome is not None:
                results.append(res.outcome)
        summaries.append(format_summary(label, flown))
    for line in summaries:
        print(line, file=out)
    return results


if __name__ == "__main__":
    run_demo()
