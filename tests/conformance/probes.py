"""Conformance probes: one flight script, written once against a MAVLink target.

A :class:`Target` is a pymavlink client (udpin) on the onboard port of a PX4-like vehicle:
the SITL emulation (:class:`sitl.endpoints.mavlink_vehicle.MavlinkVehicle`) or a real PX4
SIH. :func:`measure` flies the same sequence on either and returns what it measured
(modes, acks, parameter values, stream rates, failsafe timing, land detection, re-arm),
keyed by name. Times are the target's own (``time_boot_ms``), so an emulation running
faster than the wall clock measures the same figures; the tests compare them with PX4's.
"""

from __future__ import annotations

import asyncio
import math
import struct
from collections import Counter
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as m

from aerolearn.links.mavlink_target import UdpMavlink, parse_udp_url

# PX4 custom_mode values (main << 16 | sub << 24)
OFFBOARD, HOLD, TAKEOFF, LAND, RTL = 0x00060000, 0x03040000, 0x02040000, 0x06040000, 0x05040000
MODE_ARGS = {OFFBOARD: (6, 0), HOLD: (4, 3), LAND: (4, 6)}
PARAM_NAMES = ("MIS_TAKEOFF_ALT", "MPC_TKO_SPEED", "MPC_LAND_SPEED", "COM_OBL_RC_ACT",
               "COM_OF_LOSS_T", "NAV_RCL_ACT", "COM_DISARM_LAND", "COM_DISARM_PRFLT",
               "COM_OBC_LOSS_T", "RTL_RETURN_ALT", "LNDMC_Z_VEL_MAX")
INT_PARAMS = {"COM_OBL_RC_ACT", "NAV_RCL_ACT"}
ARMED = m.MAV_MODE_FLAG_SAFETY_ARMED


