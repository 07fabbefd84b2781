"""``dataset delete`` and ``dataset merge``: what they change, what they refuse (one line,
exit 2, nothing touched), and that the result reopens in the daemon's own recorder."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from aerolearn.cli import main
from aerolearn.core.types import EpisodeKind, Sample, Source
from aerolearn.data.buffer import SampleColumns
from aerolearn.data.dataset import (
    DatasetWriter,
    EpisodeMeta,
    build_record,
    episode_files,
    load_dataset,
    read_episodes_jsonl,
)
from aerolearn.data.recorder import Recorder

NAMES = ("pad_rel_x_m", "pad_rel_y_m", "altitude_m")


def make(root: Path, lengths: list[int], *, offset: float = 0.0,
         names: tuple[str, ...] = NAMES, fps: float = 50.0) -> None:
    w = DatasetWriter(root, names, fps)
    start = 0
    for ep, n in enumerate(lengths):
        kind = EpisodeKind.DEMONSTRATION if ep % 2 == 0 else EpisodeKind.AUTONOMOUS
        samples = [Sample(t_s=10.0 * ep + 0.02 * f, episode_index=ep, frame_index=f, kind=kind,
                          source=Source.HUMAN if kind == EpisodeKind.DEMONSTRATION
                          else Source.POLICY,
                          state=(offset + ep, float(f), 1.0)[: len(names)],
                          action=(offset + ep, 0.0, 0.1 * f, 0.0))
                   for f in range(n)]
        cols = SampleColumns.from_samples(samples, len(names))
        w.write_episode(cols, build_record(cols, ep, kind, EpisodeMeta(note=f"ep{ep}"), None,
                                           interrupted=False, dataset_from_index=start))
        start += n


def _one_line_exit_2(argv: list[str], needle: str, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and needle in err[0], err


def test_delete_moves_the_file_aside_and_rebuilds_meta(tmp_path: Path) -> None:
    ds = tmp_path / "ds"
    make(ds, [5, 6, 7])
    assert main(["dataset", "delete", str(ds), "1"]) == 0
    assert list(episode_files(ds)) == [0, 2]
    assert (ds / "deleted/episode_000001.parquet").is_file()  # nothing destroyed
    recs, dropped = read_episodes_jsonl(ds / "meta/episodes.jsonl")
    assert [r.episode_index for r in recs] == [0, 2] and dropped == 0
    info = json.loads((ds / "meta/info.json").read_text())
    assert info["total_episodes"] == 2 and info["total_frames"] == 12
    rec = Recorder.open(ds, 3, state_names=NAMES)  # the daemon reopens it as it is
    try:
        assert [s.episode_index for s in rec.buffer.episodes()] == [0, 2]
        assert rec.recovery.journals_recovered == ()
    finally:
        rec.close()


async def test_delete_refuses_a_folder_a_daemon_records_into(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ds = tmp_path / "ds"
    make(ds, [5, 6])
    rec = Recorder.open(ds, 3, state_names=NAMES)
    try:
        _one_line_exit_2(["dataset", "delete", str(ds), "0"], "in use", capsys)
    finally:
        await rec.aclose()
    assert list(episode_files(ds)) == [0, 1]


@pytest.mark.parametrize(("args", "needle"), [
    (["DS", "7"], "EPISODE 7"),
    (["DS", "-1"], "EPISODE -1"),
    (["NOWHERE", "0"], "not a dataset folder"),
])
def test_delete_bad_input(args: list[str], needle: str, tmp_path: Path,
                          capsys: pytest.CaptureFixture[str]) -> None:
    ds = tmp_path / "ds"
    make(ds, [5, 6])
    before = sorted(p.name for p in (ds / "data").iterdir())
    argv = [str(ds) if a == "DS" else str(tmp_path / "x") if a == "NOWHERE" else a for a in args]
    _one_line_exit_2(["dataset", "delete", *argv], needle, capsys)
    assert sorted(p.name for p in (ds / "data").iterdir()) == before


def test_merge_renumbers_a_then_b(tmp_path: Path) -> None:
    a, b, out = tmp_path / "a", tmp_path / "b", tmp_path / "out"
    make(a, [4, 5])
    make(b, [6, 3, 2], offset=100.0)
    assert main(["dataset", "merge", str(out), str(a), str(b)]) == 0
    got = load_dataset(out)
    assert [len(c) for c in got] == [4, 5, 6, 3, 2]
    assert [int(c.episode_index[0]) for c in got] == [0, 1, 2, 3, 4]
    src = load_dataset(a) + load_dataset(b)
    for g, s in zip(got, src, strict=True):
        np.testing.assert_array_equal(g.action, s.action)
        np.testing.assert_array_equal(g.source, s.source)
    recs, _ = read_episodes_jsonl(out / "meta/episodes.jsonl")
    assert [r.dataset_from_index for r in recs] == [0, 4, 9, 15, 18]
    assert recs[2].meta.note == "ep0; merged from b episode 0"
    assert [r.kind for r in recs] == [EpisodeKind.DEMONSTRATION, EpisodeKind.AUTONOMOUS,
                                      EpisodeKind.DEMONSTRATION, EpisodeKind.AUTONOMOUS,
                                      EpisodeKind.DEMONSTRATION]
    assert len(load_dataset(a)) == 2 and len(load_dataset(b)) == 3  # inputs untouched


@pytest.mark.parametrize(("case", "needle"), [
    ("out_exists", "OUT"), ("same", "same dataset"), ("names", "different states"),
    ("fps", "fps"), ("journal", "unrecovered journal"), ("b_missing", "B "),
])
def test_merge_bad_input(case: str, needle: str, tmp_path: Path,
                         capsys: pytest.CaptureFixture[str]) -> None:
    a, b, out = tmp_path / "a", tmp_path / "b", tmp_path / "out"
    make(a, [4])
    if case != "b_missing":
        make(b, [3], names=("x_m", "y_m", "z_m") if case == "names" else NAMES,
             fps=25.0 if case == "fps" else 50.0)
    if case == "out_exists":
        out.mkdir()
    if case == "journal":
        (b / "journal").mkdir()
        (b / "journal/episode_000009.journal").write_bytes(b"partial")
    _one_line_exit_2(["dataset", "merge", str(out), str(a), str(a if case == "same" else b)],
                     needle, capsys)
    assert (not out.exists() or case == "out_exists") and not (tmp_path / ".out.partial").exists()
