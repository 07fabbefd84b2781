"""Every episode ends with a recorded outcome, whatever happens, and the session goes on.

In-process SITL (lockstep unless stated), PID baseline episodes (no policy needed). The
faults are injected by a subclass of the real :class:`SimLink` that changes one thing per
episode (``PLAN``): refuse the setup, send NaN telemetry, go silent (and fail its
``end_episode``), or — in real time — have its task raise like a board gone silent. Each
test checks the outcome's reason, that it is in the dataset, and that the next episode
flies normally.
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

from aerolearn.core.errors import LinkError
from aerolearn.core.types import EpisodeKind, StartPose, TargetState, VehicleState
from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.service import Daemon, EpisodeSpec, EpisodeStats
from aerolearn.daemon.settings import AppConfig, load_settings
from aerolearn.data.dataset import episode_files, read_episode_record, read_unflown
from aerolearn.links.sim_link import SimLink
from sitl.world.pad import PadConfig

START = StartPose(north_m=1.5, east_m=0.8, altitude_m=1.2, yaw_rad=0.3)
FAULT_T_S = 1.0  # simulated time into the episode when a fault starts
NAN3 = (math.nan, math.nan, math.nan)


def faulty_link(plan: dict[int, str], log: list[tuple[str, int]]) -> type[SimLink]:
    """A SimLink that misbehaves as ``plan[episode number]`` says and logs its calls."""

    class FaultySimLink(SimLink):
        n = -1
        _frozen: tuple[VehicleState | None, TargetState | None] | None = None
        _raised = False

        def _fault(self) -> str:
            return plan.get(self.n, "") if self.sim.t_s > FAULT_T_S else ""

        async def start_episode(self, start: StartPose | None) -> None:
            self.n += 1
            log.append(("start", self.n))
            self._frozen = None
            await asyncio.sleep(0.3)  # setup takes time on a real vehicle: a window for leaks
            if plan.get(self.n) == "refuse":
                raise LinkError(self.name, "arm: COMMAND_DENIED")
            await super().start_episode(start)
            log.append(("started", self.n))

        async def hold(self) -> None:
            log.append(("hold", self.n))
            await super().hold()

        async def end_episode(self) -> Any:
            log.append(("end", self.n))
            out = await super().end_episode()
            if plan.get(self.n) == "lost":
                raise LinkError(self.name, "no answer to LAND")
            return out

        def latest_vehicle(self) -> VehicleState | None:
            fault = self._fault()
            if fault == "nan":
                v = super().latest_vehicle()
                return None if v is None else VehicleState(v.t_s, NAN3, NAN3, math.nan,
                                                           math.nan)
            if fault == "lost":
                if self._frozen is None:
                    self._frozen = (super().latest_vehicle(), super().latest_target())
                return self._frozen[0]
            return super().latest_vehicle()

        def latest_target(self) -> TargetState | None:
            fault = self._fault()
            if fault == "nan":
                t = super().latest_target()
                return None if t is None else TargetState(t.t_s, NAN3, True)
            if fault == "lost" and self._frozen is not None:
                return self._frozen[1]
            if fault == "absurd":
                t = super().latest_target()
                return None if t is None else TargetState(t.t_s, (1e30, 0.0, 1.0), True)
            return super().latest_target()

        async def run(self) -> None:
            if "silent" not in plan.values():
                return await super().run()
            task = asyncio.ensure_future(super().run())
            try:
                while not self._raised:
                    await asyncio.sleep(0.01)
                    if plan.get(self.n) == "silent" and self.sim.t_s > FAULT_T_S:
                        self._raised = True
                        raise LinkError(self.name, "board silent for 2.0 s")
                await task
            finally:
                task.cancel()

    return FaultySimLink


def _cfg(tmp_path: Path, **run: Any) -> AppConfig:
    cfg = load_settings("configs/sitl.toml")
    return replace(cfg, run=replace(cfg.run, data_dir=str(tmp_path), **run))


def _fly(cfg: AppConfig, tmp_path: Path, plan: dict[int, str], n: int,
         log: list[tuple[str, int]] | None = None) -> tuple[list[EpisodeStats], Daemon]:
    events = log if log is not None else []
    specs = [EpisodeSpec(EpisodeKind.AUTONOMOUS, START, seed=10 + i, phase="t",
                         pad=PadConfig(), controller="pid") for i in range(n)]

    async def session(d: Daemon) -> list[EpisodeStats]:
        return [await d.fly_episode(s) for s in specs]

    async def go() -> tuple[list[EpisodeStats], Daemon]:
        async with open_daemon(cfg, tmp_path, link_cls=faulty_link(plan, events)) as d:
            res = await d.run(session)
        assert res is not None
        return res, d

    return asyncio.run(go())


def _recorded_reasons(tmp_path: Path) -> list[str]:
    """Every episode's recorded reason, by index: flown ones from their files, episodes
    that ended before their first tick from meta/unflown.jsonl."""
    root = tmp_path / "dataset"
    recs = {i: read_episode_record(p) for i, p in episode_files(root).items()}
    recs.update({r.episode_index: r for r in read_unflown(root)})
    return [recs[i].outcome.reason for i in sorted(recs)]  # type: ignore[union-attr]


def test_timeout_ends_each_episode_with_a_recorded_outcome(tmp_path: Path) -> None:
    """``max_episode_wall_s`` (daemon clock: simulated time in lockstep) shorter than a
    landing: both episodes end "timeout", are saved, and no TimeoutError escapes."""
    stats, _ = _fly(_cfg(tmp_path, max_episode_wall_s=2.0), tmp_path, {}, 2)
    for st in stats:
        assert st.outcome is not None and st.outcome.reason.startswith("timeout")
        assert not st.outcome.landed and 1.9 <= st.outcome.duration_s <= 2.1
        assert 95 <= st.ticks <= 102  # 2 s at 50 Hz, then the episode stopped
    assert [r.split(":")[0] for r in _recorded_reasons(tmp_path)] == ["timeout", "timeout"]


def test_nan_telemetry_ends_the_episode_in_a_failsafe_that_never_leaks(tmp_path: Path) -> None:
    """NaN telemetry from 1 s on: hold, then past ``land_s`` the failsafe hold — executed
    inside that episode, before its end — and the episode ends; the next one lands."""
    log: list[tuple[str, int]] = []
    cfg = _cfg(tmp_path)
    stats, d = _fly(cfg, tmp_path, {0: "nan", 2: "nan"}, 3, log)
    reasons = [st.outcome.reason for st in stats if st.outcome is not None]
    assert reasons[0].startswith("failsafe: telemetry stale") and reasons[2] == reasons[0]
    assert stats[1].outcome is not None and stats[1].outcome.landed
    assert reasons[1] == "touchdown"
    assert _recorded_reasons(tmp_path) == reasons
    assert len(d.failsafe_requests_s) == 2
    lasted = stats[0].ticks * d.dt_s
    assert cfg.telemetry.land_s < lasted < FAULT_T_S + cfg.telemetry.land_s + 0.2
    # every failsafe hold inside the episode that asked for it: after its start, before
    # its end; the last hold is the daemon's own at exit
    holds = [(i, n) for i, (kind, n) in enumerate(log) if kind == "hold"]
    assert [n for _, n in holds] == [0, 2, 2] and holds[-1][0] == len(log) - 1
    for i, n in holds[:-1]:
        assert log.index(("started", n)) < i < log.index(("end", n))


def test_link_loss_and_a_failed_end_are_recorded_and_the_session_goes_on(
        tmp_path: Path) -> None:
    """Telemetry freezes at 1 s and LAND gets no answer: a failsafe outcome naming the
    failed end, then a hold; the next episode is flown and lands."""
    log: list[tuple[str, int]] = []
    stats, _ = _fly(_cfg(tmp_path), tmp_path, {0: "lost"}, 2, log)
    first, second = (st.outcome for st in stats)
    assert first is not None and second is not None
    assert first.reason.startswith("failsafe: telemetry stale")
    assert "end_episode failed: sim: no answer to LAND" in first.reason
    assert log.count(("hold", 0)) == 2  # the failsafe's, and the one after the failed end
    assert second.landed and second.reason == "touchdown"
    assert _recorded_reasons(tmp_path) == [first.reason, second.reason]


def test_arm_refusal_is_a_recorded_episode_not_a_traceback(tmp_path: Path) -> None:
    stats, _ = _fly(_cfg(tmp_path), tmp_path, {0: "refuse"}, 2)
    first, second = (st.outcome for st in stats)
    assert first is not None and second is not None
    assert first.reason == "setup failed: sim: arm: COMMAND_DENIED"
    assert not first.landed and stats[0].ticks == 0
    assert second.landed and stats[1].index == stats[0].index + 1
    assert _recorded_reasons(tmp_path) == [first.reason, "touchdown"]
    from aerolearn.data.dataset_info import dataset_info

    info = dataset_info(tmp_path / "dataset")
    assert info.unflown == (f"episode 0: {first.reason}",) and "not flown: 1" in str(info)


def test_link_task_failure_in_real_time_ends_the_episode_and_the_link_restarts(
        tmp_path: Path) -> None:
    """Real-time pacing: the link's task raises (a board gone silent) at 1 s. The episode
    ends "link lost", the task is restarted and the next episode is flown."""
    cfg = _cfg(tmp_path, inference_deadline_s=0.02)
    sim = replace(cfg.link.sim, max_episode_s=1.5)
    cfg = replace(cfg, link=replace(cfg.link, pacing="realtime", sim=sim))
    stats, d = _fly(cfg, tmp_path, {0: "silent"}, 2)
    first, second = (st.outcome for st in stats)
    assert first is not None and second is not None
    assert first.reason.startswith("link lost: sim: board silent")
    assert d.link_errors == 1
    assert second.reason == "timeout" and stats[1].ticks > 50  # the SITL's own 1.5 s limit
    assert _recorded_reasons(tmp_path) == [first.reason, second.reason]


def test_an_absurd_finite_target_is_rejected_by_the_daemon_never_flown_to(
        tmp_path: Path) -> None:
    """The pad reported at 1e30 m from 1 s on: every such sample is rejected (counted), the
    policy's input never sees it, the pad counts as lost: failsafe, recorded; no r = 1e30."""
    seen: list[tuple[float, ...]] = []
    cfg = _cfg(tmp_path)

    async def session(d: Daemon) -> EpisodeStats:
        d.on_tick = lambda daemon, s: seen.append(s.state)
        spec = EpisodeSpec(EpisodeKind.AUTONOMOUS, START, seed=10, phase="t",
                           pad=PadConfig(), controller="pid")
        return await d.fly_episode(spec)

    async def go() -> tuple[EpisodeStats | None, Daemon]:
        async with open_daemon(cfg, tmp_path, link_cls=faulty_link({0: "absurd"}, [])) as d:
            return await d.run(session), d

    st, d = asyncio.run(go())
    assert st is not None and st.outcome is not None
    assert st.outcome.reason.startswith("failsafe: telemetry stale")
    assert d.target_check.rejected > 20  # one per new camera sample after the fault
    assert seen and all(abs(x) < 100.0 for s in seen for x in s if math.isfinite(x))
    assert math.isnan(st.outcome.r_m) or st.outcome.r_m < 10.0
