"""The operator's discard (field mode): out of the training data at once, out of the
dataset once durable, and a restart neither loads it nor reuses its index."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from aerolearn.core.types import EpisodeKind, LandingOutcome, Sample, Source
from aerolearn.data.dataset import episode_files, read_episode, read_episodes_jsonl
from aerolearn.data.recorder import Recorder

NAN4 = (math.nan,) * 4


def sample(ep: int, f: int, kind: EpisodeKind, human: bool) -> Sample:
    act = (0.1 * ep, 0.01 * f, 0.2, 0.0)
    return Sample(t_s=0.02 * f, episode_index=ep, frame_index=f, kind=kind,
                  source=Source.HUMAN if human else Source.POLICY, state=(0.01 * f, ep, 1.5),
                  action=act, human_action=act if human else NAN4)


def fly(rec: Recorder, kind: EpisodeKind, n: int, human_every: int) -> int:
    ep = rec.begin_episode(kind)
    for f in range(n):
        rec.record(sample(ep, f, kind, f % human_every == 0))
    rec.end_episode(LandingOutcome(True, True, 0.0, 0.0, 0.0, 0.2, 1.0, "touchdown"))
    return ep


def test_discard_leaves_training_data_dataset_and_restart(tmp_path: Path) -> None:
    demo_k, auto_k = EpisodeKind.DEMONSTRATION, EpisodeKind.AUTONOMOUS
    with Recorder.open(tmp_path, 3, flight_logs=True) as rec:
        a = fly(rec, demo_k, 50, 1)  # 50 human
        b = fly(rec, auto_k, 40, 4)  # 10 human
        x_before, _ = rec.buffer.training_arrays()
        assert len(x_before) == 60
        assert rec.discard_episode(b, "operator: discard button") == 10
        x_after, y_after = rec.buffer.training_arrays()  # at once, before any disk work
        assert len(x_after) == 50 and rec.buffer.human_count == 50
        assert np.all(y_after[:, 0] == np.float32(0.1 * a))  # only episode a's actions
        assert len(rec.buffer.recent_states(auto_k, 100)) == 0
        assert [s.episode_index for s in rec.buffer.episodes()] == [a]
        assert rec.discard_episode(b, "again") == 0  # idempotent
        assert rec.discard_episode(99, "unknown") == 0
        assert rec.flush(10.0)
        c = fly(rec, demo_k, 5, 1)
    assert list(episode_files(tmp_path)) == [a, c]
    listed, _ = read_episodes_jsonl(tmp_path / "meta" / "episodes.jsonl")
    assert [r.episode_index for r in listed] == [a, c]
    info = json.loads((tmp_path / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 2 and info["total_frames"] == 55
    (line,) = (tmp_path / "deleted" / "discarded.jsonl").read_text().splitlines()
    gone = json.loads(line)
    assert (gone["episode_index"], gone["discarded"]) == (b, "operator: discard button")
    assert len(read_episode(tmp_path / "deleted" / gone["file"])) == 40  # kept, not destroyed
    logs = tmp_path / "flightlogs"  # the flight log goes with its episode
    assert (logs / f"episode_{a:06d}.mcap").is_file()
    assert not (logs / f"episode_{b:06d}.mcap").exists()
    assert (tmp_path / "deleted" / f"episode_{b:06d}.mcap").is_file()

    with Recorder.open(tmp_path, 3) as rec:
        assert rec.recovery.episodes_loaded == 2 and rec.buffer.human_count == 55
        d = rec.begin_episode(demo_k)
        rec.end_episode(None)
    assert d == c + 1 and b < c  # a discarded index is never given out again


def test_discarding_the_newest_episode_keeps_its_index_used(tmp_path: Path) -> None:
    with Recorder.open(tmp_path, 3) as rec:
        fly(rec, EpisodeKind.DEMONSTRATION, 30, 1)
        b = fly(rec, EpisodeKind.DEMONSTRATION, 30, 1)
        rec.discard_episode(b, "operator")
    with Recorder.open(tmp_path, 3) as rec:
        assert rec.begin_episode(EpisodeKind.DEMONSTRATION) == b + 1
        rec.end_episode(None)
    assert (tmp_path / "deleted" / f"episode_{b:06d}.parquet").exists()
