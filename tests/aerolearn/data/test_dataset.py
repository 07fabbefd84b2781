"""Episode dataset: Parquet columns as plain pyarrow sees them, meta files, atomic writes."""

from __future__ import annotations

import errno
import json
import math
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from aerolearn.core.types import EpisodeKind, LandingOutcome, Sample, Source, StartPose
from aerolearn.data.buffer import SampleColumns
from aerolearn.data.dataset import (
    COLUMN_NAMES,
    DatasetWriter,
    EpisodeMeta,
    EpisodeRecord,
    build_record,
    episode_path,
    load_dataset,
    read_episode,
    read_episode_record,
    read_episodes_jsonl,
)
from aerolearn.data.dataset_info import dataset_info
from aerolearn.data.diskio import DiskIO

DIM = 4
NAMES = ("pad_rel_x_m", "pad_rel_y_m", "yaw_rad", "altitude_m")
OUTCOME = LandingOutcome(True, True, 0.05, -0.02, 0.0539, 0.31, 12.5, "touchdown", True)


def episode(ep: int, n: int, kind: EpisodeKind = EpisodeKind.DEMONSTRATION) -> SampleColumns:
    samples = [
        Sample(t_s=50.0 + ep * 100 + f * 0.02, episode_index=ep, frame_index=f, kind=kind,
               source=Source.HUMAN if kind == EpisodeKind.DEMONSTRATION or f < 2
               else Source.POLICY,
               state=(0.5 * f, -0.25 * f, 0.1, 2.0 - 0.01 * f), action=(0.1, 0.2, 0.3, 0.4),
               human_action=(0.1, 0.2, 0.3, 0.4), policy_std=(0.01, 0.02, 0.03, 0.0),
               uncertainty=0.0014, cue_leds=f % 3, cue_buzzer=f == 1, policy_version=2,
               truth_vehicle_pos_ned_m=(1.0, 2.0, -float(f)))
        for f in range(n)
    ]
    return SampleColumns.from_samples(samples, DIM)


def write(root: Path, ep: int, n: int, from_index: int, io: DiskIO | None = None,
          kind: EpisodeKind = EpisodeKind.DEMONSTRATION) -> EpisodeRecord:
    cols = episode(ep, n, kind)
    meta = EpisodeMeta(StartPose(3.0, -2.0, 4.0, 0.5), "static", 2)
    rec = build_record(cols, ep, kind, meta, OUTCOME if ep % 2 == 0 else None,
                       interrupted=ep % 2 == 1, dataset_from_index=from_index)
    w = DatasetWriter(root, NAMES, 50.0, io)
    w.records.update({r.episode_index: r for r in read_episodes_jsonl(
        root / "meta" / "episodes.jsonl")[0]})
    w.write_episode(cols, rec)
    return rec


def test_plain_pyarrow_sees_lerobot_style_columns_and_values(tmp_path: Path) -> None:
    write(tmp_path, 0, 6, from_index=0)
    write(tmp_path, 1, 4, from_index=6, kind=EpisodeKind.AUTONOMOUS)
    t = pq.read_table(tmp_path / "data" / "episode_000001.parquet")
    assert tuple(t.column_names) == COLUMN_NAMES
    for name in ("observation.state", "action", "human_action", "policy.mean", "policy.std",
                 "policy.uncertainty", "policy.version", "cue.leds", "cue.buzzer", "source",
                 "episode_kind", "episode_index", "frame_index", "timestamp", "index",
                 "next.done", "truth.vehicle_pos_ned_m", "truth.pad_pos_ned_m"):
        assert name in t.column_names
    assert t.schema.field("observation.state").type == pa.list_(pa.float32(), DIM)
    assert t.schema.field("timestamp").type == pa.float64()
    d = t.to_pydict()
    assert d["frame_index"] == [0, 1, 2, 3] and d["episode_index"] == [1] * 4
    assert d["index"] == [6, 7, 8, 9]
    assert d["next.done"] == [False, False, False, True]
    assert d["source"] == [0, 0, 1, 1] and d["episode_kind"] == [1] * 4
    assert d["observation.state"][2] == [1.0, -0.5, pytest.approx(0.1), pytest.approx(1.98)]
    assert d["timestamp"][3] == pytest.approx(150.06, abs=1e-12)
    assert d["cue.buzzer"] == [False, True, False, False]
    assert math.isnan(d["policy.mean"][0][0]) and d["truth.vehicle_pos_ned_m"][3][2] == -3.0


