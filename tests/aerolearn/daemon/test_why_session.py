"""Why, recorded: a lockstep SITL session where the pad camera freezes for 0.8 s in one
episode and the vehicle telemetry freezes for good in the next. Every hold is recorded with
the right reason, exactly where the recorded ages say the data was stale, and the counts
`aerolearn dataset info` prints are the recorded ticks' counts."""

from __future__ import annotations

import asyncio
import math
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from aerolearn.commands import cmd_dataset_info
from aerolearn.core.types import EpisodeKind, HoldReason, Source, StartPose
from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.service import Daemon, EpisodeSpec, EpisodeStats
from aerolearn.daemon.settings import load_settings
from aerolearn.data.dataset import load_dataset, read_episodes_jsonl
from aerolearn.experiments.session import PhaseResult, counters_table
from sitl.world.pad import PadConfig

START = StartPose(north_m=2.0, east_m=1.0, altitude_m=1.5, yaw_rad=0.3)
FREEZE_S = (1.0, 1.8)  # episode 0: the pad estimate stops updating in this window
CUT_S = 1.0  # episode 1: the vehicle telemetry stops updating from here on


class Freezer:
    """Fault injection at the link boundary: hands the daemon the link's sample from
    before the fault while the fault lasts, so its age grows as a frozen feed's would."""

    def __init__(self, d: Daemon) -> None:
        self.d = d
        self.real_target, self.real_vehicle = d.link.latest_target, d.link.latest_vehicle
        self.kept: dict[str, Any] = {}
        d.link.latest_target = self.target  # type: ignore[method-assign]
        d.link.latest_vehicle = self.vehicle  # type: ignore[method-assign]

    def _t(self) -> float:
        return self.d.clock.now() - self.d.episode_t0_s

    def _frozen(self, key: str, real: Any, faulty: bool) -> Any:
        if not faulty or key not in self.kept:
            self.kept[key] = real()
        return self.kept[key]

    def target(self) -> Any:
        ep = self.d.episode_stats
        t = self._t()
        return self._frozen("t", self.real_target, ep is not None and ep.index == 0
                            and FREEZE_S[0] <= t < FREEZE_S[1])

    def vehicle(self) -> Any:
        ep = self.d.episode_stats
        return self._frozen("v", self.real_vehicle, ep is not None and ep.index == 1
                            and self._t() >= CUT_S)


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[EpisodeStats], Any]:
    root = tmp_path_factory.mktemp("why")
    cfg = load_settings("configs/sitl.toml")
    cfg = replace(cfg, run=replace(cfg.run, data_dir=str(root)),
                  session=replace(cfg.session, live_status=False),
                  link=replace(cfg.link, sim=replace(cfg.link.sim, max_episode_s=3.0)))

    async def go() -> tuple[list[EpisodeStats], Any]:
        async with open_daemon(cfg) as d:
            Freezer(d)

            async def fly(dd: Daemon) -> list[EpisodeStats]:
                return [await dd.fly_episode(EpisodeSpec(
                    EpisodeKind.AUTONOMOUS, START, seed=s, phase="t", pad=PadConfig(),
                    controller="pid")) for s in (1, 2)]

            stats = await d.run(fly)
            assert stats is not None
            return stats, d.counters

    stats, counters = asyncio.run(go())
    return root / "dataset" if (root / "dataset").is_dir() else root, stats, counters


def test_a_frozen_pad_camera_is_recorded_as_stale_pad(session: Any) -> None:
    root, _stats, _ = session
    cols = load_dataset(root)[0]
    stale_s = load_settings("configs/sitl.toml").telemetry.stale_s
    pad_stale = cols.pad_obs_age_s > np.float32(stale_s)
    hold = cols.source == int(Source.FAILSAFE)
    assert pad_stale.sum() >= 10  # the window was long enough to matter
    assert (cols.telemetry_age_s <= np.float32(stale_s)).all()  # the vehicle stayed fresh
    assert (hold == pad_stale).all()  # held exactly while the pad estimate was stale ...
    assert (cols.hold_reason[hold] == int(HoldReason.STALE_PAD)).all()  # ... and says so
    assert (cols.hold_reason[~hold] == int(HoldReason.NONE)).all()
    t = cols.t_s - cols.t_s[0]
    # stale only inside the freeze (its last frame was up to a camera period + latency old)
    assert (t[pad_stale] > FREEZE_S[0]).all() and (t[pad_stale] < FREEZE_S[1] + 0.2).all()
    assert cols.gamepad_connected.all() and (cols.authority == 1).all()  # AUTO throughout