class Target:
    """A MAVLink client of one vehicle: every message kept with the target's time."""

    def __init__(self, port: int, sysid: int, speed: float = 1.0) -> None:
        self.sysid, self.speed = sysid, speed
        self.t = 0.0  # target time (s): the newest time_boot_ms seen
        self.msgs: list[tuple[float, Any]] = []
        self.ep = UdpMavlink(m.MAVLink(None, 245, 190),
                             parse_udp_url(f"udpin:127.0.0.1:{port}"), self._on)
        self.hb: Any = None
        self.alt_m = math.nan  # DISTANCE_SENSOR (SIH: true height above ground)
        self.landed_state = 0
        self.pos: Any = None  # LOCAL_POSITION_NED
        self.yaw = 0.0
        self._sp: tuple[int, tuple[float, float, float]] | None = None  # streamed setpoint

    def _on(self, msg: Any) -> None:
        if msg.get_srcSystem() != self.sysid:
            return
        tb = getattr(msg, "time_boot_ms", None)
        if isinstance(tb, int) and tb > 0:
            self.t = max(self.t, tb / 1000.0)
        kind = msg.get_type()
        self.msgs.append((self.t, msg))
        if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            self.hb = msg
        elif kind == "DISTANCE_SENSOR":
            self.alt_m = msg.current_distance / 100.0
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = msg.landed_state
        elif kind == "LOCAL_POSITION_NED":
            self.pos = msg
        elif kind == "ATTITUDE":
            self.yaw = msg.yaw

    @property
    def mode(self) -> int:
        return -1 if self.hb is None else int(self.hb.custom_mode)

    @property
    def armed(self) -> bool:
        return self.hb is not None and bool(self.hb.base_mode & ARMED)

    def forward_mps(self) -> float:
        p = self.pos
        return math.nan if p is None else p.vx * math.cos(self.yaw) + p.vy * math.sin(self.yaw)

    # -- waiting, in target time ----------------------------------------------------------
    async def until(self, cond: Callable[[], bool], timeout_s: float) -> bool:
        """Wait until ``cond()`` or ``timeout_s`` of target time (False on timeout)."""
        t_end, wall_end = self.t + timeout_s, asyncio.get_running_loop().time() + \
            timeout_s / self.speed + 5.0
        while not cond():
            if self.t >= t_end or asyncio.get_running_loop().time() > wall_end:
                return False
            await asyncio.sleep(0.005)
        return True

    async def sleep(self, s: float) -> None:
        t_end = self.t + s
        await self.until(lambda: self.t >= t_end, s)

    # -- sending --------------------------------------------------------------------------
    def command(self, cmd: int, *params: float) -> int:
        """Send COMMAND_LONG; returns the index in ``msgs`` after which its acks arrive."""
        p = list(params) + [math.nan] * (7 - len(params))
        self.ep.send(m.MAVLink_command_long_message(self.sysid, 1, cmd, 0, *p))
        return len(self.msgs)

    def acks(self, cmd: int, since: int) -> list[int]:
        return [x.result for _, x in self.msgs[since:]
                if x.get_type() == "COMMAND_ACK" and x.command == cmd]

    async def ack(self, cmd: int, *params: float, settle_s: float = 0.5) -> list[int]:
        """All COMMAND_ACK results of one command (PX4 may send more than one)."""
        i = self.command(cmd, *params)
        await self.until(lambda: bool(self.acks(cmd, i)), 3.0)
        await self.sleep(settle_s)
        return self.acks(cmd, i)

    async def set_mode(self, mode: int, *, expect: bool = True) -> list[int]:
        """DO_SET_MODE; all its acks. Waits (1.5 s: heartbeats are 1 Hz) for the mode."""
        main, sub = MODE_ARGS[mode]
        acks = await self.ack(m.MAV_CMD_DO_SET_MODE, 1, main, sub, settle_s=0.2)
        if expect:
            await self.until(lambda: self.mode == mode, 1.5)
        return acks

    def stream(self, frame: int | None, vel: tuple[float, float, float] = (0.0, 0.0, 0.0)
               ) -> None:
        """Velocity setpoints sent at 20 Hz of target time by :meth:`streamer`; None stops."""
        self._sp = None if frame is None else (frame, vel)

    async def streamer(self) -> None:
        while True:
            if self._sp is not None:
                frame, (vx, vy, vz) = self._sp
                self.ep.send(m.MAVLink_set_position_target_local_ned_message(
                    int(self.t * 1000), self.sysid, 1, frame, 0b010111000111, 0, 0, 0,
                    vx, vy, vz, 0, 0, 0, 0, 0))
            await asyncio.sleep(0.05 / self.speed)

    async def param(self, name: str) -> float | None:
        i = len(self.msgs)
        self.ep.send(m.MAVLink_param_request_read_message(self.sysid, 1, name.encode(), -1))
        await self.until(lambda: self._param_in(name, i) is not None, 3.0)
        return self._param_in(name, i)

    def _param_in(self, name: str, since: int) -> float | None:
        for _, x in self.msgs[since:]:
            if x.get_type() == "PARAM_VALUE" and x.param_id == name:
                v = float(x.param_value)
                if x.param_type == m.MAV_PARAM_TYPE_INT32:  # PX4 packs ints bytewise
                    v = float(struct.unpack("<i", struct.pack("<f", v))[0])
                return v
        return None

    async def set_param(self, name: str, value: float) -> float | None:
        i = len(self.msgs)
        wire = struct.unpack("<f", struct.pack("<i", int(value)))[0] if name in INT_PARAMS \
            else value
        ptype = m.MAV_PARAM_TYPE_INT32 if name in INT_PARAMS else m.MAV_PARAM_TYPE_REAL32
        self.ep.send(m.MAVLink_param_set_message(self.sysid, 1, name.encode(), wire, ptype))
        await self.until(lambda: self._param_in(name, i) is not None, 3.0)
        return self._param_in(name, i)


# -- probes ------------------------------------------------------------------------------

async def probe_static(tg: Target, out: dict[str, Any]) -> None:
    """On the ground, disarmed: heartbeat, parameters, AUTOPILOT_VERSION, streams."""
    await tg.until(lambda: tg.hb is not None and tg.t > 0, 20.0)
    hb = tg.hb
    out["ground_base_mode"], out["ground_custom_mode"] = hb.base_mode, hb.custom_mode
    out["ground_system_status"] = hb.system_status
    out["ground_landed_state"] = tg.landed_state
    for name in PARAM_NAMES:
        out[f"param.{name}"] = await tg.param(name)
    i = tg.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    await tg.until(lambda: any(x.get_type() == "AUTOPILOT_VERSION" for _, x in tg.msgs[i:]),
                   3.0)
    av = [x for _, x in tg.msgs[i:] if x.get_type() == "AUTOPILOT_VERSION"]
    out["autopilot_version"] = None if not av else {
        "capabilities": av[0].capabilities, "flight_sw_version": av[0].flight_sw_version}
    i, t0 = len(tg.msgs), tg.t
    await tg.sleep(4.0)
    counts = Counter(x.get_type() for _, x in tg.msgs[i:] if x.get_srcComponent() == 1)
    out["stream_rates_hz"] = {k: n / (tg.t - t0) for k, n in counts.items()}


