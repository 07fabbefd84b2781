"""MCAP flight logs (issue 12 item 5): written by the daemon for every ended episode, read
back with mcap's own reader; ``dataset export --mcap`` writes the same files; off when
``[run] flight_log_mcap = false``."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from aerolearn.cli import main
from aerolearn.core.types import EpisodeKind, Sample, Source
from aerolearn.data.dataset import EpisodeMeta, episode_files, read_episode, read_episode_record
from aerolearn.data.flightlog import FOLDER, FOXGLOVE_SCHEMAS, flight_log_path
from aerolearn.data.recorder import Recorder

FOXGLOVE_TOPICS = {"/tf": "foxglove.FrameTransform", "/pad/observed": "foxglove.PoseInFrame",
                   "/vehicle/pose": "foxglove.PoseInFrame", "/pad/pose": "foxglove.PoseInFrame"}


def read_log(path: Path) -> tuple[dict[str, str], dict[str, list[tuple[int, Any]]], dict]:
    """Topic → schema name, topic → [(log time ns, decoded JSON)], and the episode metadata."""
    schemas: dict[str, str] = {}
    msgs: dict[str, list[tuple[int, Any]]] = {}
    with path.open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert schema is not None and schema.encoding == "jsonschema"
            assert channel.message_encoding == "json"
            schemas[channel.topic] = schema.name
            body = json.loads(schema.data)
            data = json.loads(message.data)  # strict JSON: NaN would not parse in Foxglove
            assert set(data) == set(body["properties"]), channel.topic
            assert message.publish_time == message.log_time
            msgs.setdefault(channel.topic, []).append((message.log_time, data))
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        summary = reader.get_summary()  # the index a viewer seeks with agrees
        assert summary is not None and summary.statistics is not None
        counts = {summary.channels[c].topic: n
                  for c, n in summary.statistics.channel_message_counts.items()}
        assert counts == {t: len(m) for t, m in msgs.items()}
    return schemas, msgs, meta


def test_daemon_writes_a_foxglove_log_per_episode(flown_session: Path) -> None:
    ds = flown_session / "dataset"
    files = episode_files(ds)
    assert sorted(files) == [0, 1, 2]
    for index, path in files.items():
        cols = read_episode(path)
        schemas, msgs, meta = read_log(flight_log_path(ds, index))
        for topic, name in FOXGLOVE_TOPICS.items():  # the SITL records truth: all four
            assert schemas[topic] == name
        assert set(schemas.values()) - set(FOXGLOVE_SCHEMAS) >= {"aerolearn.Command",
                                                                  "aerolearn.Authority"}
        want_ns = [round(t * 1e9) for t in cols.t_s.tolist()]
        assert all(b > a for a, b in zip(want_ns, want_ns[1:], strict=False))
        for topic, rows in msgs.items():
            assert [ns for ns, _ in rows] == want_ns, topic  # one per tick, at its time
        assert json.loads(meta["aerolearn.episode"]["episode_index"]) == index
        _check_values(cols, msgs)


def _check_values(cols: Any, msgs: dict[str, list[tuple[int, Any]]]) -> None:
    """The messages carry the recorded samples (float32 values exactly)."""
    src = [Source(s).name for s in cols.source.tolist()]
    assert [m["source"] for _, m in msgs["/authority"]] == src
    executed = np.array([[m["action"][k] for k in ("forward_mps", "right_mps", "down_mps",
                                                   "yaw_rate_rad_s")]
                         for _, m in msgs["/command"]], dtype=np.float32)
    np.testing.assert_array_equal(executed, cols.action)
    veh = np.array([[m["pose"]["position"][k] for k in "xyz"] for _, m in msgs["/vehicle/pose"]],
                   dtype=np.float32)
    np.testing.assert_array_equal(veh, cols.truth_vehicle_pos_ned_m)
    alt = np.array([m["altitude_m"] for _, m in msgs["/altitude"]], dtype=np.float32)
    np.testing.assert_array_equal(alt, cols.state[:, -1])
    first_tf = msgs["/tf"][0][1]
    assert (first_tf["parent_frame_id"], first_tf["child_frame_id"]) == ("world", "ned")
    q = first_tf["rotation"]
    assert math.isclose(sum(v * v for v in q.values()), 1.0)
    sec = [m["timestamp"]["sec"] * 10**9 + m["timestamp"]["nsec"] for _, m in msgs["/pad/pose"]]
    assert sec == [ns for ns, _ in msgs["/pad/pose"]]
    human = [m["human_action"]["forward_mps"] for _, m in msgs["/command"]]
    for h, s in zip(human, cols.source.tolist(), strict=True):  # NaN → null
        assert (h is None) == (s != Source.HUMAN)


def test_export_mcap_writes_the_same_files(flown_session: Path, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    ds, out = flown_session / "dataset", tmp_path / "logs"
    assert main(["dataset", "export", "--mcap", str(out), str(ds)]) == 0
    assert "3 flight logs" in capsys.readouterr().out
    for index in episode_files(ds):
        exported = out / f"episode_{index:06d}.mcap"
        assert exported.read_bytes() == flight_log_path(ds, index).read_bytes()


def _samples(ep: int, n: int, t0: float) -> list[Sample]:
    """A real-flight episode: no truth (NaN), human ticks first, then policy ticks."""
    out = []
    for f in range(n):
        human = f < n // 2
        out.append(Sample(t_s=t0 + 0.02 * f, episode_index=ep, frame_index=f,
                          kind=EpisodeKind.AUTONOMOUS,
                          source=Source.HUMAN if human else Source.POLICY,
                          state=(1.0 - 0.01 * f, 0.2, 2.0 - 0.01 * f),
                          action=(0.1, 0.0, 0.2, 0.0),
                          human_action=(0.1, 0.0, 0.2, 0.0) if human else (math.nan,) * 4,
                          uncertainty=0.01 * f, cue_leds=f % 4))
    return out


@pytest.mark.parametrize("enabled", [True, False])
def test_recorder_flight_logs_switch(tmp_path: Path, enabled: bool) -> None:
    names = ("pad_x_forward_m", "pad_y_right_m", "altitude_m")
    with Recorder(tmp_path, 3, state_names=names, flight_logs=enabled) as rec:
        for ep, n in ((0, 30), (1, 0), (2, 12)):
            rec.begin_episode(EpisodeKind.AUTONOMOUS)
            for s in _samples(ep, n, 10.0 * ep):
                rec.record(s)
            rec.end_episode(None)
        assert rec.flush(10.0)
    logs = sorted(p.name for p in (tmp_path / "flightlogs").glob("*.mcap")) if enabled else []
    assert logs == (["episode_000000.mcap", "episode_000002.mcap"] if enabled else [])
    assert (tmp_path / "flightlogs").exists() == enabled
    if not enabled:
        return
    schemas, msgs, _ = read_log(tmp_path / "flightlogs" / "episode_000002.mcap")
    assert "/vehicle/pose" not in schemas and "/pad/pose" not in schemas  # no truth
    assert schemas["/pad/observed"] == "foxglove.PoseInFrame"
    assert {t: len(m) for t, m in msgs.items()} == dict.fromkeys(schemas, 12)
    leds = [m["cue_leds"] for _, m in msgs["/cue"]]
    assert leds == [f % 4 for f in range(12)]


def test_dataset_delete_moves_the_flight_log_too(tmp_path: Path) -> None:
    names = ("pad_x_forward_m", "pad_y_right_m", "altitude_m")
    with Recorder(tmp_path, 3, state_names=names, flight_logs=True) as rec:
        for ep in (0, 1):
            rec.begin_episode(EpisodeKind.AUTONOMOUS)
            for s in _samples(ep, 8, 10.0 * ep):
                rec.record(s)
            rec.end_episode(None)
    assert main(["dataset", "delete", str(tmp_path), "1"]) == 0
    assert not flight_log_path(tmp_path, 1).exists()
    assert (tmp_path / "deleted" / "episode_000001.mcap").is_file()
    assert flight_log_path(tmp_path, 0).is_file()
    assert read_episode_record(episode_files(tmp_path)[0]).length == 8


def test_an_episode_rebuilt_from_its_journal_gets_its_log(tmp_path: Path) -> None:
    """kill -9 mid-episode leaves only the journal; the next open rebuilds the episode and
    writes its flight log (interrupted: the ticks the journal kept)."""
    from aerolearn.data.journal import journal_path

    names = ("pad_x_forward_m", "pad_y_right_m", "altitude_m")
    with Recorder(tmp_path, 3, state_names=names, flight_logs=True) as rec:
        rec.begin_episode(EpisodeKind.AUTONOMOUS)
        for s in _samples(0, 20, 0.0):
            rec.record(s)
        assert rec.flush()
        journal = journal_path(tmp_path / "journal", 0)
        data = journal.read_bytes()  # as kill -9 would leave it
    journal.write_bytes(data)
    for leftover in ((tmp_path / "data").glob("*.parquet"), (tmp_path / FOLDER).glob("*")):
        for p in leftover:  # close() wrote them; kill -9 would not
            p.unlink()
    with Recorder(tmp_path, 3, state_names=names, flight_logs=True) as rec:
        assert rec.recovery.journals_recovered == (0,)
    _, msgs, meta = read_log(flight_log_path(tmp_path, 0))
    assert json.loads(meta["aerolearn.episode"]["interrupted"]) is True
    assert {len(m) for m in msgs.values()} == {20}


def test_world_to_ned_rotation_maps_the_axes() -> None:
    """The /tf rotation takes NED axes to Foxglove's ENU world: north → y, east → x,
    down → -z (the frame Foxglove draws the ned poses in)."""
    from aerolearn.data.flightlog import _ENU_TO_NED

    q = np.array([_ENU_TO_NED[k] for k in "xyzw"])
    x, y, z, w = q
    rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                    [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                    [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    np.testing.assert_allclose(rot @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(rot @ [0, 1, 0], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(rot @ [0, 0, 1], [0, 0, -1], atol=1e-12)


@pytest.mark.parametrize("names", [("pad_x_forward_m", "pad_y_right_m", "yaw_rad", "altitude_m"),
                                   ("pad_x_forward_m", "pad_y_right_m", "yaw_sin", "yaw_cos",
                                    "altitude_m")])
def test_vehicle_pose_carries_the_recorded_yaw(tmp_path: Path, names: tuple[str, ...]) -> None:
    from aerolearn.data.buffer import SampleColumns
    from aerolearn.data.dataset import build_record
    from aerolearn.data.flightlog import write_flight_log

    yaws = [-3.0, -0.5, 0.0, 1.2, 3.1]
    samples = []
    for f, yaw in enumerate(yaws):
        enc = (yaw,) if "yaw_rad" in names else (math.sin(yaw), math.cos(yaw))
        samples.append(Sample(t_s=0.02 * f, episode_index=0, frame_index=f,
                              kind=EpisodeKind.AUTONOMOUS, source=Source.POLICY,
                              state=(1.0, 0.5, *enc, 2.0), action=(0.0,) * 4,
                              truth_vehicle_pos_ned_m=(1.0, 2.0, -2.0),
                              truth_pad_pos_ned_m=(0.0, 0.0, 0.0)))
    cols = SampleColumns.from_samples(samples, len(names))
    rec = build_record(cols, 0, EpisodeKind.AUTONOMOUS, EpisodeMeta(), None, interrupted=False,
                       dataset_from_index=0)
    _, msgs, _ = read_log(write_flight_log(tmp_path, cols, rec, names))
    for (_, m), yaw in zip(msgs["/vehicle/pose"], yaws, strict=True):
        q = m["pose"]["orientation"]
        got = 2 * math.atan2(q["z"], q["w"])
        assert abs(math.remainder(got - yaw, 2 * math.pi)) < 1e-5
    assert [m["altitude_m"] for _, m in msgs["/altitude"]] == [2.0] * 5
