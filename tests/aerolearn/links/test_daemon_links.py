"""The daemon end to end through the real flight-stack links, over UDP loopback.

The whole daemon (:func:`aerolearn.daemon.app.open_daemon` → :meth:`Daemon.run`) flies the SITL
vehicles through MAVSDK 4.x (:class:`MavsdkLink` ↔
:class:`sitl.endpoints.mavlink_vehicle.MavlinkVehicle`) and through ROSflight + REEF
(:class:`RosflightLink` ↔ :class:`sitl.endpoints.rosflight_vehicle.RosflightVehicle`): it
records a demonstration flown by the simulated pilot, and lands autonomously with a policy
trained beforehand in lockstep SITL.

Arrangement: the vehicle runs as a task in the test's own event loop (``run_vehicle``),
next to the daemon's tasks — one process, one loop, real sockets. The daemon uses
``RealClock`` (non-sim links), so its tick is 50 Hz *wall* time; the vehicles run at
``SPEED`` × wall time (vehicle time, like PX4's ``PX4_SIM_SPEED_FACTOR``), so in vehicle
time the daemon ticks at 50 / ``SPEED`` Hz. The lossy test runs at 1× so its 50 ms of added
latency is 50 ms of vehicle time. Landing outcomes are the SITL's own (the link cannot see
the truth); the daemon's estimate (``service.estimate_outcome``) is checked against them.

Configuration: configs/sitl.toml (read once per run) with the ``[link]`` of
configs/sitl-mavlink.toml or configs/rosflight.toml (free ports), and for real time an
inference deadline of one tick (20 ms; sitl.toml's 0.5 s is for lockstep) and 45 s bounds
on episode setup and length, so a broken link fails the test instead of hanging it.
The policy comes from a module fixture: the daemon on the in-process lockstep SimLink
records the 10 demonstrations of ``static_protocol`` and trains 30 epochs; each policy test
runs the real-link daemon on its own copy of that data directory (it loads the newest good
policy from ``policies/`` and recovers the demonstrations from ``dataset/``).
"""

from __future__ import annotations

import asyncio
import contextlib
import copy
import math
import shutil
import threading
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from aerolearn.core.clock import RealClock
from aerolearn.core.config import load_toml
from aerolearn.core.errors import LinkError
from aerolearn.core.types import EpisodeKind, LandingOutcome, Source, StartPose
from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.service import Daemon, EpisodeSpec, EpisodeStats
from aerolearn.daemon.settings import AppConfig, settings_from_mapping
from aerolearn.experiments.session import run_phases, static_protocol
from aerolearn.gamepads.sim_pilot import SimPilotGamepad
from aerolearn.links.mavsdk_link import MavsdkLink, MavsdkLinkConfig
from sitl.endpoints.mavlink_vehicle import MavlinkVehicle, MavlinkVehicleConfig
from sitl.endpoints.px4_emulation import LogicConfig
from sitl.endpoints.rosflight_vehicle import RosflightVehicle, RosflightVehicleConfig
from sitl.pilot import SimulatedPilot
from sitl.sim import Simulator
from sitl.world.pad import PadConfig
from sitl.world.starts import paper_starts

ROOT = Path(__file__).resolve().parents[3]
SPEED = 2.0  # vehicle time / wall time
STATIC = PadConfig(motion="static")
SITL_TOML = load_toml(ROOT / "configs" / "sitl.toml")  # read once: one configuration per run
SITL = settings_from_mapping(copy.deepcopy(SITL_TOML), source="configs/sitl.toml")
DEMOS = paper_starts(seed=SITL.session.starts_seed).demos  # the policy's training starts


def _near(p: StartPose, dn: float, de: float) -> StartPose:
    """A start close to a training start (not one the policy saw)."""
    return StartPose(p.north_m + dn, p.east_m + de, p.altitude_m, p.yaw_rad)


def failsafe_setpoint_age_s(vehicle: MavlinkVehicle, fs: Any) -> float:
    """Age of the newest setpoint when the offboard-loss failsafe fired, exact: vehicle time
    of the event minus that of the last setpoint received (none arrive after a cut). The
    event's text rounds it to 1 ms, and 1.0004 read back as 1.0 failed ``1.0 < age``."""
    sp = vehicle.logic.setpoint
    assert sp is not None
    age = fs.t_s - sp.t_s
    assert float(fs.detail.split("age=")[1]) == pytest.approx(age, abs=6e-4)
    return float(age)


