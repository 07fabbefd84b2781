"""Pad-frame commands carry a static-pad landing over to a moving pad (docs/design.md §2).

Both policies learn from the paper's 10 demonstrations on the *static* pad (lockstep SITL,
seed 0: deterministic, and the pilot does not depend on the policy, so the demonstrations
are the same ticks) and then fly 4 starts on a pad towed at 0.25 m/s, which they never
saw. With the paper's vehicle-frame commands the policy trails the pad (it has no input
that says the pad moves); with ``[features] command_frame = "pad"`` the daemon adds the
pad-velocity filter's estimate to the policy's output, so the landing in the pad's frame
is the one demonstrated. Measured on seed 0 with this demonstration-only policy: vehicle
frame r = 136, 41, 108, 163 cm; pad frame 38, 5, 10, 112 cm (the whole paper protocol,
with its static-pad interventions, lands within a few cm: README). The test asserts the
pad frame lands closer from at least 3 of the 4 starts, at under half the mean distance,
within 15 cm from at least 2, and that what the daemon recorded is what it flew on: the
pad-velocity estimate near the pad's true 0.25 m/s late in each flight.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from aerolearn.core.types import EpisodeKind, Source
from aerolearn.data.dataset import load_dataset
from aerolearn.experiments.session import Phase
from aerolearn.learning.features import FeatureSpec
from sitl.world.pad import PadConfig
from sitl.world.starts import StartSets

MOVING = PadConfig(motion="line", speed_mps=0.25)


def _phases(starts: StartSets) -> list[Phase]:
    return [
        Phase("demo", EpisodeKind.DEMONSTRATION, tuple(starts.demos), "demonstrate",
              controller="human", train_epochs=30),
        Phase("roll", EpisodeKind.AUTONOMOUS, tuple(starts.rollouts[:4]), "off", pad=MOVING),
    ]


def test_pad_frame_commands_land_a_static_trained_policy_on_the_moving_pad(
        tmp_path: Path, lockstep_phases: Any) -> None:
    vehicle = lockstep_phases(tmp_path / "vehicle", FeatureSpec(), _phases)
    pad = lockstep_phases(tmp_path / "pad", FeatureSpec(command_frame="pad"), _phases)
    r_vehicle = [e.outcome.r_m for e in vehicle[1].episodes if e.outcome is not None]
    r_pad = [e.outcome.r_m for e in pad[1].episodes if e.outcome is not None]
    on_pad = [e.outcome.on_pad for e in pad[1].episodes if e.outcome is not None]
    print(f"moving pad r (cm): vehicle frame {[round(100 * r) for r in r_vehicle]}, "
          f"pad frame {[round(100 * r) for r in r_pad]}")
    assert len(r_vehicle) == len(r_pad) == 4
    assert sum(p < v for p, v in zip(r_pad, r_vehicle, strict=True)) >= 3, (r_pad, r_vehicle)
    assert np.mean(r_pad) < 0.5 * np.mean(r_vehicle), (r_pad, r_vehicle)
    assert sum(o and r <= 0.15 for o, r in zip(on_pad, r_pad, strict=True)) >= 2, r_pad
    rolls = [c for c in load_dataset(tmp_path / "pad" / "dataset")
             if (c.kind == int(EpisodeKind.AUTONOMOUS)).all()]
    assert len(rolls) == 4
    for c in rolls:
        assert (c.source == int(Source.POLICY)).mean() > 0.9
        late = c.t_s > c.t_s[-1] - 2.0
        speed = np.hypot(*c.pad_vel_heading_est_mps[late].T)
        assert np.all(np.abs(speed - 0.25) < 0.06), speed
