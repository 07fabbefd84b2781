"""The SITL PX4-like MAVLink vehicle, driven by a raw pymavlink client over UDP loopback."""

from __future__ import annotations

import asyncio
import math
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as m

from aerolearn.core.errors import ConfigError
from aerolearn.core.types import StartPose
from aerolearn.links.mavlink_target import UdpMavlink, body_frd_to_heading, parse_udp_url
from sitl.endpoints.cli import main as cli_main
from sitl.endpoints.cli import parse_start
from sitl.endpoints.mavlink_vehicle import MavlinkVehicle, MavlinkVehicleConfig
from sitl.endpoints.px4_emulation import PARAMS, LogicConfig, Mode, px4_custom_mode
from sitl.endpoints.px4_inputs import decode_setpoint
from sitl.sim import PadConfig, SimConfig, Simulator

START = StartPose(0.8, -1.2, 1.5, 0.4)
SPEED = 4.0  # vehicle time runs 4x the wall clock; all assertions are in vehicle time


class Client:
    """A GCS/companion: a udpin endpoint collecting everything the vehicle sends."""

    def __init__(self, port: int, sysid: int = 245, compid: int = 190) -> None:
        self.msgs: list[Any] = []
        self.ep = UdpMavlink(m.MAVLink(None, sysid, compid),
                             parse_udp_url(f"udpin:127.0.0.1:{port}"), self.msgs.append)

    def of(self, kind: str) -> list[Any]:
        return [x for x in self.msgs if x.get_type() == kind]

    def acks(self, command: int) -> list[int]:
        return [a.result for a in self.of("COMMAND_ACK") if a.command == command]

    def command(self, cmd: int, *params: float, target: int = 1) -> None:
        p = list(params) + [math.nan] * (7 - len(params))
        self.ep.send(m.MAVLink_command_long_message(target, 1, cmd, 0, *p))

    def velocity(self, f: float, r: float, d: float, yaw_rate: float = 0.0, *,
                 frame: int = 8, mask: int = 1479) -> None:
        self.ep.send(m.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, frame, mask, 0, 0, 0, f, r, d, 0, 0, 0, 0, yaw_rate))


def make_vehicle(port: int, **kw: Any) -> MavlinkVehicle:
    logic = kw.pop("logic", LogicConfig())
    cfg = MavlinkVehicleConfig(mavlink_url=f"udpout:127.0.0.1:{port}", gcs_url="",
                               speed_factor=SPEED, logic=logic, **kw)
    return MavlinkVehicle(cfg, Simulator(SimConfig()), seed=3, start=START,
                          pad=PadConfig(motion="static"))


async def open_client(port: int, **kw: Any) -> Client:
    c = Client(port, **kw)
    await c.ep.open()
    return c


# -- pure parts ---------------------------------------------------------------------------

def test_px4_custom_modes_match_px4_encoding() -> None:
    assert px4_custom_mode(Mode.OFFBOARD) == 0x00060000
    assert px4_custom_mode(Mode.HOLD) == 0x03040000
    assert px4_custom_mode(Mode.TAKEOFF) == 0x02040000
    assert px4_custom_mode(Mode.LAND) == 0x06040000


def test_decode_setpoint_accepts_mavsdk_body_velocity_and_rejects_others() -> None:
    sp = decode_setpoint(1.0, 8, 1479, (0, 0, 0), (0.5, -0.2, 0.1), math.nan, 0.3)
    assert not isinstance(sp, str)
    assert sp.kind == "velocity_body" and sp.xyz == (0.5, -0.2, 0.1)
    assert sp.yaw_rate_rad_s == 0.3 and sp.yaw_rad is None
    pos = decode_setpoint(1.0, 1, 2552, (1.0, 2.0, -1.5), (0, 0, 0), 0.5, math.nan)
    assert not isinstance(pos, str) and pos.kind == "position_ned" and pos.yaw_rad == 0.5
    assert decode_setpoint(1.0, 9, 1479, (0, 0, 0), (1, 0, 0), 0, 0) == "unsupported"
    assert decode_setpoint(1.0, 8, 1479 & ~448, (0, 0, 0), (1, 0, 0), 0, 0) == "unsupported"
    assert decode_setpoint(1.0, 8, 1479, (0, 0, 0), (math.nan, 0, 0), 0, 0) == "bad"


