"""A PX4-like MAVLink 2 vehicle around the SITL simulator, paced against the wall clock.

What MAVSDK, MAVProxy and QGroundControl need from a PX4 autopilot (docs/design.md §5), on two
UDP connections (the companion's and a ground station's, both loopback by default):
HEARTBEAT with PX4 custom modes, ATTITUDE(_QUATERNION), LOCAL_POSITION_NED,
GLOBAL_POSITION_INT, HIGHRES_IMU, DISTANCE_SENSOR (downward range = altitude above the
surface below), LANDING_TARGET (the pad, from the sim's camera model, in MAV_FRAME_BODY_FRD),
SYS_STATUS (all sensor bits incl. PREARM_CHECK), EXTENDED_SYS_STATE, HOME_POSITION,
GPS_RAW_INT; COMMAND_ACK for every COMMAND_LONG/INT (UNSUPPORTED when unknown); a small
parameter table; SET_POSITION_TARGET_LOCAL_NED velocity (body frame 8 or local 1) and
position (local 1) setpoints; frame 12 is rejected, as PX4 does.

Timing is *vehicle time*: simulated time, which runs at ``speed_factor`` × the wall clock,
like PX4 SITL with ``PX4_SIM_SPEED_FACTOR``. Every rate and timeout below (telemetry
rates, COM_OF_LOSS_T, auto-disarm) is in vehicle time.

Offboard failsafe (PX4's, measured on PX4 SIH): the last setpoint is flown until it is
older than COM_OF_LOSS_T; then the vehicle leaves OFFBOARD for COM_OBL_RC_ACT's mode
(3 RTL, 4 LAND, 5 HOLD; 0-2 need manual control, so PX4 falls back to NAV_RCL_ACT: by
default 2 = RTL: climb to RTL_RETURN_ALT, fly home, land). From a failsafe HOLD it lands
after SIM_OBL_LAND_T (a SITL parameter; 0 = hold forever). After a landing and disarm the
failsafe ends and the vehicle returns to the mode last asked for, so ARM is refused in
OFFBOARD without setpoints, as on PX4. Landing is detected like PX4's land detector: on
the floor with a commanded descent (LAND, RTL, or offboard down >= 1.1 x LNDMC_Z_VEL_MAX)
for ``land_detect_s``.

Start: ``start_mode = "air"`` puts the vehicle armed and holding at the start pose (a pilot
already took off: links attach). ``"ground"`` leaves it disarmed on the floor below the
start; TAKEOFF re-starts the simulator there at ``takeoff_reset_alt_m`` (the simulator has
no lift-off from the floor) and climbs to MIS_TAKEOFF_ALT. After a touchdown the vehicle
disarms after COM_DISARM_LAND and a new take-off starts the next episode (seed + 1).

Ignored and counted (``counters``): malformed datagrams, unknown ids, messages carrying our
own system *and* component id, from system ids outside ``allowed_sysids``, or addressed to
another system (a companion computer legitimately shares the vehicle's system id),
setpoints with an unsupported frame/type_mask or non-finite values, refused commands and
PARAM_SETs (unknown name, value out of range). Disarming in the air is refused
(TEMPORARILY_REJECTED, as PX4) even with the force code.
"""

from __future__ import annotations

import asyncio
import functools
import math
from dataclasses import dataclass, field
from typing import Any

from aerolearn.core.config import check_range
from aerolearn.core.types import StartPose
from aerolearn.links.mavlink_target import UdpMavlink, parse_udp_url
from sitl.endpoints.px4_emulation import FlightLogic, LogicConfig, VehicleEvent
from sitl.endpoints.px4_inputs import Snapshot, ground_snapshot, snapshot_from_sim
from sitl.endpoints.px4_telemetry import TelemetryEncoder

__all__ = ["MavlinkVehicle", "MavlinkVehicleConfig", "VehicleEvent"]

DEFAULT_START = StartPose(north_m=0.0, east_m=-2.0, altitude_m=1.5, yaw_rad=0.0)