async def probe_ground_acks(tg: Target, out: dict[str, Any]) -> None:
    """Commands on the ground: offboard with no setpoints, take-off disarmed, HOLD, arm."""
    out["ack.offboard_no_setpoints_ground"] = await tg.set_mode(OFFBOARD, expect=False)
    await tg.sleep(1.2)
    out["mode_after_offboard_ground"] = tg.mode
    out["ack.takeoff_disarmed"] = await tg.ack(m.MAV_CMD_NAV_TAKEOFF)
    out["ack.hold_ground"] = await tg.set_mode(HOLD)
    out["ack.arm_in_hold"] = await tg.ack(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)


async def probe_takeoff(tg: Target, out: dict[str, Any]) -> None:
    """Take-off to MIS_TAKEOFF_ALT: climb rate, mode after, heartbeat in the air, acks."""
    out["ack.takeoff"] = await tg.ack(m.MAV_CMD_NAV_TAKEOFF, settle_s=0.0)
    samples: list[tuple[float, float]] = []
    t0 = tg.t

    def done() -> bool:
        samples.append((tg.t, tg.alt_m))
        return tg.mode == HOLD and tg.t - t0 > 1.0

    out["takeoff_done"] = await tg.until(done, 25.0)
    await tg.sleep(1.0)
    out["takeoff_alt_m"] = tg.alt_m
    t1 = next((t for t, a in samples if a >= 0.8), math.nan)
    t2 = next((t for t, a in samples if a >= 1.6), math.nan)
    out["takeoff_climb_mps"] = 0.8 / (t2 - t1)
    out["air_hold_base_mode"] = tg.hb.base_mode
    out["air_landed_state"] = tg.landed_state
    out["ack.takeoff_in_air"] = await tg.ack(m.MAV_CMD_NAV_TAKEOFF)
    out["ack.disarm_in_air"] = await tg.ack(m.MAV_CMD_COMPONENT_ARM_DISARM, 0)


async def probe_offboard(tg: Target, out: dict[str, Any]) -> None:
    """Offboard: acks, heartbeat, a 1 m/s body step (frame 8), frame 1, then only frame
    12 after a kept 1 m/s setpoint: the loss timing and the default loss action."""
    tg.stream(8)
    await tg.sleep(1.0)
    out["ack.offboard"] = await tg.set_mode(OFFBOARD)
    out["offboard_custom_mode"], out["offboard_base_mode"] = tg.mode, tg.hb.base_mode
    await tg.sleep(1.5)
    tg.stream(8, (1.0, 0.0, 0.0))
    t0, step = tg.t, []
    for k in (1, 2, 3):
        await tg.until(lambda k=k: tg.t >= t0 + k, 2.0)
        step.append(tg.forward_mps())
    out["velocity_step_mps"] = step
    tg.stream(1, (0.0, 0.0, 0.0))
    await tg.sleep(1.5)
    tg.stream(1, (0.0, 0.6, 0.0))
    await tg.sleep(2.0)
    out["frame1_east_mps"] = tg.pos.vy
    out["frame1_mode"] = tg.mode
    tg.stream(8, (1.0, 0.0, 0.0))
    await tg.sleep(2.0)
    v_last, t_last = tg.forward_mps(), tg.t
    tg.stream(12, (0.0, 0.0, 0.0))  # rejected by PX4: the 1 m/s setpoint is the last one
    await tg.until(lambda: tg.t >= t_last + 0.8, 2.0)
    out["kept_setpoint_mps"] = (v_last, tg.forward_mps())
    await tg.until(lambda: tg.mode != OFFBOARD, 6.0)
    out["loss_after_s"], out["loss_mode"] = tg.t - t_last, tg.mode
    tg.stream(None)
    alt0, p0 = tg.alt_m, tg.pos
    await tg.sleep(4.0)
    out["rtl_climb_m"], out["rtl_alt_after_4s_m"] = tg.alt_m - alt0, tg.alt_m
    out["rtl_home_closer_m"] = math.hypot(p0.x, p0.y) - math.hypot(tg.pos.x, tg.pos.y)
    out["rtl_mode_after_4s"] = tg.mode


