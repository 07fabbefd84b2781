"""ReplayBuffer: columnar storage, human-only training arrays, episodes, bulk loading."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from aerolearn.core.types import EpisodeKind, Sample, Source
from aerolearn.data.buffer import ReplayBuffer, SampleColumns


def make_sample(ep: int, frame: int, kind: EpisodeKind = EpisodeKind.DEMONSTRATION,
                source: Source = Source.HUMAN, dim: int = 4) -> Sample:
    human = source == Source.HUMAN
    nan4 = (math.nan,) * 4
    return Sample(
        t_s=100.0 + ep * 10 + frame * 0.02, episode_index=ep, frame_index=frame, kind=kind,
        source=source, state=tuple(ep + frame * 0.5 + k for k in range(dim)),
        action=(0.1 * frame, 0.2, -0.3, 0.01),
        human_action=(0.1 * frame, 0.2, -0.3, 0.01) if human else nan4,
        policy_mean=nan4 if human else (0.5, 0.0, 0.0, 0.0),
        policy_std=nan4 if human else (0.1, 0.1, 0.1, 0.0),
        uncertainty=math.nan if human else 0.03, cue_leds=frame % 4, cue_buzzer=frame % 7 == 0,
        policy_version=-1 if human else 3, truth_vehicle_pos_ned_m=(1.0, 2.0, -3.0),
    )


def test_append_counts_human_samples_and_generation_across_chunks() -> None:
    buf = ReplayBuffer(4, chunk_rows=8)
    for f in range(20):
        buf.append(make_sample(0, f))
    gen = buf.generation
    for f in range(13):
        buf.append(make_sample(1, f, EpisodeKind.AUTONOMOUS, Source.POLICY))
    assert len(buf) == 33
    assert buf.human_count == 20
    assert buf.generation == gen == 20  # policy samples do not bump it
    buf.append(make_sample(1, 13, EpisodeKind.AUTONOMOUS, Source.HUMAN))
    assert buf.generation == 21 and buf.human_count == 21


def test_training_arrays_are_human_only_copies_filtered_by_kind() -> None:
    buf = ReplayBuffer(4, chunk_rows=5)
    for f in range(12):
        buf.append(make_sample(0, f))
    for f in range(9):
        src = Source.HUMAN if 3 <= f < 6 else Source.POLICY
        buf.append(make_sample(1, f, EpisodeKind.AUTONOMOUS, src))
    x, y = buf.training_arrays()
    assert x.shape == (15, 4) and y.shape == (15, 4)
    assert x.dtype == np.float32 and y.dtype == np.float32
    xd, yd = buf.training_arrays([EpisodeKind.DEMONSTRATION])
    xi, yi = buf.training_arrays([EpisodeKind.AUTONOMOUS])
    assert len(xd) == 12 and len(xi) == 3
    np.testing.assert_array_equal(xi[:, 0], np.array([2.5, 3.0, 3.5], np.float32))
    np.testing.assert_allclose(yd[:, 0], np.float32(0.1) * np.arange(12), rtol=1e-6)
    x[:] = 99.0  # the trainer owns its copy
    assert buf.training_arrays()[0].max() < 99.0


def test_non_finite_human_rows_are_left_out_of_training() -> None:
    buf = ReplayBuffer(4)
    buf.append(make_sample(0, 0))
    bad = make_sample(0, 1)
    buf.append(dataclasses.replace(bad, human_action=(math.nan, 0.0, 0.0, 0.0)))
    x, _ = buf.training_arrays()
    assert len(x) == 1 and buf.human_count == 2


def test_episode_arrays_round_trip_to_samples() -> None:
    buf = ReplayBuffer(4, chunk_rows=3)
    src = [make_sample(0, f) for f in range(4)] + [
        make_sample(1, f, EpisodeKind.AUTONOMOUS, Source.POLICY) for f in range(7)]
    for s in src:
        buf.append(s)
    ep1 = buf.episode_arrays(1)
    assert len(ep1) == 7 and list(ep1.frame_index) == list(range(7))
    back = ep1.to_samples()
    assert SampleColumns.from_samples(back, 4).equals(SampleColumns.from_samples(src[4:], 4))
    assert back[2].policy_version == 3 and back[2].source is Source.POLICY
    assert math.isnan(back[2].human_action[0])
    spans = buf.episodes()
    assert [(s.episode_index, s.start_row, s.length, s.human_count) for s in spans] == [
        (0, 0, 4, 4), (1, 4, 7, 0)]
    assert spans[1].t_end_s == pytest.approx(110.12)


def test_rejects_bad_width_non_contiguous_episode_and_out_of_range() -> None:
    buf = ReplayBuffer(4)
    buf.append(make_sample(0, 0))
    buf.append(make_sample(1, 0))
    with pytest.raises(ValueError, match="contiguous"):
        buf.append(make_sample(0, 1))
    with pytest.raises(ValueError, match="state"):
        buf.append(make_sample(1, 1, dim=3))
    s = make_sample(1, 1)
    with pytest.raises(ValueError, match="range"):
        buf.append(dataclasses.replace(s, cue_leds=300))
    assert len(buf) == 2
    buf.append(make_sample(1, 1))
    assert buf.episodes()[1].length == 2


def test_load_episodes_bulk_matches_appending() -> None:
    samples = [make_sample(e, f) for e in (3, 4) for f in range(10)]
    appended = ReplayBuffer(4, chunk_rows=6)
    for s in samples:
        appended.append(s)
    loaded = ReplayBuffer(4, chunk_rows=7)
    loaded.append(make_sample(0, 0))
    loaded.load_episodes(SampleColumns.from_samples(samples, 4))
    assert loaded.columns().take(slice(1, None)).equals(appended.columns())
    assert [s.episode_index for s in loaded.episodes()] == [0, 3, 4]
    assert loaded.human_count == 21
    with pytest.raises(ValueError, match="latest"):
        loaded.load_episodes(appended.episode_arrays(3))


def test_float_overflow_becomes_inf_without_warning() -> None:
    buf = ReplayBuffer(4)
    s = make_sample(0, 0)
    buf.append(dataclasses.replace(s, state=(1e39, 0.0, 0.0, 0.0)))
    assert np.isinf(buf.columns().state[0, 0])


def test_recent_states_are_the_newest_autonomous_policy_ticks() -> None:
    from aerolearn.core.types import EpisodeKind, Sample, Source
    from aerolearn.data.buffer import ReplayBuffer

    buf = ReplayBuffer(2)
    for i in range(10):
        src = Source.HUMAN if i % 3 == 0 else Source.POLICY
        a = (0.0, 0.0, 0.0, 0.0)
        buf.append(Sample(t_s=i, episode_index=0, frame_index=i, kind=EpisodeKind.AUTONOMOUS,
                          source=src, state=(float(i), 0.0), action=a))
    x = buf.recent_states(EpisodeKind.AUTONOMOUS, 3)
    assert x[:, 0].tolist() == [5.0, 7.0, 8.0]  # ticks 0, 3, 6, 9 were flown by the human
    assert len(buf.recent_states(EpisodeKind.DEMONSTRATION, 5)) == 0