def test_read_back_is_identical_and_metadata_travels_with_the_file(tmp_path: Path) -> None:
    rec = write(tmp_path, 0, 7, from_index=0)
    path = episode_path(tmp_path, 0)
    assert read_episode(path).equals(episode(0, 7))
    assert read_episode_record(path) == rec
    assert rec.outcome == OUTCOME and rec.meta.start_pose == StartPose(3.0, -2.0, 4.0, 0.5)
    assert rec.source_counts == (7, 0, 0, 0)
    parts = load_dataset(tmp_path)
    assert len(parts) == 1 and parts[0].equals(episode(0, 7))


def test_info_json_describes_features_and_counts(tmp_path: Path) -> None:
    write(tmp_path, 0, 5, from_index=0)
    write(tmp_path, 1, 3, from_index=5, kind=EpisodeKind.AUTONOMOUS)
    info = json.loads((tmp_path / "meta" / "info.json").read_text())
    assert info["fps"] == 50.0 and info["format_version"] == 3 and info["state_dim"] == DIM
    assert info["total_episodes"] == 2 and info["total_frames"] == 8
    assert info["frames_by_source"] == {"HUMAN": 7, "POLICY": 1, "BASELINE": 0, "FAILSAFE": 0}
    st = info["features"]["observation.state"]
    assert st["names"] == list(NAMES) and st["units"] == ["m", "m", "rad", "m"]
    assert st["dtype"] == "float32" and st["shape"] == [DIM]
    assert info["features"]["action"]["units"] == ["m/s", "m/s", "m/s", "rad/s"]
    assert info["features"]["source"]["names"] == ["HUMAN", "POLICY", "BASELINE", "FAILSAFE"]
    assert set(info["features"]) == set(COLUMN_NAMES)


def test_torn_jsonl_line_is_dropped_and_info_reads_data_instead(tmp_path: Path) -> None:
    write(tmp_path, 0, 5, from_index=0)
    write(tmp_path, 1, 3, from_index=5, kind=EpisodeKind.AUTONOMOUS)
    jsonl = tmp_path / "meta" / "episodes.jsonl"
    lines = jsonl.read_text().splitlines()
    assert json.loads(lines[0])["outcome"]["r_m"] == OUTCOME.r_m
    assert json.loads(lines[1])["interrupted"] is True
    jsonl.write_text(lines[0] + "\n" + lines[1][:37])
    recs, dropped = read_episodes_jsonl(jsonl)
    assert [r.episode_index for r in recs] == [0] and dropped == 1
    info = dataset_info(tmp_path)
    assert not info.meta_consistent and info.episodes == 2 and info.frames == 8
    assert info.frames_by_source[Source.HUMAN] == 7
    assert info.human_frames_by_kind[EpisodeKind.AUTONOMOUS] == 2
    assert info.landed == 1 and info.interrupted == 1
    text = str(info)
    assert "episodes: 2" in text and "interventions 2" in text and "out of date" in text


class FailingCreate(DiskIO):
    def create(self, path: Path, exclusive: bool = True) -> int:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


class FailingReplace(DiskIO):
    def replace(self, src: Path, dst: Path) -> None:
        raise OSError(errno.EIO, os.strerror(errno.EIO))


def test_failed_writes_leave_earlier_files_untouched_and_no_partial_file(tmp_path: Path) -> None:
    write(tmp_path, 0, 5, from_index=0)
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    for io in (FailingCreate(), FailingReplace()):
        with pytest.raises(OSError):
            write(tmp_path, 1, 3, from_index=5, io=io)
        assert not episode_path(tmp_path, 1).exists()
        assert all(p.read_bytes() == b for p, b in before.items())
    info = dataset_info(tmp_path)
    assert info.episodes == 1 and info.meta_consistent
    assert np.isclose(info.mean_r_m, OUTCOME.r_m)
