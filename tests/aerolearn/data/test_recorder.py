"""Recorder: episode lifecycle, recovery on open, kill -9 of a recording process, disk errors."""

from __future__ import annotations

import dataclasses
import errno
import math
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from aerolearn.core.errors import JournalError
from aerolearn.core.types import EpisodeKind, LandingOutcome, StartPose
from aerolearn.data.buffer import SampleColumns
from aerolearn.data.dataset import (
    episode_path,
    load_dataset,
    read_episode,
    read_episode_record,
    read_episodes_jsonl,
)
from aerolearn.data.dataset_info import dataset_info
from aerolearn.data.diskio import DiskIO
from aerolearn.data.journal import JournalConfig
from aerolearn.data.journal_format import journal_path, read_journal
from aerolearn.data.recorder import EpisodeMeta, Recorder

# Shared by this process and the child: how sample ``f`` of episode ``ep`` looks.
GEN = """
from aerolearn.core.types import EpisodeKind, Sample, Source

def make(ep, f, t):
    kind = EpisodeKind.DEMONSTRATION if ep < 3 else EpisodeKind.AUTONOMOUS
    human = ep < 3 or f % 5 == 0
    act = (0.01 * f, -0.5, 0.25 * ep, 0.1)
    return Sample(t_s=t, episode_index=ep, frame_index=f, kind=kind,
                  source=Source.HUMAN if human else Source.POLICY,
                  state=(0.01 * f, float(ep), -0.02 * f, 1.5), action=act,
                  human_action=act if human else (float("nan"),) * 4,
                  policy_mean=(0.3, 0.0, 0.0, 0.0), uncertainty=0.002 * ep,
                  cue_leds=f % 4, policy_version=ep)

def outcome(ep):
    return LandingOutcome(True, ep != 1, 0.01 * ep, 0.0, 0.01 * ep, 0.2, 1.0, "touchdown")
"""
_ns: dict[str, Any] = {}
exec("from aerolearn.core.types import LandingOutcome\n" + GEN, _ns)
make, outcome = _ns["make"], _ns["outcome"]

CHILD = """
import sys, time
from aerolearn.data.journal import JournalConfig
from aerolearn.data.recorder import EpisodeMeta, Recorder
from aerolearn.core.types import EpisodeKind, LandingOutcome, StartPose
""" + GEN + """
rec = Recorder.open(sys.argv[1], 4, JournalConfig(fsync_interval_s=1.0, batch_interval_s=0.1))
for _ in range(3):
    ep = rec.begin_episode(EpisodeKind.DEMONSTRATION, EpisodeMeta(StartPose(1.0, 2.0, 3.0)))
    for f in range(40 + ep):
        rec.record(make(ep, f, 1000.0 * (ep + 1) + 0.02 * f))
    rec.end_episode(outcome(ep))
ep = rec.begin_episode(EpisodeKind.AUTONOMOUS, EpisodeMeta(note="killed"))
f = 0
while True:
    t = time.time()
    rec.record(make(ep, f, t))
    if f % 10 == 0:
        print("REC", f, repr(t), flush=True)
    f += 1
    time.sleep(0.008)
"""


def expected(ep: int) -> SampleColumns:
    return SampleColumns.from_samples(
        [make(ep, f, 1000.0 * (ep + 1) + 0.02 * f) for f in range(40 + ep)], 4)


def _lines(proc: subprocess.Popen[str]) -> queue.Queue[str | None]:
    q: queue.Queue[str | None] = queue.Queue()

    def pump() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            q.put(line)
        q.put(None)  # the child exited

    threading.Thread(target=pump, daemon=True).start()
    return q


