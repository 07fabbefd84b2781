"""Journal: record format, torn-tail recovery, the writer thread and its disk-error handling."""

from __future__ import annotations

import dataclasses
import errno
import math
import os
import struct
import threading
import zlib
from pathlib import Path

import numpy as np
import pytest

from aerolearn.core.errors import ConfigError, JournalError
from aerolearn.core.types import EpisodeKind, Sample, Source
from aerolearn.data.buffer import SampleColumns
from aerolearn.data.diskio import DiskIO
from aerolearn.data.journal import JournalConfig, JournalWriter, fsync_due
from aerolearn.data.journal_format import (
    RecordCodec,
    encode_end,
    encode_header,
    journal_path,
    read_journal,
    recover_journal,
)

DIM = 5
FAST = JournalConfig(fsync_interval_s=0.2, batch_interval_s=0.02, retry_interval_s=0.05,
                     close_timeout_s=2.0)


def sample(frame: int, ep: int = 7) -> Sample:
    return Sample(
        t_s=1.7e9 + frame / 50, episode_index=ep, frame_index=frame,
        kind=EpisodeKind.AUTONOMOUS, source=Source(frame % 4),
        state=tuple(0.1 * frame + k for k in range(DIM)), action=(0.5, -0.25, 0.125, 1 / 3),
        policy_mean=(0.1, 0.2, 0.3, 0.4), uncertainty=0.07, cue_leds=frame % 4,
        cue_buzzer=frame % 2 == 1, policy_version=-1 if frame % 3 else 12,
        truth_pad_pos_ned_m=(3.0, -1.0, 0.0),
    )


def same(a: list[Sample], b: list[Sample]) -> bool:
    """Equal once both are in the stored float32 precision (NaN equal to NaN)."""
    return SampleColumns.from_samples(a, DIM).equals(SampleColumns.from_samples(b, DIM))


def journal_bytes(n: int, end: bool = False) -> bytes:
    codec = RecordCodec(DIM)
    data = encode_header(7, DIM, b'{"kind": "AUTONOMOUS"}')
    data += b"".join(codec.encode(sample(f)) for f in range(n))
    return data + (encode_end(b'{"outcome": null}') if end else b"")


def test_record_round_trip_and_size() -> None:
    codec = RecordCodec(DIM)
    assert codec.record_size == 150 + 4 * DIM
    assert RecordCodec(DIM, version=2).record_size == 142 + 4 * DIM
    assert RecordCodec(DIM, version=1).record_size == 124 + 4 * DIM
    s = sample(3)
    rec = codec.encode(s)
    assert len(rec) == codec.record_size
    back = codec.decode(rec, 0)
    assert back is not None and same([back], [s])
    assert back.policy_version == 12 and back.source is Source.FAILSAFE
    assert math.isnan(back.human_action[2]) and back.t_s == s.t_s  # float64 kept exactly
    big = codec.decode(codec.encode(dataclasses.replace(s, state=(1e39, 0, 0, 0, -1e40))), 0)
    assert big is not None and big.state[0] == math.inf and big.state[4] == -math.inf