def test_a_telemetry_cut_is_recorded_as_stale_telemetry_and_ends_in_failsafe(
        session: Any) -> None:
    root, stats, _ = session
    cols = load_dataset(root)[1]
    cfg = load_settings("configs/sitl.toml").telemetry
    stale = cols.telemetry_age_s > np.float32(cfg.stale_s)
    hold = cols.source == int(Source.FAILSAFE)
    assert stale.sum() >= 10 and (hold == stale).all()
    assert (cols.hold_reason[hold] == int(HoldReason.STALE_TELEMETRY)).all()
    assert cols.telemetry_age_s[-1] > cfg.land_s  # the last tick asked for the failsafe
    assert stats[1].outcome is not None and stats[1].outcome.reason.startswith("failsafe")


def test_dataset_info_counts_are_the_recorded_ticks(
        session: Any, capsys: pytest.CaptureFixture[str]) -> None:
    root, stats, counters = session
    parts = load_dataset(root)
    assert cmd_dataset_info(str(root)) == 0
    text = capsys.readouterr().out
    eps = [ln for ln in text.splitlines() if ln.startswith("    ep ")]
    assert len(eps) == len(parts) == 2
    total: Counter[HoldReason] = Counter()
    for line, cols, st in zip(eps, parts, stats, strict=True):
        reasons = Counter(HoldReason(int(r)) for r in cols.hold_reason if r)
        total += reasons
        (reason, n), = reasons.items()  # one reason per episode here
        assert f"holds {reason.label} {n};" in line
        assert f"hold {int((cols.source == int(Source.FAILSAFE)).sum())})" in line
        assert f"deadline misses {int(cols.deadline_missed.sum())};" in line
        assert f"clamps {int((cols.envelope_clamp_mask != 0).sum())} ticks" in line
        age = cols.pad_obs_age_s[np.isfinite(cols.pad_obs_age_s)]
        assert f"pad age {1000 * float(np.mean(age.astype(np.float64))):.1f}/" \
               f"{1000 * float(age.max()):.1f} ms" in line
        assert st.hold_reasons == dict(reasons)  # the tick path counted the same
    want = ", ".join(f"{r.label} {n}" for r, n in sorted(total.items(), key=lambda x: -x[1]))
    assert f"  hold reasons: {want} ({sum(total.values())} ticks)" in text
    assert counters.hold_reasons == dict(total)
    recs, _ = read_episodes_jsonl(root / "meta" / "episodes.jsonl")
    assert all(math.isfinite(r.meta.wall_start_unix_s) for r in recs)
    assert recs[0].meta.wall_start_unix_s <= recs[1].meta.wall_start_unix_s


def test_closing_summary_prints_the_counters_and_reasons(session: Any) -> None:
    from aerolearn.experiments.session import Phase

    _root, stats, counters = session
    phase = Phase("t", EpisodeKind.AUTONOMOUS, (START, START), "off", controller="pid")
    table = counters_table([PhaseResult(phase, list(stats))])
    row = table.splitlines()[-1]
    held = sum(s.source_ticks.get(Source.FAILSAFE, 0) for s in stats)
    policy = sum(s.source_ticks.get(Source.POLICY, 0) for s in stats)
    assert row.split()[:6] == ["t", str(sum(s.ticks for s in stats)), str(policy), "0", "0",
                               str(held)]
    line = str(counters)  # the daemon's own line under the table
    assert line.startswith(f"{sum(s.ticks for s in stats)} ticks (human 0, policy {policy}, "
                           f"baseline 0, failsafe {held})")
    assert set(counters.hold_reasons) == {HoldReason.STALE_PAD, HoldReason.STALE_TELEMETRY}
    for r, n in counters.hold_reasons.items():
        assert f"{r.label} {n}" in row and f"{r.label} {n}" in line