# -- configuration ------------------------------------------------------------------------

def daemon_cfg(link_file: str, data_dir: Path, **link: Any) -> AppConfig:
    """configs/sitl.toml (policy, features, pilot, ...) with the ``[link]`` of ``link_file``
    (keys in ``link`` replaced: free ports), through the daemon's own settings loader."""
    data = copy.deepcopy(SITL_TOML)
    table = dict(load_toml(ROOT / "configs" / link_file)["link"])
    table.update(link)
    data["link"] = table
    data["run"] = {**data["run"], "data_dir": str(data_dir), "inference_deadline_s": 0.02,
                   "episode_setup_timeout_s": 45.0, "max_episode_wall_s": 45.0}
    return settings_from_mapping(data, source=f"sitl.toml + {link_file}")


def sim_pilot(cfg: AppConfig, sim: Simulator, seed: int) -> SimPilotGamepad:
    """The simulated pilot on the gamepad, watching the vehicle simulator's truth."""
    return SimPilotGamepad(pilot=SimulatedPilot(cfg.pilot, cfg.gamepad.shape, seed=seed),
                           truth=sim.truth)


def mavlink_vehicle(port: int, start: StartPose, cfg: AppConfig, *,
                    speed: float = SPEED) -> MavlinkVehicle:
    vcfg = MavlinkVehicleConfig(mavlink_url=f"udpout:127.0.0.1:{port}", gcs_url="",
                                speed_factor=speed, logic=LogicConfig(start_mode="air"))
    return MavlinkVehicle(vcfg, Simulator(SITL.link.sim), seed=31, start=start, pad=STATIC)


def rosflight_board(ports: dict[str, int], start: StartPose) -> RosflightVehicle:
    vcfg = RosflightVehicleConfig(board_bind=f"127.0.0.1:{ports['board']}",
                                  companion_addr=f"127.0.0.1:{ports['bind']}",
                                  mocap_url=f"udpout:127.0.0.1:{ports['mocap']}",
                                  speed_factor=SPEED)
    return RosflightVehicle(vcfg, Simulator(SITL.link.sim), seed=32, start=start, pad=STATIC)


def rosflight_cfg(ports: dict[str, int], data_dir: Path) -> AppConfig:
    cfg = daemon_cfg("rosflight.toml", data_dir, bind=f"127.0.0.1:{ports['bind']}",
                     board=f"127.0.0.1:{ports['board']}")
    mocap = replace(cfg.link.mocap, url=f"udpin:127.0.0.1:{ports['mocap']}")
    return replace(cfg, link=replace(cfg.link, mocap=mocap))


# -- flying -------------------------------------------------------------------------------

def spec(kind: EpisodeKind, start: StartPose, seed: int) -> EpisodeSpec:
    demo = kind == EpisodeKind.DEMONSTRATION
    return EpisodeSpec(kind, start, seed=seed, phase="demo" if demo else "rollout", pad=STATIC,
                       pilot_mode="demonstrate" if demo else "off",
                       controller="human" if demo else "policy")


async def fly(d: Daemon, specs: Sequence[EpisodeSpec]) -> list[tuple[EpisodeStats, float]]:
    """Fly the episodes in order; (stats, wall seconds) each."""
    out = []
    for s in specs:
        t0 = time.perf_counter()
        stats = await d.fly_episode(s)
        out.append((stats, time.perf_counter() - t0))
    return out


def check_estimate(est: LandingOutcome | None, truth: LandingOutcome | None) -> float:
    """The daemon's own outcome (the link cannot tell: ``estimate_outcome``) against the
    SITL's: same verdict, touchdown position within 0.1 m."""
    assert truth is not None and truth.landed and truth.on_pad
    assert est is not None and est.reason == "touchdown (daemon estimate)"
    assert est.landed and est.on_pad
    err = math.hypot(est.x_m - truth.x_m, est.y_m - truth.y_m)
    assert err < 0.1
    return err