def test_endpoints_refuse_non_loopback_unless_allowed() -> None:
    with pytest.raises(ConfigError) as err:
        MavlinkVehicleConfig(mavlink_url="udpout:10.1.2.3:14540")
    assert err.value.key == "mavlink_url"
    assert MavlinkVehicleConfig(mavlink_url="udpout:10.1.2.3:14540", allow_remote=True)
    with pytest.raises(ConfigError):
        parse_udp_url("tcp:127.0.0.1:5760")


def test_cli_parses_start_and_rejects_bad_options(capsys: pytest.CaptureFixture[str]) -> None:
    s = parse_start("1,-2,1.5,90")
    assert (s.north_m, s.east_m, s.altitude_m) == (1.0, -2.0, 1.5)
    assert s.yaw_rad == pytest.approx(math.pi / 2)
    assert cli_main(["--start", "1,2"]) == 2
    assert cli_main(["--gcs", "udpout:192.168.1.9:14550"]) == 2
    assert "[--gcs]" in capsys.readouterr().err


def test_cli_runs_for_a_bounded_time(free_port: Any) -> None:
    rc = cli_main(["--mavlink", f"udpout:127.0.0.1:{free_port()}", "--gcs", "none",
                   "--duration", "0.3", "--speed-factor", "2"])
    assert rc == 0


# -- over UDP -----------------------------------------------------------------------------

async def test_streams_px4_telemetry(free_port: Any, run_vehicle: Any, wait: Any) -> None:
    port = free_port()
    client = await open_client(port)
    vehicle = make_vehicle(port)
    try:
        async with run_vehicle(vehicle):
            await wait(lambda: len(client.of("HEARTBEAT")) >= 2 and client.of("LANDING_TARGET"),
                       10, "two heartbeats and a landing target")
            truth = vehicle.sim.truth()
    finally:
        client.ep.close()
    hb = client.of("HEARTBEAT")[-1]
    assert (hb.type, hb.autopilot) == (m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4)
    assert hb.custom_mode == px4_custom_mode(Mode.HOLD)
    assert hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    st = client.of("SYS_STATUS")[-1]
    assert st.onboard_control_sensors_health & m.MAV_SYS_STATUS_PREARM_CHECK
    assert client.of("EXTENDED_SYS_STATE")[-1].landed_state == m.MAV_LANDED_STATE_IN_AIR
    lp = client.of("LOCAL_POSITION_NED")[-1]
    assert math.dist((lp.x, lp.y, lp.z), truth.pos_ned_m) < 0.1
    gp = client.of("GLOBAL_POSITION_INT")[-1]
    assert gp.relative_alt == pytest.approx(1500, abs=60)
    assert client.of("ATTITUDE")[-1].yaw == pytest.approx(START.yaw_rad, abs=0.05)
    assert client.of("DISTANCE_SENSOR")[-1].current_distance == pytest.approx(150, abs=6)
    lt = client.of("LANDING_TARGET")[-1]
    assert lt.frame == m.MAV_FRAME_BODY_FRD and lt.position_valid == 1
    rel = body_frd_to_heading((lt.x, lt.y, lt.z), truth_roll(truth), truth_pitch(truth))
    assert math.dist(rel, truth.pad_rel_heading_m) < 0.1


def truth_roll(t: Any) -> float:
    w, x, y, z = t.quat_wxyz
    return math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))


def truth_pitch(t: Any) -> float:
    w, x, y, z = t.quat_wxyz
    return math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))


