"""The per-tick why columns (dataset format 2): round trip through the recorder, journal and
Parquet; what `aerolearn dataset info` shows of them; format-1 datasets still load."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from aerolearn.commands import cmd_dataset_info
from aerolearn.core.types import (
    Authority,
    EnvelopeClamp,
    EpisodeKind,
    HoldReason,
    LandingOutcome,
    Sample,
    Source,
)
from aerolearn.data.buffer import WHY_FIELDS
from aerolearn.data.dataset import (
    PAD_VEL_COLUMN,
    episode_files,
    file_sha256,
    load_dataset,
    read_episode,
    read_episodes_jsonl,
)
from aerolearn.data.dataset_info import dataset_info
from aerolearn.data.recorder import EpisodeMeta, Recorder
from aerolearn.data.why import WHY_COLUMNS

DIM = 3
WALL = 1_781_000_000.0  # 2026-06-09 10:13:20 UTC
OUT = LandingOutcome(True, True, 0.0, 0.0, 0.0, 0.2, 5.0, "touchdown")
PATTERN = [  # (source, hold reason) cycling over an episode's ticks
    (Source.POLICY, HoldReason.NONE), (Source.POLICY, HoldReason.NONE),
    (Source.FAILSAFE, HoldReason.STALE_PAD), (Source.HUMAN, HoldReason.NONE),
    (Source.FAILSAFE, HoldReason.STALE_TELEMETRY), (Source.FAILSAFE, HoldReason.STALE_PAD),
    (Source.FAILSAFE, HoldReason.DEADLINE_MISS),
]


def tick(ep: int, f: int) -> Sample:
    src, why = PATTERN[f % len(PATTERN)]
    return Sample(
        t_s=100.0 * ep + 0.02 * f, episode_index=ep, frame_index=f,
        kind=EpisodeKind.AUTONOMOUS, source=src, state=(0.1 * f, 0.0, 1.0),
        action=(0.0,) * 4, hold_reason=why,
        envelope_clamp_mask=int(EnvelopeClamp.DESCENT | EnvelopeClamp.GEOFENCE) if f % 4 == 0
        else 0,
        deadline_missed=why == HoldReason.DEADLINE_MISS,
        telemetry_age_s=0.5 if why == HoldReason.STALE_TELEMETRY else 0.01 * (f % 3),
        pad_obs_age_s=math.inf if f == 0 else 0.4 if why == HoldReason.STALE_PAD else 0.05,
        gamepad_connected=f % 10 != 9, gamepad_trigger=src == Source.HUMAN,
        gamepad_age_s=0.02, authority=int(Authority.HUMAN if src == Source.HUMAN
                                          else Authority.AUTO),
    )


def record(root: Path, episodes: dict[int, int]) -> list[list[Sample]]:
    """Record episodes (index → ticks) through the recorder; returns what was recorded."""
    out = []
    with Recorder.open(root, DIM) as rec:
        for ep, n in episodes.items():
            assert rec.begin_episode(EpisodeKind.AUTONOMOUS,
                                     EpisodeMeta(wall_start_unix_s=WALL + ep)) == ep
            ticks = [tick(ep, f) for f in range(n)]
            for s in ticks:
                rec.record(s)
            rec.end_episode(OUT)
            out.append(ticks)
    return out


def expected(ticks: list[Sample]) -> dict[HoldReason, int]:
    got: dict[HoldReason, int] = {}
    for s in ticks:
        if s.hold_reason != HoldReason.NONE:
            got[s.hold_reason] = got.get(s.hold_reason, 0) + 1
    return got


def test_why_columns_round_trip_and_are_summarised_per_episode(tmp_path: Path) -> None:
    ticks = record(tmp_path, {0: 40, 1: 23})
    parts = load_dataset(tmp_path)
    for want, got in zip(ticks, parts, strict=True):
        back = got.to_samples()
        for f in WHY_FIELDS:
            assert [getattr(s, f) for s in back] == pytest.approx(
                [np.float32(getattr(s, f)) for s in want], nan_ok=True), f
    table = pq.read_table(episode_files(tmp_path)[1])
    assert {c for c, _f, _t in WHY_COLUMNS} <= set(table.column_names)
    assert table.column("hold_reason").to_pylist()[:3] == [0, 0, int(HoldReason.STALE_PAD)]
    info = json.loads((tmp_path / "meta" / "info.json").read_text())
    assert info["format_version"] == 3
    assert info["features"]["hold_reason"]["names"][2] == "STALE_PAD"
    recs, _ = read_episodes_jsonl(tmp_path / "meta" / "episodes.jsonl")
    for r, want in zip(recs, ticks, strict=True):
        assert r.meta.wall_start_unix_s == WALL + r.episode_index
        assert r.why is not None and r.why.recorded
        assert r.why.hold_reasons == expected(want)
        assert r.why.hold_ticks == r.source_counts[Source.FAILSAFE]
        assert r.why.deadline_misses == sum(s.deadline_missed for s in want)
        assert r.why.clamped_ticks == sum(s.envelope_clamp_mask != 0 for s in want)
        assert r.why.clamps == {EnvelopeClamp.DESCENT: r.why.clamped_ticks,
                                EnvelopeClamp.GEOFENCE: r.why.clamped_ticks}
        finite = [s.pad_obs_age_s for s in want if math.isfinite(s.pad_obs_age_s)]
        assert r.why.pad_obs_age.missing == 1 and r.why.pad_obs_age.n == len(finite)
        assert r.why.pad_obs_age.mean_s == pytest.approx(np.mean(finite), rel=1e-6)
        assert r.why.telemetry_age.max_s == pytest.approx(0.5)


def test_dataset_info_shows_reasons_per_episode_and_in_total(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ticks = record(tmp_path, {0: 40, 1: 23})
    assert cmd_dataset_info(str(tmp_path)) == 0
    text = capsys.readouterr().out
    total = expected(ticks[0] + ticks[1])
    assert total[HoldReason.STALE_PAD] > total[HoldReason.STALE_TELEMETRY]  # order below
    line = (f"hold reasons: stale_pad {total[HoldReason.STALE_PAD]}, stale_telemetry "
            f"{total[HoldReason.STALE_TELEMETRY]}, deadline_miss "
            f"{total[HoldReason.DEADLINE_MISS]} ({sum(total.values())} ticks)")
    assert line in text
    misses = sum(s.deadline_missed for s in ticks[0] + ticks[1])
    clamps = sum(s.envelope_clamp_mask != 0 for s in ticks[0] + ticks[1])
    assert f"envelope clamps: {clamps} ticks (geofence {clamps}, descent {clamps}); " \
           f"inference deadline misses: {misses}" in text
    eps = [ln for ln in text.splitlines() if ln.startswith("    ep ")]
    assert len(eps) == 2
    assert "started 2026-06-09 10:13:21 UTC, 23 ticks" in eps[1]
    per = expected(ticks[1])
    assert f"holds stale_pad {per[HoldReason.STALE_PAD]}," in eps[1]
    assert f"hold {sum(per.values())})" in eps[1]
    info = dataset_info(tmp_path)
    assert info.why_total.hold_reasons == total
    t_age = [s.telemetry_age_s for s in ticks[0] + ticks[1]]
    assert info.why_total.telemetry_age.mean_s == pytest.approx(np.mean(t_age), rel=1e-5)
    assert f"telemetry age: {1000 * np.mean(t_age):.1f}/500.0 ms" in text


def downgrade_to_format_1(root: Path) -> None:
    """Rewrite ``root`` as the previous aerolearn left it: no why columns, no ``why`` or
    ``wall_start_unix_s`` in the metadata, info.json format 1."""
    why_cols = [c for c, _f, _t in WHY_COLUMNS] + [PAD_VEL_COLUMN]
    lines = []
    for _i, path in episode_files(root).items():
        t = pq.read_table(path).drop_columns(why_cols)
        meta = json.loads(t.schema.metadata[b"aerolearn.episode"])
        for key in ("why", "wall_start_unix_s"):
            meta.pop(key)
        t = t.replace_schema_metadata({b"aerolearn.episode": json.dumps(meta).encode()})
        pq.write_table(t, path)
        meta["sha256"] = file_sha256(path)
        lines.append(json.dumps(meta))
    (root / "meta" / "episodes.jsonl").write_text("\n".join(lines) + "\n")
    info = json.loads((root / "meta" / "info.json").read_text())
    info["format_version"] = 1
    for c in why_cols:
        info["features"].pop(c)
    (root / "meta" / "info.json").write_text(json.dumps(info))


def test_a_format_1_dataset_still_loads_and_is_continued(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    record(tmp_path, {0: 30})
    downgrade_to_format_1(tmp_path)
    old = pq.read_table(episode_files(tmp_path)[0])
    assert "hold_reason" not in old.column_names and PAD_VEL_COLUMN not in old.column_names
    cols = read_episode(episode_files(tmp_path)[0])
    assert np.isnan(cols.pad_vel_heading_est_mps).all()  # format 3's column: not recorded
    failsafe = cols.source == int(Source.FAILSAFE)
    assert failsafe.any() and (~failsafe).any()
    assert (cols.hold_reason[failsafe] == int(HoldReason.UNRECORDED)).all()
    assert (cols.hold_reason[~failsafe] == int(HoldReason.NONE)).all()
    assert (cols.authority == -1).all() and np.isnan(cols.telemetry_age_s).all()
    assert cols.to_samples()[2].hold_reason is HoldReason.UNRECORDED
    assert "why not recorded" in str(dataset_info(tmp_path))
    # the new recorder continues it: the old episode in the buffer, a new one recorded
    with Recorder.open(tmp_path, DIM) as rec:
        assert len(rec.buffer) == 30 and rec.recovery.errors == ()
        ep = rec.begin_episode(EpisodeKind.AUTONOMOUS)
        for f in range(14):
            s = tick(ep, f)
            rec.record(s)
        rec.end_episode(OUT)
    assert [len(p) for p in load_dataset(tmp_path)] == [30, 14]
    assert cmd_dataset_info(str(tmp_path)) == 0
    text = capsys.readouterr().out
    eps = [ln for ln in text.splitlines() if ln.startswith("    ep ")]
    assert "started unknown" in eps[0] and "why not recorded (written before format 2)" \
        in eps[0]
    new = expected([tick(1, f) for f in range(14)])
    assert f"holds stale_pad {new[HoldReason.STALE_PAD]}" in eps[1]
    assert "1 episodes written before format 2: why not recorded" in text
    assert f"({sum(new.values())} ticks)" in text  # the totals count only the new episode


def test_each_takeover_records_the_cue_the_operator_saw_before_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 13 item 6: at every takeover, whether a cue was active and which (the LEDs and
    buzzer of the tick before); episodes.jsonl keeps them and dataset info prints them."""
    plan = {5: (0, False), 20: (3, True), 40: (0, False)}  # takeover tick -> cue before it
    ticks = []
    for f in range(60):
        human = any(k <= f < k + 8 for k in plan)
        before = next((c for k, c in plan.items() if f == k - 1), (0, False))
        ticks.append(Sample(
            t_s=0.02 * f, episode_index=0, frame_index=f, kind=EpisodeKind.AUTONOMOUS,
            source=Source.HUMAN if human else Source.POLICY, state=(0.0, 0.0, 1.0),
            action=(0.0,) * 4, cue_leds=before[0], cue_buzzer=before[1],
            gamepad_connected=True, gamepad_trigger=human, gamepad_age_s=0.02,
            telemetry_age_s=0.01, pad_obs_age_s=0.03,
            authority=int(Authority.HUMAN if human else Authority.AUTO)))
    with Recorder.open(tmp_path, DIM) as rec:
        rec.begin_episode(EpisodeKind.AUTONOMOUS, EpisodeMeta(wall_start_unix_s=WALL))
        for s in ticks:
            rec.record(s)
        rec.end_episode(OUT)
    (r,) = read_episodes_jsonl(tmp_path / "meta" / "episodes.jsonl")[0]
    assert r.why is not None
    assert [(round(t, 2), leds, buzz) for t, leds, buzz in r.why.takeovers] == [
        (0.1, 0, False), (0.4, 3, True), (0.8, 0, False)]
    assert r.why.cued_takeovers == 1
    assert cmd_dataset_info(str(tmp_path)) == 0
    text = capsys.readouterr().out
    assert "takeovers 3 (cued 1: t=0.1 s no cue; t=0.4 s 3 LEDs + buzzer; t=0.8 s no cue)" in text
    assert "takeovers: 3, 1 with a cue on" in text