def episode_samples(d: Daemon, index: int) -> Any:
    return d.recorder.buffer.episode_arrays(index)


def check_demonstration(d: Daemon) -> Any:
    """Exactly one episode, a demonstration of human samples with finite states."""
    (ep,) = d.recorder.buffer.episodes()
    assert ep.kind == EpisodeKind.DEMONSTRATION and ep.length > 100
    cols = episode_samples(d, ep.episode_index)
    assert np.all(cols.source == int(Source.HUMAN))
    assert np.all(np.isfinite(cols.state)) and np.all(np.isfinite(cols.human_action))
    assert ep.human_count == ep.length
    return cols


def check_policy_episode(d: Daemon, index: int) -> float:
    """An autonomous episode flown by the loaded policy: every tick the policy's (a missed
    inference deadline reuses its last action once) or a HOLD (FAILSAFE, zero velocity) —
    nothing else; returns the POLICY fraction. Deadline misses depend on the shared
    machine's load, so only a clear majority is asserted (the fraction is reported)."""
    cols = episode_samples(d, index)
    assert np.all(cols.kind == int(EpisodeKind.AUTONOMOUS))
    policy, held = cols.source == int(Source.POLICY), cols.source == int(Source.FAILSAFE)
    assert np.all(policy | held)
    assert np.all(cols.action[held] == 0.0)
    assert np.mean(policy) > 0.8 and np.mean(np.isfinite(cols.policy_mean[:, 0])) > 0.8
    assert np.all(cols.policy_version == d.policy.version) and d.policy.version >= 1
    return float(np.mean(policy))


# -- the trained policy -------------------------------------------------------------------

