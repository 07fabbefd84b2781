"""MavsdkLink (real MAVSDK 4.x, in-process) against the SITL MAVLink vehicle over UDP.

The vehicle runs at ``SPEED`` × real time; PX4 timeouts are in vehicle time, so every
timing figure asserted here (failsafe engage times) is read from the vehicle's own event
log, not from the wall clock.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import sys
import textwrap
from collections.abc import AsyncIterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from aerolearn.core.clock import RealClock
from aerolearn.core.config import from_mapping, load_toml
from aerolearn.core.errors import ConfigError, LinkError
from aerolearn.core.types import StartPose, VelocityCommand
from aerolearn.links.mavlink_target import (
    MAV_FRAME_BODY_FRD,
    MAV_FRAME_LOCAL_NED,
    VehiclePose,
    body_frd_to_heading,
    heading_to_body_frd,
    landing_target_to_heading,
)
from aerolearn.links.mavsdk_link import MavsdkLink, MavsdkLinkConfig
from sitl.endpoints.mavlink_vehicle import MavlinkVehicle, MavlinkVehicleConfig
from sitl.endpoints.px4_emulation import LogicConfig, Mode
from sitl.sim import PadConfig, SimConfig, Simulator

ROOT = Path(__file__).resolve().parents[3]
SPEED = 3.0
START = StartPose(1.6, -1.4, 1.5, 0.6)


def make_vehicle(vehicle_port: int, *, start_mode: str = "air", **logic: Any) -> MavlinkVehicle:
    logic.setdefault("offboard_loss_action", 5)  # these tests fly the failsafe Hold
    cfg = MavlinkVehicleConfig(mavlink_url=f"udpout:127.0.0.1:{vehicle_port}", gcs_url="",
                               speed_factor=SPEED,
                               logic=LogicConfig(start_mode=start_mode, **logic))  # type: ignore[arg-type]
    return MavlinkVehicle(cfg, Simulator(SimConfig()), seed=11, start=START,
                          pad=PadConfig(motion="static"))


@contextlib.asynccontextmanager
async def linked(run_link: Any, port: int, **cfg: Any) -> AsyncIterator[MavsdkLink]:
    """A connected MavsdkLink with its run() task; closed on exit."""
    link = MavsdkLink(MavsdkLinkConfig(url=f"udpin://127.0.0.1:{port}", **cfg), RealClock())
    async with run_link(link):
        yield link


LAG_S = 0.3


async def fly_to_pad(link: MavsdkLink, vehicle: MavlinkVehicle, seek: Any, *,
                     timeout_s: float = 40.0) -> dict[str, float]:
    """Pad-seek until touchdown; returns the worst telemetry errors against the truth.

    Telemetry is compared with the truth *now*, so each error is reduced by what the
    vehicle moved during a lag allowance of LAG_S vehicle-seconds (UDP + MAVSDK hops at a
    sped-up vehicle): a wrong frame or sign still shows as metres, honest lag does not.
    """
    worst = {"pos_m": 0.0, "yaw_rad": 0.0, "alt_m": 0.0, "target_m": 0.0}
    targets = 0
    async with asyncio.timeout(timeout_s):
        while not vehicle.sim.done:
            v, tgt, truth = link.latest_vehicle(), link.latest_target(), vehicle.sim.truth()
            assert v is not None
            moved = LAG_S * math.hypot(*truth.vel_ned_mps)
            climb = LAG_S * abs(truth.vel_ned_mps[2])
            pos_err = math.dist(v.pos_ned_m, truth.pos_ned_m) - moved
            worst["pos_m"] = max(worst["pos_m"], pos_err)
            worst["yaw_rad"] = max(worst["yaw_rad"],
                                   abs(math.remainder(v.yaw_rad - truth.yaw_rad, math.tau)))
            if truth.altitude_m > 0.3:
                worst["alt_m"] = max(worst["alt_m"], abs(v.altitude_m - truth.altitude_m) - climb)
            if tgt is not None and truth.altitude_m > 0.3:
                targets += 1
                err = math.dist(tgt.pad_rel_heading_m, truth.pad_rel_heading_m) - moved
                worst["target_m"] = max(worst["target_m"], err)
            link.send(seek(tgt.pad_rel_heading_m if tgt else None))
            await asyncio.sleep(0.02)
    worst["targets"] = targets
    return worst


# -- pure parts ---------------------------------------------------------------------------

def test_frame_conversions_are_inverse_and_correct() -> None:
    v = (0.3, -0.2, 1.4)
    for roll, pitch in ((0.0, 0.0), (0.2, -0.1), (-0.3, 0.25)):
        back = body_frd_to_heading(heading_to_body_frd(v, roll, pitch), roll, pitch)
        assert back == pytest.approx(v, abs=1e-12)
    # nose pitched down: the body x axis leans towards the ground, so a point straight
    # below has a positive body-x component; rolled right, it lies to the body's left
    assert heading_to_body_frd((0.0, 0.0, 1.0), 0.0, -0.2)[0] == pytest.approx(math.sin(0.2))
    assert heading_to_body_frd((0.0, 0.0, 1.0), 0.2, 0.0)[1] == pytest.approx(math.sin(0.2))
    pose = VehiclePose((1.0, 2.0, -1.5), 0.0, 0.0, math.pi / 2)  # facing east
    rel = landing_target_to_heading(MAV_FRAME_LOCAL_NED, (1.0, 3.0, -0.1), pose)
    assert rel == pytest.approx((1.0, 0.0, 1.4))  # 1 m east = straight ahead
    assert landing_target_to_heading(MAV_FRAME_BODY_FRD, (math.nan, 0, 0), pose) is None
    assert landing_target_to_heading(9, (1, 0, 0), pose) is None


def test_config_checks_name_the_key() -> None:
    with pytest.raises(ConfigError) as err:
        MavsdkLinkConfig(url="udpin://0.0.0.0:14540")
    assert err.value.key == "url"
    with pytest.raises(ConfigError) as err:
        MavsdkLinkConfig(setpoint_rate_hz=1.0)  # PX4 needs > 2 Hz
    assert err.value.key == "setpoint_rate_hz"
    assert MavsdkLinkConfig(url="serial:///dev/ttyACM0:921600").url.startswith("serial")


# -- against the SITL vehicle -------------------------------------------------------------

async def test_connect_retries_then_reports(free_port: Any, run_vehicle: Any) -> None:
    port = free_port()
    link = MavsdkLink(MavsdkLinkConfig(url=f"udpin://127.0.0.1:{port}", connect_timeout_s=0.4,
                                       retries=1, retry_delay_s=0.1), RealClock())
    with pytest.raises(LinkError, match="after 2 attempt"):
        await link.connect()
    await link.close()
    # a vehicle that comes up while the link is still retrying is found
    vehicle = make_vehicle(port)
    link = MavsdkLink(MavsdkLinkConfig(url=f"udpin://127.0.0.1:{port}", connect_timeout_s=0.6,
                                       retries=5, retry_delay_s=0.1), RealClock())

    async def late_vehicle() -> None:
        await asyncio.sleep(0.9)
        async with run_vehicle(vehicle):
            await asyncio.sleep(30)

    task = asyncio.create_task(late_vehicle())
    try:
        await link.connect()
        assert link.flight_mode == ""  # connected (and healthy); run() not started yet
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        await link.close()


async def test_takes_off_flies_to_start_and_lands_on_the_static_pad(
        free_port: Any, run_vehicle: Any, run_link: Any, seek: Any, report: Any) -> None:
    port = free_port()
    vehicle = make_vehicle(port, start_mode="ground")
    async with run_vehicle(vehicle), linked(run_link, port) as link:
        assert not link.in_air
        await link.start_episode(START)
        v = link.latest_vehicle()
        assert v is not None and v.armed and not v.landed
        assert math.dist(v.pos_ned_m, (START.north_m, START.east_m, -START.altitude_m)) < 0.35
        assert vehicle.logic.mode is Mode.OFFBOARD
        worst = await fly_to_pad(link, vehicle, seek)
        await link.end_episode()
        assert not link.latest_vehicle().armed  # type: ignore[union-attr]
        # a second episode: take off again (the SITL restarts at the start spot), then let
        # end_episode land it through the flight stack (Action.land) and disarm
        await link.start_episode(START)
        assert vehicle.logic.episode == 2 and vehicle.logic.mode is Mode.OFFBOARD
        await link.end_episode()
        assert not link.latest_vehicle().armed  # type: ignore[union-attr]
    assert len(vehicle.logic.outcomes) == 2
    out = vehicle.logic.outcomes[0]
    assert out is not None and out.landed and out.on_pad
    assert out.r_m < 0.15
    assert worst["pos_m"] < 0.1 and worst["yaw_rad"] < 0.05 and worst["alt_m"] < 0.15
    assert worst["targets"] > 50 and worst["target_m"] < 0.2
    kinds = [e.kind for e in vehicle.events]
    assert kinds[:2] == ["armed", "mode"] and kinds.count("touchdown") == 2
    assert kinds[-1] == "disarmed"
    assert any("->LAND (land command)" in e.detail for e in vehicle.events)
    report("mavsdk static-pad landing r_m", out.r_m)


async def test_lands_through_20pct_loss_and_50ms_latency(
        free_port: Any, run_vehicle: Any, run_link: Any, fault_proxy: Any, seek: Any,
        report: Any) -> None:
    port = free_port()
    proxy = await fault_proxy(port, loss=0.2, latency_s=0.05, seed=5)
    vehicle = make_vehicle(proxy.front_port)
    async with run_vehicle(vehicle), linked(run_link, port, command_timeout_s=8.0) as link:
        await link.start_episode(None)  # attach: the vehicle is hovering at the start
        await fly_to_pad(link, vehicle, seek, timeout_s=60)
        await link.end_episode()
    out = vehicle.logic.outcomes[-1]
    assert proxy.dropped > 100
    assert out is not None and out.on_pad and out.r_m < 0.25
    assert not any(e.kind == "failsafe" for e in vehicle.events)
    report("mavsdk landing r_m with 20% loss + 50 ms", out.r_m)


async def test_link_cut_mid_flight_holds_then_lands(
        free_port: Any, run_vehicle: Any, run_link: Any, fault_proxy: Any, wait: Any,
        report: Any) -> None:
    port = free_port()
    proxy = await fault_proxy(port)
    vehicle = make_vehicle(proxy.front_port, hold_then_land_s=2.0)
    async with run_vehicle(vehicle), linked(run_link, port) as link:
        await link.start_episode(None)
        link.send(VelocityCommand(0.3, 0.0, 0.0, 0.0))
        await wait(lambda: vehicle.logic.mode is Mode.OFFBOARD and vehicle.t_s > 2.0, 10,
                   "offboard")
        proxy.cut = True
        await wait(lambda: any(e.kind == "touchdown" for e in vehicle.events), 20,
                   "failsafe landing")
    fs = next(e for e in vehicle.events if e.kind == "failsafe")
    sp = vehicle.logic.setpoint
    assert sp is not None  # exact age (the event's text rounds it: 1.0004 read as 1.0)
    age = fs.t_s - sp.t_s
    assert float(fs.detail.split("age=")[1]) == pytest.approx(age, abs=6e-4)
    # COM_OF_LOSS_T = 1 s (vehicle time), caught on the first physics step past it
    assert 1.0 < age <= 1.0 + vehicle.cfg.physics_dt_s + 1e-9
    land = next(e for e in vehicle.events if "->LAND" in e.detail)
    assert land.t_s - fs.t_s == pytest.approx(2.0, abs=0.02)
    report("offboard-loss failsafe engage s (link cut)", age)


KILL_SCRIPT = textwrap.dedent("""
    import asyncio, sys
    from aerolearn.core.clock import RealClock
    from aerolearn.links.mavsdk_link import MavsdkLink, MavsdkLinkConfig
    from aerolearn.core.types import VelocityCommand

    async def main(url):
        link = MavsdkLink(MavsdkLinkConfig(url=url, start="attach"), RealClock())
        await link.connect()
        async with asyncio.TaskGroup() as tg:
            tg.create_task(link.run())
            await link.start_episode(None)
            link.send(VelocityCommand(0.2, 0.0, 0.0, 0.0))
            print("STREAMING", flush=True)
            await asyncio.sleep(3600)

    asyncio.run(main(sys.argv[1]))