@pytest.mark.faults
def test_kill_9_mid_episode_loses_at_most_a_second_and_nothing_earlier(tmp_path: Path) -> None:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(tmp_path)], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        lines, frame = _lines(proc), -1
        t_kill = math.nan
        while frame < 80:  # ~0.7 s into the interrupted episode
            line = lines.get(timeout=60)
            if line is None:
                break  # the child died early: its stderr is shown below
            frame = int(line.split()[1])
        else:
            t_kill = time.time()
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        assert proc.stdout is not None and proc.stderr is not None
        proc.stdout.close()
        err = proc.stderr.read()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL, err
    assert journal_path(tmp_path / "journal", 3).exists()
    before = {p.name: p.read_bytes() for p in (tmp_path / "data").glob("*.parquet")}

    rec = Recorder.open(tmp_path, 4)
    try:
        assert 3 in rec.recovery.journals_recovered and not rec.recovery.errors
        for ep in range(3):  # earlier episodes: identical, and their files not rewritten
            path = episode_path(tmp_path, ep)
            assert read_episode(path).equals(expected(ep))
            assert rec.buffer.episode_arrays(ep).equals(expected(ep))
            meta = read_episode_record(path)
            assert meta.outcome == outcome(ep) and not meta.interrupted
            assert meta.meta.start_pose == StartPose(1.0, 2.0, 3.0)
            if path.name in before:
                assert path.read_bytes() == before[path.name]
        got = read_episode(episode_path(tmp_path, 3))
        n = len(got)
        assert list(got.frame_index) == list(range(n)) and n > frame - 100
        want = SampleColumns.from_samples([make(3, f, t) for f, t in enumerate(got.t_s)], 4)
        assert got.equals(want)
        assert 0.0 <= t_kill - got.t_s[-1] <= 1.0  # lost at most the last second
        assert rec.buffer.episode_arrays(3).equals(got)
        meta3 = read_episode_record(episode_path(tmp_path, 3))
        assert meta3.interrupted and meta3.outcome is None and meta3.meta.note == "killed"
        assert meta3.dataset_from_index == 40 + 41 + 42
        assert not any((tmp_path / "journal").iterdir())
        assert rec.begin_episode(EpisodeKind.AUTONOMOUS) == 4
    finally:
        rec.close()
    info = dataset_info(tmp_path)
    # episode 4 had no ticks: no file (no 0-row episodes)
    assert info.episodes == 4 and info.interrupted == 1 and info.meta_consistent
    assert not episode_path(tmp_path, 4).exists()


class FlakyIO(DiskIO):
    """Real files; every write fails with ENOSPC while ``full`` is set."""

    def __init__(self) -> None:
        self.full = False

    def pwrite(self, fd: int, data: bytes | bytearray | memoryview, offset: int) -> int:
        if self.full:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return super().pwrite(fd, data, offset)


FAST = JournalConfig(fsync_interval_s=0.2, batch_interval_s=0.02, retry_interval_s=0.05,
                     close_timeout_s=2.0)


def record_episode(rec: Recorder, kind: EpisodeKind, n: int, t0: float) -> int:
    """Record ``n`` samples shaped like ``make``'s demonstration (or autonomous) episode."""
    ep = rec.begin_episode(kind, EpisodeMeta(pad_summary="static"))
    like = 0 if kind == EpisodeKind.DEMONSTRATION else 3
    for f in range(n):
        rec.record(dataclasses.replace(make(like, f, t0 + 0.02 * f), episode_index=ep, kind=kind))
    return ep


