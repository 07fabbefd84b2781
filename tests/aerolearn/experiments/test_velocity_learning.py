"""On the moving pad, velocity inputs let the imitating policy land closer (docs/design.md §2).

Both policies learn from the same 6 demonstrations on a pad towed at 0.25 m/s (the session
machinery, lockstep SITL, seed 0: deterministic, and the pilot does not depend on the
policy, so the demonstrations are the same ticks) and fly the same 4 starts. Measured
with this reduced protocol on seeds 0-3: with ``velocity = "both"`` 14 of the 16 landings
ended closer to the pad centre than with the paper's inputs (mean r 50 vs 84 cm; on the
pad 11/16 vs 8/16; seed 0: 122 vs 160 cm, all 4 closer; seed 3 only 2 of 4 closer);
``"pad_relative"`` alone did not help (seed 0: all 4 farther) — the demonstrator feeds
the pad's *own* velocity forward, which is the sum of the two. The test asserts the paired
comparison on seed 0 with one start's slack.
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
        Phase("demo", EpisodeKind.DEMONSTRATION, tuple(starts.demos[:6]), "demonstrate",
              controller="human", pad=MOVING, train_epochs=30),
        Phase("roll", EpisodeKind.AUTONOMOUS, tuple(starts.rollouts[:4]), "off", pad=MOVING),
    ]


def _human_actions(root: Path) -> np.ndarray:
    cols = [c for c in load_dataset(root / "dataset") if (c.source == Source.HUMAN).all()]
    return np.concatenate([c.action for c in cols])


def test_velocity_features_land_closer_on_the_moving_pad(
        tmp_path: Path, lockstep_phases: Any) -> None:
    paper = lockstep_phases(tmp_path / "paper", FeatureSpec(), _phases)
    vel = lockstep_phases(tmp_path / "vel", FeatureSpec(velocity="both"), _phases)
    # the same demonstrations, tick for tick
    np.testing.assert_array_equal(_human_actions(tmp_path / "paper"),
                                  _human_actions(tmp_path / "vel"))
    r_paper = [e.outcome.r_m for e in paper[1].episodes if e.outcome is not None]
    r_vel = [e.outcome.r_m for e in vel[1].episodes if e.outcome is not None]
    assert len(r_paper) == len(r_vel) == 4
    print(f"moving pad r (cm): paper inputs {[round(100 * r) for r in r_paper]}, "
          f"velocity='both' {[round(100 * r) for r in r_vel]}")
    closer = sum(v < p for v, p in zip(r_vel, r_paper, strict=True))
    assert closer >= 3, (r_paper, r_vel)
    assert np.mean(r_vel) < np.mean(r_paper)
