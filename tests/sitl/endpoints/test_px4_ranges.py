"""The PX4-like endpoint refuses finite but absurd values, counts them, and says so.

A 1e30 m position setpoint, a TAKEOFF to 1e30 m AMSL and a 1e30 µs HEARTBEAT interval were
all accepted before (the vehicle climbed to the ceiling, the heartbeat stopped). Each is now
refused, counted, and the counts reach a ground station as a STATUSTEXT.
"""

from __future__ import annotations

import asyncio
import math
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as m

from aerolearn.core.types import StartPose
from aerolearn.links.mavlink_target import UdpMavlink, parse_udp_url
from sitl.endpoints.mavlink_vehicle import MavlinkVehicle, MavlinkVehicleConfig
from sitl.endpoints.px4_emulation import LogicConfig
from sitl.endpoints.px4_inputs import MAX_SPEED_MPS, decode_setpoint
from sitl.sim import PadConfig, SimConfig, Simulator

pytestmark = pytest.mark.faults  # the fault-injection suite (tests/faults/README.md)


def test_absurd_setpoints_are_bad_and_body_frd_is_unsupported_as_on_px4() -> None:
    ok = decode_setpoint(0.0, 8, 1479, (0, 0, 0), (MAX_SPEED_MPS, 0, 0), math.nan, 0.0)
    assert not isinstance(ok, str)
    assert decode_setpoint(0.0, 8, 1479, (0, 0, 0), (1e30, 0, 0), math.nan, 0.0) == "bad"
    assert decode_setpoint(0.0, 8, 1479, (0, 0, 0), (0.5, 0, 0), math.nan, 1e9) == "bad"
    assert decode_setpoint(0.0, 1, 2552, (1e30, 0, -1), (0, 0, 0), 0.0, math.nan) == "bad"
    assert decode_setpoint(0.0, 1, 2552, (3.0, 0, -1), (0, 0, 0), 1e30, math.nan) == "bad"
    # frame 12 (BODY_FRD): real PX4 rejects it; so does the emulation now
    assert decode_setpoint(0.0, 12, 1479, (0, 0, 0), (0.5, 0, 0), math.nan, 0.0) == "unsupported"


async def test_absurd_commands_are_denied_counted_and_reported(free_port: Any, run_vehicle: Any,
                                                               wait: Any) -> None:
    port = free_port()
    msgs: list[Any] = []
    client = UdpMavlink(m.MAVLink(None, 245, 190), parse_udp_url(f"udpin:127.0.0.1:{port}"),
                        msgs.append)
    await client.open()
    cfg = MavlinkVehicleConfig(mavlink_url=f"udpout:127.0.0.1:{port}", gcs_url="",
                               speed_factor=4.0, logic=LogicConfig(start_mode="ground"))
    vehicle = MavlinkVehicle(cfg, Simulator(SimConfig()), seed=1,
                             start=StartPose(0.0, 0.0, 1.5, 0.0), pad=PadConfig(motion="static"))

    def command(cmd: int, *params: float) -> None:
        p = list(params) + [math.nan] * (7 - len(params))
        client.send(m.MAVLink_command_long_message(1, 1, cmd, 0, *p))

    def acks(cmd: int) -> list[int]:
        return [a.result for a in msgs if a.get_type() == "COMMAND_ACK" and a.command == cmd]

    hb = m.MAVLINK_MSG_ID_HEARTBEAT
    try:
        async with run_vehicle(vehicle):
            await wait(lambda: any(x.get_type() == "HEARTBEAT" for x in msgs), 10, "heartbeat")
            command(m.MAV_CMD_SET_MESSAGE_INTERVAL, hb, 1e30)
            command(m.MAV_CMD_SET_MESSAGE_INTERVAL, hb, -1)  # stopping the heartbeat
            command(m.MAV_CMD_SET_MESSAGE_INTERVAL, hb, 5e5)  # 2 Hz is fine
            command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            await wait(lambda: acks(m.MAV_CMD_COMPONENT_ARM_DISARM), 10, "arm ack")
            command(m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 1e30)
            await wait(lambda: acks(m.MAV_CMD_NAV_TAKEOFF), 10, "takeoff ack")
            client.send(m.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, 8, 1479, 0, 0, 0, 1e30, 0, 0, 0, 0, 0, 0, 0))
            await wait(lambda: any(x.get_type() == "STATUSTEXT" for x in msgs), 10, "statustext")
            n_hb = sum(x.get_type() == "HEARTBEAT" for x in msgs)
            await asyncio.sleep(1.0)  # 4 s of vehicle time at 2 Hz: the heartbeat keeps coming
            n_hb_after = sum(x.get_type() == "HEARTBEAT" for x in msgs)
    finally:
        client.close()
    intervals = acks(m.MAV_CMD_SET_MESSAGE_INTERVAL)
    assert intervals == [m.MAV_RESULT_DENIED, m.MAV_RESULT_DENIED, m.MAV_RESULT_ACCEPTED]
    assert acks(m.MAV_CMD_NAV_TAKEOFF) == [m.MAV_RESULT_DENIED]
    assert not vehicle.logic.flying
    assert vehicle.counters.denied_commands == 3 and vehicle.counters.bad_setpoints == 1
    assert n_hb_after - n_hb >= 4
    texts = [x.text for x in msgs if x.get_type() == "STATUSTEXT"]
    assert any("denied_cmd=3" in t and "bad_sp=1" in t for t in texts), texts
    assert "denied_cmd=3" in vehicle.drop_summary()