async def probe_loss_land(tg: Target, out: dict[str, Any]) -> None:
    """COM_OBL_RC_ACT = 4: offboard loss lands; land detection, auto-disarm, mode revert."""
    out["set.COM_OBL_RC_ACT"] = await tg.set_param("COM_OBL_RC_ACT", 4)
    tg.stream(8)
    await tg.sleep(1.0)
    out["ack.offboard_from_rtl"] = await tg.set_mode(OFFBOARD)
    tg.stream(8, (0.0, 0.0, -1.0))  # climb to 4 m: LAND then reaches MPC_LAND_SPEED
    await tg.until(lambda: tg.alt_m >= 4.0, 6.0)
    tg.stream(8)
    await tg.sleep(1.0)
    tg.stream(None)
    t_last = tg.t
    await tg.until(lambda: tg.mode != OFFBOARD, 6.0)
    out["land_loss_after_s"], out["land_loss_mode"] = tg.t - t_last, tg.mode
    samples: list[tuple[float, float]] = []

    def landed() -> bool:
        samples.append((tg.t, tg.alt_m))
        return tg.landed_state == m.MAV_LANDED_STATE_ON_GROUND

    out["land_detected"] = await tg.until(landed, 40.0)
    t_on = tg.t
    # MPC_LAND_SPEED well above MPC_LAND_ALT3 (PX4 uses its EKF's height, off by up to
    # 0.5 m: between 1.3 and 2 m PX4 SIH already descended at 0.41-0.46 m/s)
    out["land_descent_mps"] = _rate(samples, 2.2, 3.2)
    out["land_crawl_mps"] = _rate(samples, 0.2, 0.6)  # MPC_LAND_CRWL below MPC_LAND_ALT3
    floor = min(a for _, a in samples)
    t_touch = next((t for t, a in samples if a <= floor + 0.03), math.nan)
    out["land_detect_after_touch_s"] = t_on - t_touch
    out["disarmed"] = await tg.until(lambda: not tg.armed, 10.0)
    out["disarm_after_land_s"] = tg.t - t_on
    await tg.sleep(1.0)
    out["mode_after_disarm"] = tg.mode


async def probe_rearm(tg: Target, out: dict[str, Any]) -> None:
    """Re-arm after land + disarm: in the reverted mode, then after HOLD; then disarm."""
    out["ack.arm_after_land"] = await tg.ack(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    out["ack.hold_after_land"] = await tg.set_mode(HOLD)
    out["ack.arm_after_hold"] = await tg.ack(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    out["ack.disarm_on_ground"] = await tg.ack(m.MAV_CMD_COMPONENT_ARM_DISARM, 0)


def _rate(samples: list[tuple[float, float]], lo_m: float, hi_m: float) -> float:
    """Mean descent rate (m/s) while the altitude was between ``lo_m`` and ``hi_m``."""
    band = [(t, a) for t, a in samples if lo_m <= a <= hi_m]
    if len(band) < 3 or band[-1][0] <= band[0][0]:
        return math.nan
    return (band[0][1] - band[-1][1]) / (band[-1][0] - band[0][0])


PROBES = (probe_static, probe_ground_acks, probe_takeoff, probe_offboard, probe_loss_land,
          probe_rearm)


async def measure(tg: Target) -> dict[str, Any]:
    """Fly every probe in order on ``tg`` (already open); a failed probe stops the run
    and is recorded as ``error`` (the tests on the values it did not measure fail)."""
    out: dict[str, Any] = {}
    task = asyncio.create_task(tg.streamer())
    try:
        for probe in PROBES:
            try:
                await probe(tg, out)
            except Exception as exc:  # noqa: BLE001 - recorded, reported by the tests
                out["error"] = f"{probe.__name__}: {exc!r}"
                break
    finally:
        task.cancel()
    return out