@dataclass(frozen=True)
class MavlinkVehicleConfig:
    """The SITL MAVLink vehicle: connections, pacing and PX4 behaviour parameters."""

    mavlink_url: str = "udpout:127.0.0.1:14540"  # companion (MAVSDK) connection
    gcs_url: str = "udpout:127.0.0.1:14550"  # ground-station connection; "" = none
    allow_remote: bool = False
    system_id: int = 1
    component_id: int = 1
    allowed_sysids: tuple[int, ...] = ()  # empty = any sender (but our own sys+comp id)
    speed_factor: float = 1.0  # vehicle time / wall time
    physics_dt_s: float = 0.01  # simulator step per loop iteration (vehicle time)
    rate_scale: float = 1.0  # x PX4's onboard-port stream rates (PX4_STREAMS_HZ)
    landing_target_rate_hz: float = 30.0  # 0 = do not send LANDING_TARGET
    logic: LogicConfig = field(default_factory=LogicConfig)

    def __post_init__(self) -> None:
        parse_udp_url(self.mavlink_url, key="mavlink_url", allow_remote=self.allow_remote)
        if self.gcs_url:
            parse_udp_url(self.gcs_url, key="gcs_url", allow_remote=self.allow_remote)
        check_range("system_id", self.system_id, 1, 254)
        check_range("component_id", self.component_id, 1, 254)
        for i, s in enumerate(self.allowed_sysids):
            check_range(f"allowed_sysids[{i}]", s, 1, 255)
        check_range("speed_factor", self.speed_factor, 0.05, 50.0)
        check_range("physics_dt_s", self.physics_dt_s, 0.001, 0.05)
        check_range("rate_scale", self.rate_scale, 0.05, 1.0)
        check_range("landing_target_rate_hz", self.landing_target_rate_hz, 0.0, 100.0)


@dataclass(slots=True)
class VehicleCounters:
    """Traffic the vehicle ignored, by reason (wire-level counts are per endpoint)."""

    foreign: int = 0  # from our own id, outside allowed_sysids, or addressed elsewhere
    unsupported_setpoints: int = 0
    bad_setpoints: int = 0  # non-finite or out-of-range values
    commands: int = 0
    unsupported_commands: int = 0
    overruns: int = 0  # loop iterations that finished after their wall-clock deadline
    denied_commands: int = 0  # refused commands (out-of-range parameters, wrong state)
    denied_params: int = 0  # PARAM_SET of an unknown name or a value out of range


#: PX4 SIH's stream rates on the onboard port (measured, tests/conformance), for the
#: messages this vehicle produces; PX4's others (ODOMETRY, VFR_HUD, ...) are not sent.
PX4_STREAMS_HZ = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 5.0, "EXTENDED_SYS_STATE": 5.0, "HOME_POSITION": 0.5,
    "GPS_RAW_INT": 8.0, "ATTITUDE": 100.0, "ATTITUDE_QUATERNION": 50.0,
    "LOCAL_POSITION_NED": 30.0, "HIGHRES_IMU": 50.0, "GLOBAL_POSITION_INT": 50.0,
    "DISTANCE_SENSOR": 10.0,
}
MAX_INTERVAL_US = 60e6  # a stream slower than once a minute is a unit error
COUNTER_REPORT_S = 5.0  # vehicle time between drop-count STATUSTEXTs (sent only on change)

_TARGETED = ("COMMAND_LONG", "COMMAND_INT", "SET_POSITION_TARGET_LOCAL_NED", "PARAM_SET",
             "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST", "SET_MODE")