@pytest.fixture(scope="module")
def trained_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A data dir holding a policy: 10 lockstep demonstrations + 30 epochs (~10 s)."""
    root = tmp_path_factory.mktemp("trained")
    cfg = replace(SITL, session=replace(SITL.session, demos=10),
                  run=replace(SITL.run, data_dir=str(root)))

    async def train() -> None:
        async with open_daemon(cfg, root) as d:
            res = await d.run(lambda dd: run_phases(dd, static_protocol(cfg)[:1], seed=0))
        assert res is not None and res[0].trainings and "live" in res[0].trainings[0]

    asyncio.run(train())
    assert (root / "policies").is_dir()
    return root


@pytest.fixture
def policy_dir(trained_dir: Path, tmp_path: Path) -> Path:
    """A copy of the trained data dir per test (tests stay independent)."""
    dst = tmp_path / "data"
    shutil.copytree(trained_dir, dst)
    return dst


# -- MAVSDK ---------------------------------------------------------------------------------

async def test_mavsdk_daemon_records_a_demonstration(
        free_port: Any, run_vehicle: Any, tmp_path: Path, report: Any) -> None:
    port = free_port()
    cfg = daemon_cfg("sitl-mavlink.toml", tmp_path, url=f"udpin://127.0.0.1:{port}")
    start = DEMOS[0]
    vehicle = mavlink_vehicle(port, start, cfg)
    pad = sim_pilot(cfg, vehicle.sim, seed=5)
    async with run_vehicle(vehicle), open_daemon(cfg, tmp_path, gamepad=pad) as d:
        res = await d.run(lambda dd: fly(dd, [spec(EpisodeKind.DEMONSTRATION, start, 7)]))
    assert res is not None
    ((stats, wall_s),) = res
    truth = vehicle.logic.outcomes[-1]
    check_demonstration(d)
    err = check_estimate(stats.outcome, truth)
    assert truth is not None and truth.r_m < 0.25
    report("daemon/mavsdk demo landing r_m (SITL)", truth.r_m)
    report("daemon/mavsdk demo estimate error m", err)
    report("daemon/mavsdk demo episode wall s", wall_s)
    report("daemon/mavsdk demo vehicle overruns", vehicle.counters.overruns)


async def test_mavsdk_daemon_lands_with_the_trained_policy(
        free_port: Any, run_vehicle: Any, policy_dir: Path, report: Any) -> None:
    port = free_port()
    cfg = daemon_cfg("sitl-mavlink.toml", policy_dir, url=f"udpin://127.0.0.1:{port}")
    starts = [_near(DEMOS[2], 0.2, -0.2), _near(DEMOS[7], -0.2, 0.1)]
    vehicle = mavlink_vehicle(port, starts[0], cfg)
    pad = sim_pilot(cfg, vehicle.sim, seed=6)
    specs = [spec(EpisodeKind.AUTONOMOUS, s, 40 + i) for i, s in enumerate(starts)]
    async with run_vehicle(vehicle), open_daemon(cfg, policy_dir, gamepad=pad) as d:
        n_before = len(d.recorder.buffer.episodes())
        assert d.policy.ready  # the newest good policy, loaded from policy_dir/policies
        res = await d.run(lambda dd: fly(dd, specs))
    assert res is not None and n_before == 10  # the lockstep demonstrations, recovered
    # episode 1 attached to the hovering vehicle; episode 2 took off again and flew to start
    assert vehicle.logic.episode == 1 and len(vehicle.logic.outcomes) == 2
    for i, ((stats, wall_s), truth) in enumerate(zip(res, vehicle.logic.outcomes, strict=True)):
        share = check_policy_episode(d, stats.index)
        err = check_estimate(stats.outcome, truth)
        assert truth is not None and truth.r_m < 0.5
        report(f"daemon/mavsdk policy episode {i} POLICY share", share)
        report(f"daemon/mavsdk policy landing {i} r_m (SITL)", truth.r_m)
        report(f"daemon/mavsdk policy landing {i} estimate error m", err)
        report(f"daemon/mavsdk policy episode {i} wall s", wall_s)
    report("daemon/mavsdk policy inference misses", d.counters.inference_misses)


# -- ROSflight ------------------------------------------------------------------------------

def _rosflight_ports(free_port: Any) -> dict[str, int]:
    return {"bind": free_port(), "board": free_port(), "mocap": free_port()}


async def test_rosflight_daemon_records_a_demonstration(
        free_port: Any, run_vehicle: Any, tmp_path: Path, report: Any) -> None:
    ports = _rosflight_ports(free_port)
    cfg = rosflight_cfg(ports, tmp_path)
    start = DEMOS[4]
    board = rosflight_board(ports, start)
    pad = sim_pilot(cfg, board.sim, seed=8)
    async with run_vehicle(board), open_daemon(cfg, tmp_path, gamepad=pad) as d:
        res = await d.run(lambda dd: fly(dd, [spec(EpisodeKind.DEMONSTRATION, start, 9)]))
    assert res is not None
    ((stats, wall_s),) = res
    check_demonstration(d)
    err = check_estimate(stats.outcome, board.outcome)
    assert board.outcome.r_m < 0.25 and not board.armed  # the safety pilot disarmed
    report("daemon/rosflight demo landing r_m (SITL)", board.outcome.r_m)
    report("daemon/rosflight demo estimate error m", err)
    report("daemon/rosflight demo episode wall s", wall_s)


async def test_rosflight_daemon_lands_with_the_trained_policy(
        free_port: Any, run_vehicle: Any, policy_dir: Path, report: Any) -> None:
    ports = _rosflight_ports(free_port)
    cfg = rosflight_cfg(ports, policy_dir)
    start = _near(DEMOS[6], 0.15, 0.15)
    board = rosflight_board(ports, start)
    pad = sim_pilot(cfg, board.sim, seed=10)
    async with run_vehicle(board), open_daemon(cfg, policy_dir, gamepad=pad) as d:
        assert d.policy.ready
        res = await d.run(lambda dd: fly(dd, [spec(EpisodeKind.AUTONOMOUS, start, 11)]))
    assert res is not None
    ((stats, wall_s),) = res
    share = check_policy_episode(d, stats.index)
    err = check_estimate(stats.outcome, board.outcome)
    assert board.outcome.r_m < 0.5
    report("daemon/rosflight policy POLICY share", share)
    report("daemon/rosflight policy inference misses", d.counters.inference_misses)
    report("daemon/rosflight policy landing r_m (SITL)", board.outcome.r_m)
    report("daemon/rosflight policy estimate error m", err)
    report("daemon/rosflight policy episode wall s", wall_s)
    report("daemon/rosflight RC takeovers",
           sum(e.kind == "control" and e.detail == "rc" for e in board.events))


# -- a bad radio --------------------------------------------------------------------------

async def test_mavsdk_daemon_lands_through_20pct_loss_and_50ms_latency(
        free_port: Any, run_vehicle: Any, fault_proxy: Any, policy_dir: Path,
        report: Any) -> None:
    """At 1× (the 50 ms are vehicle time too). A tick on stale telemetry or pad data is a
    HOLD (FAILSAFE sample, zero velocity) — the documented fail-safe; the rest the policy's."""
    port = free_port()
    proxy = await fault_proxy(port, loss=0.2, latency_s=0.05, seed=12)
    cfg = daemon_cfg("sitl-mavlink.toml", policy_dir, url=f"udpin://127.0.0.1:{port}")
    start = _near(DEMOS[1], -0.15, 0.2)
    vehicle = mavlink_vehicle(proxy.front_port, start, cfg, speed=1.0)
    pad = sim_pilot(cfg, vehicle.sim, seed=13)
    async with run_vehicle(vehicle), open_daemon(cfg, policy_dir, gamepad=pad) as d:
        res = await d.run(lambda dd: fly(dd, [spec(EpisodeKind.AUTONOMOUS, start, 14)]))
    assert res is not None
    ((stats, wall_s),) = res
    truth = vehicle.logic.outcomes[-1]
    share = check_policy_episode(d, stats.index)
    held = episode_samples(d, stats.index).source == int(Source.FAILSAFE)
    assert proxy.dropped > 500 and proxy.dropped / (proxy.dropped + proxy.forwarded) > 0.15
    assert not any(e.kind == "failsafe" for e in vehicle.events)  # no offboard loss
    err = check_estimate(stats.outcome, truth)
    assert truth is not None and truth.r_m < 0.5
    report("daemon/mavsdk lossy policy landing r_m (SITL)", truth.r_m)
    report("daemon/mavsdk lossy estimate error m", err)
    report("daemon/mavsdk lossy episode wall s", wall_s)
    report("daemon/mavsdk lossy FAILSAFE (hold) ticks", float(np.sum(held)))
    report("daemon/mavsdk lossy POLICY share", share)
    report("daemon/mavsdk lossy inference misses", d.counters.inference_misses)
    report("daemon/mavsdk lossy commands re-sent", d.link.retried_commands)