@pytest.mark.faults
def test_disk_full_keeps_recording_in_memory_and_reports(tmp_path: Path) -> None:
    io = FlakyIO()
    rec = Recorder.open(tmp_path, 4, FAST, io=io)
    record_episode(rec, EpisodeKind.DEMONSTRATION, 20, 0.0)
    rec.end_episode(outcome(0))
    assert rec.flush()
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    io.full = True
    record_episode(rec, EpisodeKind.DEMONSTRATION, 30, 10.0)
    rec.end_episode(outcome(1))
    record_episode(rec, EpisodeKind.AUTONOMOUS, 10, 20.0)
    assert not rec.flush()
    st = rec.status()
    assert st.journal.failing and st.journal.error_count > 0 and "No space" in st.journal.last_error
    assert st.journal.pending_episodes == 1 and st.journal.queued_samples == 40
    assert st.buffer_samples == 60 and len(rec.buffer.training_arrays()[0]) == 20 + 30 + 2
    assert "FAILING" in str(st)
    assert all(p.read_bytes() == b for p, b in before.items())  # earlier files intact
    assert not episode_path(tmp_path, 1).exists()
    io.full = False
    assert any(rec.flush() for _ in range(5))
    assert read_episode(episode_path(tmp_path, 1)).equals(rec.buffer.episode_arrays(1))
    assert not journal_path(tmp_path / "journal", 1).exists()
    assert len(read_journal(journal_path(tmp_path / "journal", 2)).samples) == 10
    assert not rec.status().journal.failing
    rec.close()  # ends episode 2 as interrupted
    assert rec.data_lost == ""  # the disk came back: everything reached it
    with Recorder.open(tmp_path, 4, FAST) as again:
        assert [s.length for s in again.buffer.episodes()] == [20, 30, 10]
        assert read_episode_record(episode_path(tmp_path, 2)).interrupted
        assert not again.recovery.journals_recovered


@pytest.mark.faults
def test_recovery_repairs_meta_and_sets_aside_junk(tmp_path: Path) -> None:
    with Recorder.open(tmp_path, 4, FAST) as rec:
        for k in range(3):
            record_episode(rec, EpisodeKind.DEMONSTRATION, 5 + k, 10.0 * k)
            rec.end_episode(outcome(k))
    jsonl = tmp_path / "meta" / "episodes.jsonl"
    text = jsonl.read_text()
    jsonl.write_text(text[: len(text) - 30])  # torn last line
    (tmp_path / "data" / ".episode_000003.parquet.tmp").write_bytes(b"PAR1 half")
    (tmp_path / "journal" / "episode_000007.journal").write_bytes(b"ALJ")  # torn header
    (tmp_path / "journal" / "episode_000008.journal").write_bytes(b"")
    with Recorder.open(tmp_path, 4, FAST) as rec:
        rep = rec.recovery
        assert rep.meta_rebuilt and rep.episodes_loaded == 3 and rep.samples_loaded == 18
        assert len(rep.journals_discarded) == 2 and not rep.errors
        assert rec.begin_episode(EpisodeKind.AUTONOMOUS) == 9  # after every index seen
        rec.record(dataclasses.replace(make(3, 0, 50.0), episode_index=9))
        rec.end_episode(None)
    recs, dropped = read_episodes_jsonl(jsonl)
    assert [r.episode_index for r in recs] == [0, 1, 2, 9] and dropped == 0
    assert not list((tmp_path / "data").glob(".*.tmp"))
    assert (tmp_path / "journal" / "episode_000007.journal.corrupt").exists()
    assert not (tmp_path / "journal" / "episode_000008.journal").exists()


def test_record_checks_and_one_recorder_per_directory(tmp_path: Path) -> None:
    rec = Recorder.open(tmp_path, 4, FAST)
    try:
        with pytest.raises(ValueError, match="no episode"):
            rec.record(make(0, 0, 0.0))
        ep = rec.begin_episode(EpisodeKind.DEMONSTRATION)
        rec.record(make(ep, 0, 0.0))
        with pytest.raises(ValueError, match="frame 1"):
            rec.record(make(ep, 2, 0.04))
        with pytest.raises(ValueError, match="still open"):
            rec.begin_episode(EpisodeKind.DEMONSTRATION)
        with pytest.raises(JournalError, match="in use"):
            Recorder.open(tmp_path, 4, FAST)
        assert rec.next_frame_index == 1 and rec.current_episode == 0
    finally:
        rec.close()
    with pytest.raises(JournalError, match="state width 4"):
        Recorder.open(tmp_path, 5, FAST)