""")


async def test_daemon_killed_failsafe_engages_within_com_of_loss_t(
        free_port: Any, run_vehicle: Any, wait: Any, tmp_path: Path, report: Any) -> None:
    port = free_port()
    script = tmp_path / "daemon.py"
    script.write_text(KILL_SCRIPT)
    vehicle = make_vehicle(port, hold_then_land_s=0.0)  # stay in the failsafe hold
    async with run_vehicle(vehicle):
        proc = await asyncio.create_subprocess_exec(
            sys.executable, str(script), f"udpin://127.0.0.1:{port}",
            stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.DEVNULL)
        try:
            assert proc.stdout is not None
            line = await asyncio.wait_for(proc.stdout.readline(), 30)
            assert line.strip() == b"STREAMING"
            await wait(lambda: vehicle.logic.mode is Mode.OFFBOARD, 10, "offboard")
            await asyncio.sleep(0.5)
            proc.kill()  # SIGKILL: no cleanup, the setpoint stream just stops
            await proc.wait()
            await wait(lambda: any(e.kind == "failsafe" for e in vehicle.events), 10,
                       "failsafe")
            await asyncio.sleep(0.5)  # 1.5 s vehicle time in the hold
        finally:
            if proc.returncode is None:
                proc.kill()
                await proc.wait()
    fs = next(e for e in vehicle.events if e.kind == "failsafe")
    age = float(fs.detail.split("age=")[1])
    assert 1.0 <= age <= 1.02
    assert vehicle.logic.mode is Mode.HOLD and vehicle.logic.flying
    report("offboard-loss failsafe engage s (daemon kill -9)", age)


async def test_stale_send_becomes_hold_and_hold_leaves_offboard(
        free_port: Any, run_vehicle: Any, run_link: Any, wait: Any) -> None:
    port = free_port()
    vehicle = make_vehicle(port)
    async with run_vehicle(vehicle), linked(run_link, port, setpoint_timeout_s=0.3) as link:
        await link.start_episode(None)
        link.send(VelocityCommand(0.4, 0.0, 0.0, 0.0))
        await wait(lambda: vehicle.logic.mode is Mode.OFFBOARD and vehicle.logic.setpoint
                   is not None and vehicle.logic.setpoint.xyz[0] > 0.3, 10, "forward")
        # no more send(): after setpoint_timeout_s the link streams zero velocity
        await wait(lambda: link.stale_setpoints > 0 and vehicle.logic.setpoint is not None
                   and vehicle.logic.setpoint.xyz == (0.0, 0.0, 0.0), 10, "HOLD streamed")
        modes = [vehicle.logic.mode]
        await link.hold()
        modes.append(vehicle.logic.mode)
        assert modes == [Mode.OFFBOARD, Mode.HOLD]
        await wait(lambda: link.flight_mode == "HOLD", 10, "HOLD reported")
    assert not any(e.kind == "failsafe" for e in vehicle.events)


@pytest.mark.parametrize("name", ["px4.toml", "sitl-mavlink.toml"])
def test_shipped_configs_load(name: str) -> None:
    table = dict(load_toml(ROOT / "configs" / name)["link"])
    assert table.pop("type") == "mavsdk"
    cfg = from_mapping(MavsdkLinkConfig, table, prefix="link", source=name)
    if name == "px4.toml":  # documents the defaults: they must be the real ones
        shipped = {"failsafe_params": {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 4.0},
                   "set_failsafe_params": True}  # the defaults expect and set nothing
        assert cfg == replace(MavsdkLinkConfig(), **shipped)
    else:
        assert cfg.retries == 5 and cfg.url == "udpin://127.0.0.1:14540"


async def test_fly_to_start_flies_the_start_height_above_ground_not_px4s_drifted_z(
        free_port: Any, run_vehicle: Any, run_link: Any) -> None:
    """Issue 9: PX4 SIH's EKF height drifts metres above the truth (GPS/baro height). The
    fly-to took the start altitude as PX4's z: the vehicle was sent towards the ground
    (or kept on it) and hovered there, "did not reach the start pose", every episode after.
    The start height is above ground, from the range sensor, whatever PX4's z says."""
    port = free_port()
    bias_m = 2.2  # measured in the failing state: PX4 z -2.3 m with the vehicle on the floor
    vehicle = make_vehicle(port, start_mode="ground", height_bias_m=bias_m)
    async with run_vehicle(vehicle), linked(run_link, port, start_timeout_s=20.0) as link:
        await link.start_episode(START)
        truth = vehicle.sim.truth()
        v = link.latest_vehicle()
        assert v is not None and vehicle.logic.mode is Mode.OFFBOARD
        assert abs(truth.altitude_m - START.altitude_m) < 0.3  # at the start height, truly
        assert math.dist(truth.pos_ned_m[:2], (START.north_m, START.east_m)) < 0.3
        assert v.pos_ned_m[2] < -START.altitude_m - bias_m + 0.4  # PX4's z is the biased one
        await link.end_episode()