async def test_mavsdk_link_resends_a_command_only_after_a_timeout() -> None:
    """The link's re-send of idempotent commands (what keeps the lossy start reliable)."""
    from mavsdk.asyncio.plugins.offboard import OffboardError, OffboardResult

    link = MavsdkLink(MavsdkLinkConfig(command_retries=2), RealClock())
    results: list[OffboardResult | None] = []

    def start() -> None:  # MAVSDK's blocking call, run by the link in a thread of its own
        r = results.pop(0)
        if r is not None:
            raise OffboardError(r, "start()")

    results[:] = [OffboardResult.TIMEOUT, OffboardResult.TIMEOUT, None]
    await link._command(start, "offboard start")
    assert not results and link.retried_commands == 2
    results[:] = [OffboardResult.COMMAND_DENIED, None]
    with pytest.raises(LinkError, match="COMMAND_DENIED"):
        await link._command(start, "offboard start")
    assert results == [None]  # a denial is final
    results[:] = [OffboardResult.TIMEOUT] * 4
    with pytest.raises(LinkError, match="TIMEOUT"):
        await link._command(start, "offboard start")
    assert len(results) == 1  # 1 + command_retries attempts


async def test_a_mavsdk_call_that_never_returns_is_abandoned_not_waited_for() -> None:
    """Seen on a dead link: Action.hold blocks for good. The link gives up after
    command_timeout_s, counts it, and the stuck thread is a daemon thread outside the
    loop's executor (asyncio.run would otherwise wait for it at exit, forever)."""
    link = MavsdkLink(MavsdkLinkConfig(command_timeout_s=0.2), RealClock())
    release = threading.Event()
    try:
        with pytest.raises(LinkError, match="no answer within 0.2 s"):
            await link._call(release.wait, "hold")
        assert link.abandoned_calls == 1
        stuck = [t for t in threading.enumerate() if t.name == "mavsdk hold"]
        assert len(stuck) == 1 and stuck[0].daemon
        assert await link._call(lambda: 42, "get") == 42  # later calls are not held up
    finally:
        release.set()