async def test_aclose_flushes_an_open_episode_as_interrupted(tmp_path: Path) -> None:
    rec = Recorder.open(tmp_path, 4, FAST, state_names=("a_m", "b_m", "yaw_rad", "alt_m"))
    ep = rec.begin_episode(EpisodeKind.DEMONSTRATION, EpisodeMeta(policy_version=4))
    for f in range(12):
        rec.record(make(ep, f, f * 0.02))
    st = await rec.aclose()
    assert st.journal.queued_samples == 0 and not st.journal.running
    record = read_episode_record(episode_path(tmp_path, 0))
    assert record.interrupted and record.length == 12 and record.meta.policy_version == 4
    assert not any((tmp_path / "journal").iterdir())


def test_outcome_round_trip_and_no_file_for_an_episode_without_ticks(tmp_path: Path) -> None:
    out = LandingOutcome(False, False, 1.0, 2.0, 2.236, 0.0, 30.0, "timeout")
    with Recorder.open(tmp_path, 4, FAST) as rec:
        rec.begin_episode(EpisodeKind.BASELINE, EpisodeMeta(pad_summary="moving 0.25 m/s"))
        rec.end_episode(out)  # no tick: no file, no line
        ep = record_episode(rec, EpisodeKind.BASELINE, 3, 5.0)
        rec.end_episode(out)
        rec.begin_episode(EpisodeKind.AUTONOMOUS)  # open, no tick, then closed: nothing
    assert not episode_path(tmp_path, 0).exists() and not episode_path(tmp_path, 2).exists()
    record = read_episode_record(episode_path(tmp_path, ep))
    assert record.length == 3 and record.outcome == out and record.kind == EpisodeKind.BASELINE
    assert [r.episode_index for r in read_episodes_jsonl(tmp_path / "meta" / "episodes.jsonl")[0]
            ] == [ep]
    assert not any((tmp_path / "journal").iterdir())
    with Recorder.open(tmp_path, 4, FAST) as rec:
        assert len(rec.buffer) == 3 and rec.begin_episode(EpisodeKind.DEMONSTRATION) == 2


@pytest.mark.faults
def test_unreadable_episode_file_is_reported_and_left_alone(tmp_path: Path) -> None:
    with Recorder.open(tmp_path, 4, FAST) as rec:
        for k in range(2):
            record_episode(rec, EpisodeKind.DEMONSTRATION, 6, 10.0 * k)
            rec.end_episode(outcome(k))
    bad = episode_path(tmp_path, 0)
    bad.write_bytes(b"not parquet")
    stray = journal_path(tmp_path / "journal", 0)
    stray.write_bytes(b"ALJRNL")
    with Recorder.open(tmp_path, 4, FAST) as rec:
        assert [s.episode_index for s in rec.buffer.episodes()] == [1]
        assert len(rec.recovery.errors) == 2 and "episode_000000" in rec.recovery.errors[0]
        assert rec.begin_episode(EpisodeKind.DEMONSTRATION) == 2
    assert bad.read_bytes() == b"not parquet" and stray.read_bytes() == b"ALJRNL"