class MavlinkVehicle:
    """Simulator + PX4 emulation + two MAVLink endpoints; ``run()`` until cancelled."""

    def __init__(
        self,
        cfg: MavlinkVehicleConfig,
        sim: Any,
        *,
        seed: int = 0,
        start: StartPose = DEFAULT_START,
        pad: Any = None,
    ) -> None:
        from pymavlink.dialects.v20 import common as mavlink2

        self.cfg = cfg
        self.sim = sim
        self.counters = VehicleCounters()
        self.logic = FlightLogic(cfg.logic, sim, seed=seed, start=start, pad=pad)
        self.t_s = 0.0  # vehicle time
        self._mav2 = mavlink2
        self._enc = TelemetryEncoder(mavlink2, cfg.logic)
        self.endpoints: list[UdpMavlink] = []
        for key, url in (("mavlink_url", cfg.mavlink_url), ("gcs_url", cfg.gcs_url)):
            if url:
                mav = mavlink2.MAVLink(None, cfg.system_id, cfg.component_id)
                ep = UdpMavlink(mav, parse_udp_url(url, key=key, allow_remote=cfg.allow_remote),
                                _ignore)
                ep.on_message = functools.partial(self._on_message, ep=ep)
                self.endpoints.append(ep)
        self._streams = self._default_streams()
        self._next_due: dict[int, float] = {}
        self._snapshot: Snapshot | None = None
        self._reported = ""
        self._next_report_s = COUNTER_REPORT_S

    @property
    def events(self) -> tuple[VehicleEvent, ...]:
        return tuple(self.logic.events)

    # -- lifecycle ----------------------------------------------------------------------
    async def run(self) -> None:
        """Open the endpoints and fly, paced at ``speed_factor``, until cancelled."""
        for ep in self.endpoints:
            await ep.open()
        try:
            await self._loop()
        finally:
            for ep in self.endpoints:
                ep.close()

    async def _loop(self) -> None:
        loop = asyncio.get_running_loop()
        dt = self.cfg.physics_dt_s
        wall_dt = dt / self.cfg.speed_factor
        t_wall = loop.time()
        while True:
            self.step(dt)
            t_wall += wall_dt
            delay = t_wall - loop.time()
            if delay < 0:
                self.counters.overruns += 1
                if delay < -0.5:  # far behind (a stalled machine): stop trying to catch up
                    t_wall = loop.time()
            await asyncio.sleep(max(0.0, delay))

    def step(self, dt_s: float) -> None:
        """Advance the vehicle by ``dt_s`` of vehicle time and emit what is due."""
        self.t_s += dt_s
        self.logic.tick(self.t_s, dt_s)
        self._snapshot = None
        for msg_id, interval in self._streams.items():
            if interval <= 0:
                continue
            due = self._next_due.get(msg_id, 0.0)
            if self.t_s + 1e-9 >= due:
                self._emit(msg_id)
                self._next_due[msg_id] = max(due + interval, self.t_s)
        if self.t_s >= self._next_report_s:
            self._next_report_s = self.t_s + COUNTER_REPORT_S
            self._report_drops()

    def drop_summary(self) -> str:
        """One line of what was ignored or refused, vehicle and wire level, and what the
        kernel dropped unread (a flood) ("" if nothing)."""
        c = self.counters
        parts = {"foreign": c.foreign, "unsupported_sp": c.unsupported_setpoints,
                 "bad_sp": c.bad_setpoints, "unsupported_cmd": c.unsupported_commands,
                 "denied_cmd": c.denied_commands, "denied_param": c.denied_params}
        for key in ("malformed", "unknown", "send_errors"):
            parts[key] = sum(getattr(ep.counters, key) for ep in self.endpoints)
        parts["kernel_drops"] = sum(ep.kernel_drops() or 0 for ep in self.endpoints)
        return " ".join(f"{k}={v}" for k, v in parts.items() if v)

    def _report_drops(self) -> None:
        """A STATUSTEXT to every peer when the drop counts changed: visible in any GCS."""
        line = self.drop_summary()
        if line and line != self._reported:
            self._reported = line
            text = f"sitl drops: {line}"[:50].encode()
            msg = self._mav2.MAVLink_statustext_message(self._mav2.MAV_SEVERITY_NOTICE, text)
            for ep in self.endpoints:
                ep.send(msg)

    # -- telemetry ----------------------------------------------------------------------
    def _default_streams(self) -> dict[int, float]:
        """Intervals (vehicle time) of PX4's onboard-port streams this vehicle produces."""
        c, m = self.cfg, self._mav2
        out = {getattr(m, f"MAVLINK_MSG_ID_{name}"): 1.0 / (hz * c.rate_scale)
               for name, hz in PX4_STREAMS_HZ.items()}
        out[m.MAVLINK_MSG_ID_HEARTBEAT] = 1.0  # never slower: peers detect link loss by it
        lt = 1.0 / c.landing_target_rate_hz if c.landing_target_rate_hz > 0 else 0.0
        out[m.MAVLINK_MSG_ID_LANDING_TARGET] = lt
        return out

    def snapshot(self) -> Snapshot:
        if self._snapshot is None:
            lg = self.logic
            self._snapshot = (snapshot_from_sim(self.sim) if lg.sim_active
                              else ground_snapshot(lg.ground_ned_m, lg.ground_yaw_rad))
        return self._snapshot

    def _emit(self, msg_id: int, only: UdpMavlink | None = None) -> bool:
        msg = self._enc.encode(msg_id, self.t_s, self.snapshot(), self.logic)
        if msg is None:
            return False
        for ep in self.endpoints if only is None else (only,):
            ep.send(msg)
        return True

    # -- receiving ----------------------------------------------------------------------
    def _on_message(self, msg: Any, ep: UdpMavlink) -> None:
        if not self._accept(msg):
            self.counters.foreign += 1
            return
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._on_command(msg, ep)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            verdict = self.logic.on_setpoint(msg, self.t_s)
            if verdict == "unsupported":
                self.counters.unsupported_setpoints += 1
            elif verdict == "bad":
                self.counters.bad_setpoints += 1
        elif kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            replies, refused = self._enc.param_replies(msg, self.logic)
            self.counters.denied_params += refused
            for reply in replies:
                ep.send(reply)
        elif kind == "SET_MODE":  # legacy mode change (some ground stations)
            main, sub = (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF
            result = self.logic.on_command(176, (float(msg.base_mode), main, sub) +
                                           (math.nan,) * 4, self.t_s)
            self.counters.denied_commands += result != self._mav2.MAV_RESULT_ACCEPTED
        elif kind == "PING" and msg.target_system == 0:
            ep.send(self._mav2.MAVLink_ping_message(msg.time_usec, msg.seq,
                                                    msg.get_srcSystem(), msg.get_srcComponent()))
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            ep.send(self._mav2.MAVLink_timesync_message(int(self.t_s * 1e9), msg.ts1))

    def _accept(self, msg: Any) -> bool:
        src = msg.get_srcSystem()
        if (src, msg.get_srcComponent()) == (self.cfg.system_id, self.cfg.component_id):
            return False  # our own id: a loop or an impostor (a companion shares only the sysid)
        if self.cfg.allowed_sysids and src not in self.cfg.allowed_sysids:
            return False
        if msg.get_type() in _TARGETED:
            target = getattr(msg, "target_system", 0)
            return target in (0, self.cfg.system_id)
        return True

    def _on_command(self, msg: Any, ep: UdpMavlink) -> None:
        self.counters.commands += 1
        m = self._mav2
        if msg.get_type() == "COMMAND_LONG":
            params = (msg.param1, msg.param2, msg.param3, msg.param4,
                      msg.param5, msg.param6, msg.param7)
        else:
            params = (msg.param1, msg.param2, msg.param3, msg.param4,
                      float(msg.x), float(msg.y), msg.z)
        cmd = msg.command
        if cmd == m.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(params)
        elif cmd in (m.MAV_CMD_REQUEST_MESSAGE, m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            wanted = m.MAVLINK_MSG_ID_AUTOPILOT_VERSION if cmd != m.MAV_CMD_REQUEST_MESSAGE \
                else _as_int(params[0])
            result = m.MAV_RESULT_ACCEPTED if wanted is not None and \
                self._emit(wanted, only=ep) else m.MAV_RESULT_DENIED
        else:
            result = self.logic.on_command(cmd, params, self.t_s)
        if result == m.MAV_RESULT_UNSUPPORTED:
            self.counters.unsupported_commands += 1
        elif result != m.MAV_RESULT_ACCEPTED:
            self.counters.denied_commands += 1
        ack = m.MAVLink_command_ack_message(cmd, result, 0, 0, msg.get_srcSystem(),
                                            msg.get_srcComponent())
        # PX4 acknowledges an accepted mode change twice (commander, then the new mode)
        for _ in range(2 if cmd == m.MAV_CMD_DO_SET_MODE and result == 0 else 1):
            ep.send(ack)

    def _set_interval(self, params: tuple[float, ...]) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL; intervals over a minute, and a HEARTBEAT slower than
        1 Hz or stopped, are denied: peers detect link loss from the heartbeat."""
        m = self._mav2
        msg_id, interval_us = _as_int(params[0]), params[1]
        if msg_id is None or msg_id not in self._streams or not math.isfinite(interval_us):
            return int(m.MAV_RESULT_DENIED)
        if interval_us > MAX_INTERVAL_US or (msg_id == m.MAVLINK_MSG_ID_HEARTBEAT and not (
                0 <= interval_us <= 1e6)):
            return int(m.MAV_RESULT_DENIED)
        if interval_us < 0:
            self._streams[msg_id] = 0.0
        elif interval_us == 0:
            self._streams[msg_id] = self._default_streams()[msg_id]
        else:
            self._streams[msg_id] = max(interval_us * 1e-6, self.cfg.physics_dt_s)
        self._next_due[msg_id] = self.t_s
        return int(m.MAV_RESULT_ACCEPTED)


def _as_int(x: float) -> int | None:
    return int(x) if math.isfinite(x) else None


def _ignore(msg: Any) -> None:
    return None