async def test_acks_every_command(free_port: Any, run_vehicle: Any, wait: Any) -> None:
    port = free_port()
    client = await open_client(port)
    vehicle = make_vehicle(port)
    cases = [  # (command, params, expected MAV_RESULT)
        (31010, (), m.MAV_RESULT_UNSUPPORTED),  # unknown command
        (m.MAV_CMD_REQUEST_MESSAGE, (m.MAVLINK_MSG_ID_AUTOPILOT_VERSION,), m.MAV_RESULT_ACCEPTED),
        (m.MAV_CMD_REQUEST_MESSAGE, (), m.MAV_RESULT_DENIED),  # all NaN
        (m.MAV_CMD_SET_MESSAGE_INTERVAL, (m.MAVLINK_MSG_ID_LANDING_TARGET, -1), 0),
        # PX4 (measured, tests/conformance): offboard with no setpoints is accepted and the
        # mode stays; disarm in the air is temporarily rejected; take-off in the air accepted
        (m.MAV_CMD_DO_SET_MODE, (1, 6, 0), m.MAV_RESULT_ACCEPTED),
        (m.MAV_CMD_COMPONENT_ARM_DISARM, (0,), m.MAV_RESULT_TEMPORARILY_REJECTED),
        (m.MAV_CMD_COMPONENT_ARM_DISARM, (math.nan,), m.MAV_RESULT_DENIED),
        (m.MAV_CMD_NAV_TAKEOFF, (), m.MAV_RESULT_ACCEPTED),
    ]
    try:
        async with run_vehicle(vehicle):
            await wait(lambda: client.of("HEARTBEAT"), 10, "heartbeat")
            for cmd, params, _ in cases:
                client.command(cmd, *params)
            await wait(lambda: len(client.of("COMMAND_ACK")) >= len(cases), 10, "acks")
            n_lt = len(client.of("LANDING_TARGET"))
            await asyncio.sleep(0.3)  # 1.2 s of vehicle time with the stream disabled
            n_lt_after = len(client.of("LANDING_TARGET"))
    finally:
        client.ep.close()
    for cmd, _, expected in cases:
        assert expected in client.acks(cmd), (cmd, client.acks(cmd))
    assert client.of("AUTOPILOT_VERSION")[0].capabilities & m.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert n_lt_after == n_lt
    assert vehicle.counters.unsupported_commands == 1
    assert vehicle.logic.mode in (Mode.HOLD, Mode.TAKEOFF) and vehicle.logic.armed
    assert vehicle.logic.user_mode is Mode.TAKEOFF  # offboard without setpoints never entered


async def test_offboard_flies_setpoints_and_failsafe_engages_within_com_of_loss_t(
        free_port: Any, run_vehicle: Any, wait: Any) -> None:
    port = free_port()
    client = await open_client(port)
    logic = LogicConfig(hold_then_land_s=1.5, offboard_loss_action=5)  # COM_OBL_RC_ACT Hold
    vehicle = make_vehicle(port, logic=logic)
    try:
        async with run_vehicle(vehicle):
            await wait(lambda: client.of("HEARTBEAT"), 10, "heartbeat")
            for _ in range(5):
                client.velocity(0.6, 0.0, 0.0)
                await asyncio.sleep(0.02)
            client.command(m.MAV_CMD_DO_SET_MODE, 1, 6, 0)
            t_end = vehicle.t_s + 2.0
            while vehicle.t_s < t_end:  # 2 s of vehicle time at 12.5 Hz (vehicle time)
                client.velocity(0.6, 0.0, 0.0)
                await asyncio.sleep(0.02)
            fwd_speed = _forward_speed(vehicle)
            await wait(lambda: any(e.kind == "touchdown" for e in vehicle.events), 20,
                       "failsafe hold, then land")
    finally:
        client.ep.close()
    assert m.MAV_RESULT_ACCEPTED in client.acks(m.MAV_CMD_DO_SET_MODE)
    assert fwd_speed == pytest.approx(0.6, abs=0.15)
    kinds = [e.kind for e in vehicle.events]
    assert kinds.index("failsafe") < kinds.index("touchdown")
    fs = next(e for e in vehicle.events if e.kind == "failsafe")
    age = float(fs.detail.split("age=")[1])
    assert logic.of_loss_timeout_s < age <= logic.of_loss_timeout_s + 2 * 0.01
    land = next(e for e in vehicle.events if e.kind == "mode" and "->LAND" in e.detail)
    assert land.t_s - fs.t_s == pytest.approx(logic.hold_then_land_s, abs=0.02)