def test_every_truncation_recovers_the_complete_prefix(tmp_path: Path) -> None:
    full = journal_bytes(4, end=True)
    codec = RecordCodec(DIM)
    header_len = len(encode_header(7, DIM, b'{"kind": "AUTONOMOUS"}'))
    clean = {0, len(full), *(header_len + k * codec.record_size for k in range(5))}
    p = tmp_path / "j.journal"
    p.write_bytes(full)
    for cut in range(len(full), -1, -1):
        os.truncate(p, cut)
        got = read_journal(p)
        whole = max(0, min(4, (cut - header_len) // codec.record_size))
        assert len(got.samples) == (whole if cut >= header_len else 0), cut
        assert got.end_json == (b'{"outcome": null}' if cut == len(full) else None)
        assert got.torn == (cut not in clean), cut
    p.write_bytes(full)
    assert same(recover_journal(p), [sample(f) for f in range(4)])


def test_corrupt_record_stops_recovery_there(tmp_path: Path) -> None:
    data = bytearray(journal_bytes(6))
    codec = RecordCodec(DIM)
    first = len(data) - 6 * codec.record_size
    data[first + 3 * codec.record_size + 40] ^= 0x01  # one flipped bit in record 3
    p = tmp_path / "j.journal"
    p.write_bytes(bytes(data) + b"garbage")
    got = read_journal(p)
    assert [s.frame_index for s in got.samples] == [0, 1, 2] and got.torn
    assert got.valid_bytes == first + 3 * codec.record_size


def test_bad_header_yields_nothing_and_new_version_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "j.journal"
    data = bytearray(journal_bytes(2))
    data[12] ^= 0xFF  # state_dim field: header CRC fails
    p.write_bytes(bytes(data))
    got = read_journal(p)
    assert got.episode_index is None and got.samples == () and got.torn
    v4 = bytearray(journal_bytes(2))
    struct.pack_into("<H", v4, 8, 4)
    hdr_end = len(encode_header(7, DIM, b'{"kind": "AUTONOMOUS"}')) - 4
    struct.pack_into("<I", v4, hdr_end, zlib.crc32(bytes(v4[:hdr_end])))
    p.write_bytes(bytes(v4))
    with pytest.raises(JournalError, match="version 4"):
        read_journal(p)


def test_version_1_journal_still_recovers_with_why_not_recorded(tmp_path: Path) -> None:
    """A journal left by the previous format (no why fields) after an upgrade: its ticks
    come back whole, the why fields at their "not recorded" defaults."""
    v1 = RecordCodec(DIM, version=1)
    data = encode_header(7, DIM, b'{"kind": "AUTONOMOUS"}', version=1)
    data += b"".join(v1.encode(sample(f)) for f in range(3))
    p = tmp_path / "old.journal"
    p.write_bytes(data + encode_end(b'{"outcome": null}'))
    got = read_journal(p)
    assert not got.torn and got.end_json == b'{"outcome": null}'
    assert same(list(got.samples), [sample(f) for f in range(3)])
    assert all(s.authority == -1 and math.isnan(s.telemetry_age_s) for s in got.samples)


def test_pad_velocity_round_trips_and_a_version_2_journal_reads_it_as_not_recorded(
        tmp_path: Path) -> None:
    s = dataclasses.replace(sample(1), pad_vel_heading_est_mps=(0.25, -0.125))
    codec = RecordCodec(DIM)
    back = codec.decode(codec.encode(s), 0)
    assert back is not None and back.pad_vel_heading_est_mps == (0.25, -0.125)
    v2 = RecordCodec(DIM, version=2)
    data = encode_header(7, DIM, b'{"kind": "AUTONOMOUS"}', version=2)
    p = tmp_path / "v2.journal"
    p.write_bytes(data + b"".join(v2.encode(sample(f)) for f in range(3)))
    got = read_journal(p)
    assert [x.frame_index for x in got.samples] == [0, 1, 2]
    assert all(math.isnan(v) for x in got.samples for v in x.pad_vel_heading_est_mps)


def test_why_fields_round_trip_through_the_journal() -> None:
    from aerolearn.core.types import HoldReason

    s = dataclasses.replace(sample(2), hold_reason=HoldReason.STALE_PAD,
                            envelope_clamp_mask=9, deadline_missed=True,
                            telemetry_age_s=0.02, pad_obs_age_s=math.inf,
                            gamepad_connected=True, gamepad_trigger=True, gamepad_age_s=0.5,
                            authority=2)
    codec = RecordCodec(DIM)
    back = codec.decode(codec.encode(s), 0)
    assert back is not None and same([back], [s])
    assert back.hold_reason is HoldReason.STALE_PAD and back.pad_obs_age_s == math.inf
    assert (back.envelope_clamp_mask, back.deadline_missed, back.authority) == (9, True, 2)


def test_fsync_schedule_keeps_data_age_under_the_interval() -> None:
    cfg = JournalConfig(fsync_interval_s=1.0, batch_interval_s=0.1)
    assert not fsync_due(5.0, None, cfg)
    assert not fsync_due(5.85, 5.0, cfg)
    assert fsync_due(5.9, 5.0, cfg)  # waiting one more batch would pass 1 s
    with pytest.raises(ConfigError, match="batch_interval_s"):
        JournalConfig(fsync_interval_s=0.1, batch_interval_s=0.5)
    with pytest.raises(ConfigError, match="retry_interval_s"):
        JournalConfig(retry_interval_s=0.0)


class FlakyIO(DiskIO):
    """Real files, but writes can be made short or failing, and fsync failing once."""

    def __init__(self) -> None:
        self.fail_writes = False
        self.short_writes = False
        self.fail_fsync_once = False
        self.fsyncs = 0

    def pwrite(self, fd: int, data: bytes | bytearray | memoryview, offset: int) -> int:
        if self.fail_writes:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        if self.short_writes and len(data) > 1:
            data = bytes(data[: len(data) // 2])
        return super().pwrite(fd, data, offset)

    def fsync(self, fd: int) -> None:
        if self.fail_fsync_once:
            self.fail_fsync_once = False
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        self.fsyncs += 1
        super().fsync(fd)


def run_writer(tmp_path: Path, io: DiskIO) -> JournalWriter:
    w = JournalWriter(tmp_path, DIM, FAST, io)
    w.start()
    w.begin_episode(7, b'{"kind": "AUTONOMOUS"}')
    return w


def test_writer_puts_every_sample_on_disk_with_short_writes(tmp_path: Path) -> None:
    io = FlakyIO()
    io.short_writes = True
    w = run_writer(tmp_path, io)
    for f in range(30):
        w.append(sample(f))
    assert w.flush(5.0)
    st = w.status()
    assert (st.queued_samples, st.written_samples, st.error_count) == (0, 30, 0)
    assert st.fsync_age_s == 0.0 and io.fsyncs >= 1
    got = read_journal(journal_path(tmp_path, 7))
    assert not got.torn and got.meta_json == b'{"kind": "AUTONOMOUS"}'
    assert same(list(got.samples), [sample(f) for f in range(30)])
    w.close()
    assert not w.status().running


def test_write_errors_keep_data_in_memory_and_never_damage_the_file(tmp_path: Path) -> None:
    io = FlakyIO()
    w = run_writer(tmp_path, io)
    for f in range(10):
        w.append(sample(f))
    assert w.flush(5.0)
    path = journal_path(tmp_path, 7)
    before = path.read_bytes()
    io.fail_writes = True
    for f in range(10, 25):
        w.append(sample(f))
    assert not w.flush(5.0)
    st = w.status()
    assert st.failing and st.error_count >= 1 and "No space" in st.last_error
    assert st.queued_samples == 15 and st.fsync_age_s > 0.0
    assert path.read_bytes() == before  # nothing written earlier was touched
    errors = st.error_count
    io.fail_fsync_once = True  # the first retry's fsync fails: bytes must be rewritten
    io.fail_writes = False
    assert any(w.flush(5.0) for _ in range(5))
    assert not io.fail_fsync_once and w.status().error_count > errors
    st = w.close()
    assert not st.failing and st.queued_samples == 0 and st.written_samples == 25
    data = path.read_bytes()
    assert data[: len(before)] == before
    assert same(recover_journal(path), [sample(f) for f in range(25)])


def test_finalize_is_retried_and_the_journal_deleted_only_after_it_succeeds(
        tmp_path: Path) -> None:
    calls: list[int] = []
    disk_ok = threading.Event()

    def finalize() -> None:
        calls.append(1)
        if not disk_ok.is_set():
            raise OSError(errno.ENOSPC, "disk full")

    w = run_writer(tmp_path, FlakyIO())
    for f in range(5):
        w.append(sample(f))
    w.end_episode(7, b'{"outcome": null}', finalize)
    path = journal_path(tmp_path, 7)
    assert not w.flush(5.0)
    assert path.exists() and w.status().pending_episodes == 1
    got = read_journal(path)
    assert len(got.samples) == 5 and got.end_json == b'{"outcome": null}' and not got.torn
    disk_ok.set()
    st = w.close()
    assert len(calls) >= 2 and not path.exists()
    assert st.pending_episodes == 0 and st.finalized_episodes == 1
    assert st.error_count == len(calls) - 1


def test_status_string_reports_errors(tmp_path: Path) -> None:
    io = FlakyIO()
    io.fail_writes = True
    w = run_writer(tmp_path, io)
    w.append(sample(0))
    w.flush(5.0)
    text = str(w.status())
    assert "FAILING" in text and "1 queued" in text and "No space" in text
    io.fail_writes = False
    w.close()
    assert np.isfinite(w.status().fsync_age_s)


def test_an_unencodable_sample_is_dropped_from_the_journal_only(tmp_path: Path) -> None:
    w = run_writer(tmp_path, FlakyIO())
    w.append(sample(0))
    w.append(dataclasses.replace(sample(1), cue_leds=300))  # does not fit the u8 field
    w.append(sample(2))
    assert w.flush(5.0)
    st = w.close()
    assert (st.dropped_samples, st.queued_samples, st.written_samples) == (1, 0, 2)
    assert st.error_count == 1 and "not journaled" in str(st)
    assert [s.frame_index for s in recover_journal(journal_path(tmp_path, 7))] == [0, 2]


def _slow_wall() -> JournalConfig:
    """Wall-clock bounds of 100 s / 50 s, which a config file may not set (the loss promise
    caps fsync at 1 s): built past the check, to show the tick-count bounds act alone."""
    cfg = JournalConfig(close_timeout_s=5.0)
    object.__setattr__(cfg, "fsync_interval_s", 100.0)
    object.__setattr__(cfg, "batch_interval_s", 50.0)
    return cfg


SLOW_WALL = _slow_wall()


def _wait_written(w: JournalWriter, n: int, timeout_s: float = 20.0) -> int:
    """Poll until ``n`` samples are written (liveness bound only; returns what was)."""
    done = threading.Event()
    for _ in range(int(timeout_s / 0.01)):
        if w.status().written_samples >= n:
            break
        done.wait(0.01)
    return w.status().written_samples


def test_bounds_hold_in_ticks_when_the_wall_clock_would_not_trigger(tmp_path: Path) -> None:
    # At fps 1, 50 s of batch and 100 s of fsync wall time are 50 and 100 ticks: the
    # writer must wake and fsync by tick count long before any wall-clock bound.
    io = FlakyIO()
    w = JournalWriter(tmp_path, DIM, SLOW_WALL, io, fps=1.0)
    w.start()
    w.begin_episode(7, b"{}")
    for f in range(250):
        w.append(sample(f))
    assert _wait_written(w, 200) >= 200  # woken by ticks: at most one batch (50) behind
    assert io.fsyncs >= 1  # fsynced by tick count too, no flush asked for
    w.close()
    assert len(recover_journal(journal_path(tmp_path, 7))) == 250


class SlowIO(FlakyIO):
    """Every write takes 20 ms: a writer that cannot keep up with a fast lockstep tick."""

    def pwrite(self, fd: int, data: bytes | bytearray | memoryview, offset: int) -> int:
        threading.Event().wait(0.02)
        return super().pwrite(fd, data, offset)


def test_lockstep_tick_waits_for_a_lagging_writer_and_real_time_never_does(
        tmp_path: Path) -> None:
    lags = {}
    for lockstep in (True, False):
        w = JournalWriter(tmp_path / str(lockstep), DIM, FAST, SlowIO(), fps=50.0,
                          lockstep=lockstep)
        (tmp_path / str(lockstep)).mkdir()
        w.start()
        w.begin_episode(7, b"{}")
        worst = 0
        for f in range(300):
            w.append(sample(f))
            st = w.status()
            worst = max(worst, st.queued_samples)
        lags[lockstep] = worst
        w.close()
    # lockstep: never more than half a second of ticks (25 at 50 Hz) waits for the disk
    assert lags[True] <= 26, lags
    assert lags[False] > 26, lags  # real time: the tick never waits, the queue grows