async def test_mavsdk_link_cut_under_the_daemon_holds_then_fails_safe(
        free_port: Any, run_vehicle: Any, fault_proxy: Any, policy_dir: Path,
        report: Any) -> None:
    """The radio dies mid-episode: within ``telemetry.stale_s`` the daemon stops trusting
    the policy (HOLD samples, loud cue), after ``land_s`` it asks the flight stack to hold;
    the vehicle, no longer receiving setpoints, enters its offboard-loss failsafe after
    COM_OF_LOSS_T (1 s vehicle time)."""
    port = free_port()
    proxy = await fault_proxy(port, seed=15)
    cfg = daemon_cfg("sitl-mavlink.toml", policy_dir, url=f"udpin://127.0.0.1:{port}")
    start = _near(DEMOS[3], 0.2, 0.2)
    vehicle = mavlink_vehicle(proxy.front_port, start, cfg, speed=1.0)
    pad = sim_pilot(cfg, vehicle.sim, seed=16)
    cues: list[tuple[float, bool]] = []
    why: dict[float, str] = {}  # tick time → the arbiter's reason
    t_cut: list[float] = []

    def on_tick(daemon: Daemon, s: Any) -> None:
        cues.append((s.t_s, daemon.cue.alert))
        why[s.t_s] = daemon.last_decision.reason if daemon.last_decision else ""

    async def session(dd: Daemon) -> None:
        dd.on_tick = on_tick
        flight = asyncio.create_task(dd.fly_episode(spec(EpisodeKind.AUTONOMOUS, start, 17)))
        try:
            async with asyncio.timeout(30):
                while not cues or cues[-1][0] < 2.5 + cues[0][0]:
                    await asyncio.sleep(0.05)
            proxy.cut = True
            t_cut.append(dd.clock.now())
            await asyncio.sleep(3.0)
        finally:
            flight.cancel()
            with contextlib.suppress(asyncio.CancelledError, LinkError):
                await flight

    async with run_vehicle(vehicle), open_daemon(cfg, policy_dir, gamepad=pad) as d:
        await d.run(session)
    (cut,) = t_cut
    cols = d.recorder.buffer.episode_arrays(d.recorder.buffer.episodes()[-1].episode_index)
    # Before the cut the policy flies; a tick it did not fly is one the daemon counted as
    # a load effect (a missed inference deadline, telemetry delivered late), nothing else.
    before = cols.t_s < cut
    assert np.mean(cols.source[before] == int(Source.POLICY)) > 0.5
    for t in cols.t_s[before & (cols.source != int(Source.POLICY))]:
        assert why[t].startswith(("deadline missed", "telemetry stale")), why[t]
    # Ages count from the last data received, stamped by the daemon's clock (under load
    # MAVSDK still delivers a backlog after the cut; nothing arrives once it is drained).
    t_v, target = d.link.tel.t_pos, d.link.tel.target
    assert t_v is not None and target is not None and t_v > cut - 0.5
    t_data = min(t_v, target.t_s)
    after = cols.t_s - t_data > cfg.telemetry.stale_s
    assert after.any() and np.all(cols.source[after] == int(Source.FAILSAFE))
    assert np.all(cols.action[after] == 0.0)
    assert all(alert for t, alert in cues if t - t_data > cfg.telemetry.stale_s)
    requests = [t for t in d.failsafe_requests_s if t > t_data]
    land = cols.t_s[cols.t_s - t_data > cfg.telemetry.land_s]
    assert requests and requests[0] == land[0]  # on the first tick past land_s
    fs = next(e for e in vehicle.events if e.kind == "failsafe")
    age = failsafe_setpoint_age_s(vehicle, fs)
    assert 1.0 < age <= 1.0 + vehicle.cfg.physics_dt_s + 1e-9  # the first step past 1 s
    report("daemon/mavsdk cut: daemon hold request after cut s", requests[0] - cut)
    report("daemon/mavsdk cut: vehicle failsafe setpoint age s", age)