def _forward_speed(vehicle: MavlinkVehicle) -> float:
    t = vehicle.sim.truth()
    vn, ve = t.vel_ned_mps[0], t.vel_ned_mps[1]
    return float(math.cos(t.yaw_rad) * vn + math.sin(t.yaw_rad) * ve)


async def test_ignores_and_counts_foreign_malformed_and_unsupported(
        free_port: Any, run_vehicle: Any, wait: Any) -> None:
    port = free_port()
    client = await open_client(port)
    vehicle = make_vehicle(port, allowed_sysids=(245,))
    good = m.MAVLink_command_long_message(1, 1, 31011, 0, *([0.0] * 7))
    try:
        async with run_vehicle(vehicle):
            await wait(lambda: client.of("HEARTBEAT"), 10, "heartbeat")
            ep = client.ep
            client.command(31011, target=7)  # addressed to another system
            ep.send(m.MAVLink_command_long_message(1, 1, 31011, 0, *([0.0] * 7)))  # good one
            raw = bytearray(good.pack(m.MAVLink(None, 99, 1)))  # a sender not allowed
            ep.write(bytes(raw))
            spoof = good.pack(m.MAVLink(None, 1, 1))  # our own sys+comp id
            ep.write(spoof)
            bad_crc = bytearray(good.pack(m.MAVLink(None, 245, 190)))
            bad_crc[-1] ^= 0xFF
            ep.write(bytes(bad_crc))
            ep.write(b"\x00garbage\xff" * 5)
            ep.write(bytes(good.pack(m.MAVLink(None, 245, 190)))[:-4])  # truncated
            client.velocity(1.0, 0, 0, frame=9)  # BODY_OFFSET_NED: not supported
            client.velocity(math.nan, 0, 0)  # NaN
            await wait(lambda: vehicle.counters.unsupported_setpoints and
                       vehicle.counters.bad_setpoints, 10, "setpoints counted")
            await asyncio.sleep(0.2)
    finally:
        client.ep.close()
    assert client.acks(31011) == [m.MAV_RESULT_UNSUPPORTED]  # only the good one answered
    assert vehicle.counters.foreign == 3
    wire = vehicle.endpoints[0].counters
    assert wire.malformed >= 3
    assert vehicle.counters.unsupported_setpoints == 1 and vehicle.counters.bad_setpoints == 1
    assert vehicle.logic.setpoint is None  # nothing flyable arrived
    assert vehicle.logic.mode is Mode.HOLD


async def test_parameter_protocol(free_port: Any, run_vehicle: Any, wait: Any) -> None:
    port = free_port()
    client = await open_client(port)
    vehicle = make_vehicle(port)
    try:
        async with run_vehicle(vehicle):
            await wait(lambda: client.of("HEARTBEAT"), 10, "heartbeat")
            client.ep.send(m.MAVLink_param_request_list_message(1, 1))
            client.ep.send(m.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 2.5, 9))
            client.ep.send(m.MAVLink_param_set_message(1, 1, b"MPC_LAND_SPEED", -1.0, 9))
            await wait(lambda: len(client.of("PARAM_VALUE")) >= len(PARAMS) + 2, 10,
                       "param values")
    finally:
        client.ep.close()
    values = {p.param_id: p.param_value for p in client.of("PARAM_VALUE")}
    assert values["MIS_TAKEOFF_ALT"] == pytest.approx(2.5)  # PX4's default
    assert values["COM_OF_LOSS_T"] == pytest.approx(2.5)
    assert values["MPC_LAND_SPEED"] == pytest.approx(0.7)  # refused: unchanged
    assert vehicle.logic.cfg.of_loss_timeout_s == pytest.approx(2.5)