def _flip_bit(path: Path, bit: int) -> None:
    data = bytearray(path.read_bytes())
    data[bit // 8] ^= 1 << (bit % 8)
    path.write_bytes(bytes(data))


@pytest.mark.faults
def test_a_flipped_bit_in_a_finished_episode_is_refused_naming_the_file(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    with Recorder.open(tmp_path, 4, FAST) as rec:
        for k in range(3):
            record_episode(rec, EpisodeKind.DEMONSTRATION, 30, 10.0 * k)
            rec.end_episode(outcome(k))
    listed, _ = read_episodes_jsonl(tmp_path / "meta" / "episodes.jsonl")
    assert all(len(r.sha256) == 64 for r in listed)  # sha256 of every finished file
    bad = episode_path(tmp_path, 1)
    _flip_bit(bad, 8 * (bad.stat().st_size // 2))  # mid-file: inside the column data
    for _ in range(2):  # refused again on the next start: its hash line is kept
        with caplog.at_level("WARNING"), Recorder.open(tmp_path, 4, FAST) as rec:
            assert [s.episode_index for s in rec.buffer.episodes()] == [0, 2]
            assert len(rec.recovery.errors) == 1
            assert "episode_000001.parquet" in rec.recovery.errors[0]
            assert "checksum mismatch" in rec.recovery.errors[0]
        warned = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
        assert any("episode_000001.parquet" in m and "checksum" in m for m in warned)
        caplog.clear()
    with pytest.raises(JournalError, match="episode_000001.parquet: checksum mismatch"):
        load_dataset(tmp_path)
    info = dataset_info(tmp_path)
    assert info.episodes == 2 and info.frames == 60
    assert len(info.unreadable) == 1 and "episode_000001.parquet" in info.unreadable[0]
    assert "WARNING: 1 unreadable episode files" in str(info)


@pytest.mark.faults
def test_every_single_bit_flip_of_an_episode_file_is_refused(tmp_path: Path) -> None:
    with Recorder.open(tmp_path, 4, FAST) as rec:
        record_episode(rec, EpisodeKind.DEMONSTRATION, 200, 0.0)
        rec.end_episode(outcome(0))
    path = episode_path(tmp_path, 0)
    sha = read_episodes_jsonl(tmp_path / "meta" / "episodes.jsonl")[0][0].sha256
    clean = path.read_bytes()
    rng = np.random.default_rng(7)
    bits = rng.choice(8 * len(clean), size=300, replace=False)
    refused = 0
    for bit in bits:
        path.write_bytes(clean)
        _flip_bit(path, int(bit))
        with pytest.raises(JournalError, match="episode_000000.parquet"):
            read_episode(path, sha)
        refused += 1
    assert refused == 300
    path.write_bytes(clean)
    assert len(read_episode(path, sha)) == 200


@pytest.mark.faults
def test_a_discarded_journal_is_a_warning_and_counted(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    with Recorder.open(tmp_path, 4, FAST) as rec:
        record_episode(rec, EpisodeKind.DEMONSTRATION, 30, 0.0)
        rec.end_episode(outcome(0))
        record_episode(rec, EpisodeKind.DEMONSTRATION, 30, 10.0)
        assert rec.flush()
        journal = journal_path(tmp_path / "journal", 1)
        data = journal.read_bytes()  # as kill -9 would leave it
    journal.write_bytes(data[:10] + bytes([data[10] ^ 0x04]) + data[11:])  # header bit flip
    (tmp_path / "data" / "episode_000001.parquet").unlink()  # close() wrote it; kill -9 would not
    with caplog.at_level("WARNING"), Recorder.open(tmp_path, 4, FAST) as rec:
        assert rec.recovery.journals_lost and "episode_000001.journal" in (
            rec.recovery.journals_lost[0])
    assert any("journal discarded" in r.getMessage() and "episode_000001" in r.getMessage()
               for r in caplog.records if r.levelname == "WARNING")
    info = dataset_info(tmp_path)
    assert info.discarded_journals == ("episode_000001.journal.corrupt",)
    assert "WARNING: 1 journals discarded" in str(info)


@pytest.mark.faults
def test_data_still_in_memory_at_close_is_reported_as_lost(tmp_path: Path) -> None:
    io = FlakyIO()
    rec = Recorder.open(tmp_path, 4, dataclasses.replace(FAST, close_timeout_s=0.3), io=io)
    io.full = True
    record_episode(rec, EpisodeKind.DEMONSTRATION, 25, 0.0)
    rec.close()
    assert rec.data_lost.startswith("25 ticks in no file") and "No space" in rec.data_lost
