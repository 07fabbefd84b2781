"""SITL ROSflight board (MAVLink 1, ROSflight 1.x or 2.x dialect) plus a mocap feed, over UDP.

``dialect`` picks the firmware generation it speaks: "1" (OFFBOARD_CONTROL x, y, z, F) or
"2" (``u[10]`` with ignore bits; ROSFLIGHT_STATUS.rc_override uint16), as rf_sil does. Either
way it answers PARAM_REQUEST_READ / PARAM_SET for a few parameters and multiplies every
offboard throttle by RC_MAX_THR (1.0 in the 1.x board, the firmware's 0.7 in the 2.x one),
clips its range to ``range_min_m``..``range_max_m`` (rf_sil's sonar: 0.25-8 m) and, like the
firmware, sends STATUSTEXT only after it has heard a companion HEARTBEAT.

The board, like the firmware SIL: bound to 127.0.0.1:14525, sending to 127.0.0.1:14520;
system id 1, component 250, HEARTBEAT with autopilot 0. It streams ATTITUDE_QUATERNION and
SMALL_IMU (100 Hz), SMALL_BARO (50 Hz), SMALL_RANGE (downward range = the SITL's altitude
sensor, 20 Hz) and ROSFLIGHT_STATUS (10 Hz), all rates in vehicle time (``speed_factor``
× wall time, as in :mod:`sitl.endpoints.mavlink_vehicle`).

OFFBOARD_CONTROL is flown only in the firmware's offboard modes — ROLL_PITCH_YAWRATE_
THROTTLE (the simulator's attitude mode), ROLLRATE_PITCHRATE_YAWRATE_THROTTLE (rates
integrated into an attitude setpoint) and PASS_THROUGH (accepted, but the SITL has no
mixer-level input: counted in ``counters.passthrough`` and flown as RC) — and only while
fresh: a command older than OFFBOARD_TIMEOUT (100 ms) hands control to RC. Other modes,
other senders (system id ≠ ``companion_sysid``), non-finite or absurd channels
(``CHANNEL_LIMITS``), out-of-range PARAM_SETs (``PARAM_LIMITS``) and malformed datagrams
are ignored and counted (``counters``, :meth:`drop_summary`). Ignored channels (``ignore``
bits) take the RC value.

RC is a simulated safety pilot: the vehicle starts armed and hovering at the start pose
(ROSflight arms only from the transmitter), and whenever RC has control the pilot brings
it to a hover and holds it there — modelled by the SITL's velocity-hold inner loop (zero
body velocity and yaw rate). After a touchdown the pilot disarms after
``disarm_after_land_s``.

The mocap feed (MAVLink 2, common dialect, its own system id, ``mocap_url``) sends the
vehicle's LOCAL_POSITION_NED (the SITL's mocap sample) and the pad's position as
LANDING_TARGET in MAV_FRAME_LOCAL_NED — what a motion-capture system tracking both gives
the companion; ROSflight itself has no position estimate.
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass
from typing import Any

from aerolearn.core.config import check_range
from aerolearn.core.errors import ConfigError
from aerolearn.core.types import StartPose, VelocityCommand
from aerolearn.links.mavlink_target import (
    MAV_FRAME_LOCAL_NED,
    UdpMavlink,
    UdpUrl,
    euler_from_quat,
    parse_udp_url,
)
from aerolearn.links.rosflight.board import decode_param, encode_param
from aerolearn.links.rosflight.dialect import FIRMWARE_COMPONENT_ID, load_dialect
from sitl.endpoints.px4_emulation import VehicleEvent

MODE_PASS_THROUGH, MODE_RATE, MODE_ANGLE = 0, 1, 2
#: per mode, the largest |x|, |y| and |z| an OFFBOARD_CONTROL may carry (F must be in 0..1):
#: finite but absurd channels (1e30 rad) are refused like NaN, not flown
CHANNEL_LIMITS = {MODE_PASS_THROUGH: (1.0, 1.0), MODE_RATE: (20.0, 20.0),
                  MODE_ANGLE: (math.pi / 2, 20.0)}
#: the values a PARAM_SET may give the board's parameters (others are refused, counted)
PARAM_LIMITS = {"RC_MAX_THR": (0.0, 1.0), "OFFBOARD_TIMEOUT": (1.0, 10000.0),
                "PRIMARY_MIXER": (0.0, 20.0), "FAILSAFE_THR": (0.0, 1.0)}
DEFAULT_START = StartPose(north_m=0.0, east_m=-2.0, altitude_m=1.5, yaw_rad=0.0)


def parse_host_port(text: str, key: str, allow_remote: bool) -> UdpUrl:
    """``HOST:PORT`` as a udpin URL (ConfigError names ``key``)."""
    return parse_udp_url(f"udpin:{text}", key=key, allow_remote=allow_remote)


@dataclass(frozen=True)
class RosflightVehicleConfig:
    """The SITL ROSflight board and mocap feed."""

    board_bind: str = "127.0.0.1:14525"
    companion_addr: str = "127.0.0.1:14520"
    mocap_url: str = "udpout:127.0.0.1:14530"  # "" = no mocap feed
    allow_remote: bool = False
    system_id: int = 1
    companion_sysid: int = 1  # OFFBOARD_CONTROL accepted only from this system (0 = any)
    mocap_system_id: int = 42
    speed_factor: float = 1.0
    physics_dt_s: float = 0.005
    offboard_timeout_s: float = 0.1  # OFFBOARD_TIMEOUT
    fast_rate_hz: float = 100.0  # ATTITUDE_QUATERNION, SMALL_IMU
    baro_rate_hz: float = 50.0
    range_rate_hz: float = 20.0
    status_rate_hz: float = 10.0
    mocap_rate_hz: float = 50.0
    range_min_m: float = 0.05
    range_max_m: float = 8.0
    disarm_after_land_s: float = 2.0
    dialect: str = "1"
    version: str = ""  # ROSFLIGHT_VERSION text ("" = "v1.3.1-sitl" / "v2.0.1-sitl" by dialect)

    @property
    def params(self) -> dict[str, float]:
        """The board's parameters (name → value) at boot."""
        return {"RC_MAX_THR": 0.7 if self.dialect == "2" else 1.0, "OFFBOARD_TIMEOUT":
                round(self.offboard_timeout_s * 1000), "PRIMARY_MIXER": 2, "FAILSAFE_THR": 0.3}

    def __post_init__(self) -> None:
        parse_host_port(self.board_bind, "board_bind", self.allow_remote)
        parse_host_port(self.companion_addr, "companion_addr", self.allow_remote)
        if self.mocap_url:
            parse_udp_url(self.mocap_url, key="mocap_url", allow_remote=self.allow_remote)
        check_range("system_id", self.system_id, 1, 254)
        check_range("companion_sysid", self.companion_sysid, 0, 255)
        check_range("mocap_system_id", self.mocap_system_id, 1, 254)
        if self.mocap_system_id == self.system_id:
            raise ConfigError("mocap_system_id", "must differ from system_id")
        check_range("speed_factor", self.speed_factor, 0.05, 50.0)
        check_range("physics_dt_s", self.physics_dt_s, 0.001, 0.02)
        check_range("offboard_timeout_s", self.offboard_timeout_s, 0.01, 5.0)
        for key in ("fast_rate_hz", "baro_rate_hz", "range_rate_hz", "status_rate_hz",
                    "mocap_rate_hz"):
            check_range(key, getattr(self, key), 1.0, 500.0)
        check_range("range_min_m", self.range_min_m, 0.0, self.range_max_m)
        check_range("disarm_after_land_s", self.disarm_after_land_s, 0.0, 60.0)
        if self.dialect not in ("1", "2"):
            raise ConfigError("dialect", "must be \"1\" or \"2\"", value=self.dialect)


@dataclass(slots=True)
class BoardCounters:
    """Traffic the board ignored or could not fly."""

    offboard: int = 0  # OFFBOARD_CONTROL accepted
    rejected_mode: int = 0  # modes 3..5 and unknown
    passthrough: int = 0
    bad_values: int = 0  # non-finite or out-of-range channels
    denied: int = 0  # PARAM_SET of an unknown name or out-of-range value, unknown commands
    foreign: int = 0
    commands: int = 0
    overruns: int = 0


class RosflightVehicle:
    """The SITL ROSflight board around a simulator; ``run()`` until cancelled."""

    def __init__(self, cfg: RosflightVehicleConfig, sim: Any, *, seed: int = 0,
                 start: StartPose = DEFAULT_START,
                 pad: Any = None) -> None:
        from pymavlink.dialects.v20 import common as mavlink2

        self.cfg, self.sim = cfg, sim
        self.d = load_dialect(cfg.dialect)
        self.params = dict(cfg.params)
        self.heard_companion = False
        self.m2 = mavlink2
        self.counters = BoardCounters()
        self.events: list[VehicleEvent] = []
        self.t_s = 0.0
        self.armed, self.flying, self.rc_control = True, True, True
        self.outcome: Any = None
        self._cmd: tuple[float, int, int, tuple[float, float, float, float]] | None = None
        self._rate_att: tuple[float, float] | None = None  # integrated roll/pitch (rate mode)
        self._t_landed = 0.0
        sim.reset(seed=seed, start=start, pad=pad)
        board = parse_host_port(cfg.board_bind, "board_bind", cfg.allow_remote)
        peer = parse_host_port(cfg.companion_addr, "companion_addr", cfg.allow_remote).addr
        self.board = UdpMavlink(self.d.MAVLink(None, cfg.system_id, FIRMWARE_COMPONENT_ID),
                                board, self._on_message, peer=peer)
        self.mocap: UdpMavlink | None = None
        if cfg.mocap_url:
            url = parse_udp_url(cfg.mocap_url, key="mocap_url", allow_remote=cfg.allow_remote)
            self.mocap = UdpMavlink(mavlink2.MAVLink(None, cfg.mocap_system_id, 1), url,
                                    lambda msg: None)
        c = cfg
        self._streams = {"heartbeat": 1.0, "attitude": 1 / c.fast_rate_hz,
                         "imu": 1 / c.fast_rate_hz, "baro": 1 / c.baro_rate_hz,
                         "range": 1 / c.range_rate_hz, "status": 1 / c.status_rate_hz,
                         "mocap": 1 / c.mocap_rate_hz}
        self._due = dict.fromkeys(self._streams, 0.0)

    # -- loop ---------------------------------------------------------------------------
    async def run(self) -> None:
        await self.board.open()
        if self.mocap is not None:
            await self.mocap.open()
        try:
            loop = asyncio.get_running_loop()
            dt = self.cfg.physics_dt_s
            t_wall = loop.time()
            while True:
                self.step(dt)
                t_wall += dt / self.cfg.speed_factor
                delay = t_wall - loop.time()
                if delay < 0:
                    self.counters.overruns += 1
                    if delay < -0.5:
                        t_wall = loop.time()
                await asyncio.sleep(max(0.0, delay))
        finally:
            self.board.close()
            if self.mocap is not None:
                self.mocap.close()

    def step(self, dt_s: float) -> None:
        self.t_s += dt_s
        if self.flying:
            self._fly(dt_s)
        else:  # after the touchdown: sensors run on, a moving pad carries the vehicle
            self.sim.step(dt_s)
            if self.armed and self.t_s - self._t_landed >= self.cfg.disarm_after_land_s:
                self.armed = False
                self._event("disarmed", "safety pilot")
        for name, interval in self._streams.items():
            if self.t_s + 1e-9 >= self._due[name]:
                getattr(self, f"_send_{name}")()
                self._due[name] = max(self._due[name] + interval, self.t_s)

    def _fly(self, dt_s: float) -> None:
        cmd = self._cmd
        timeout_s = self.params["OFFBOARD_TIMEOUT"] * 1e-3  # the parameter (ms), as set
        fresh = cmd is not None and self.t_s - cmd[0] <= timeout_s
        use = fresh and cmd is not None and cmd[1] in (MODE_RATE, MODE_ANGLE)
        if use != (not self.rc_control):
            self._event("control", "offboard" if use else "rc")
            self.rc_control = not use
            self._rate_att = None
        if use and cmd is not None:
            self._apply(cmd[1], cmd[2], cmd[3], dt_s)
        else:
            self.sim.set_velocity_setpoint(VelocityCommand())  # safety pilot: hover, hold
        self.sim.step(dt_s)
        if self.sim.done:
            self.flying, self._t_landed, self.outcome = False, self.t_s, self.sim.outcome
            out = self.outcome
            self._event("touchdown", "" if out is None else f"{out.reason} r={out.r_m:.3f}")

    def _apply(self, mode: int, ignore: int, ch: tuple[float, float, float, float],
               dt_s: float) -> None:
        truth = self.sim.truth()
        roll, pitch, _ = euler_from_quat(truth.quat_wxyz)
        rc = (0.0, 0.0, 0.0, self.sim.hover_throttle)  # the pilot's sticks at hover
        x, y, z, f = (rc[i] if ignore & (1 << i) else ch[i] for i in range(4))
        if mode == MODE_RATE:
            r0, p0 = self._rate_att or (roll, pitch)
            x, y = r0 + x * dt_s, p0 + y * dt_s
            self._rate_att = (x, y)
        self.sim.set_attitude_setpoint(x, y, z, f)

    # -- receiving ----------------------------------------------------------------------
    def _on_message(self, msg: Any) -> None:
        sysid = msg.get_srcSystem()
        own = (sysid, msg.get_srcComponent()) == (self.cfg.system_id, FIRMWARE_COMPONENT_ID)
        if own or (self.cfg.companion_sysid and sysid != self.cfg.companion_sysid):
            self.counters.foreign += 1
            return
        kind = msg.get_type()
        if kind == "OFFBOARD_CONTROL":
            self._on_offboard(msg)
        elif kind == "ROSFLIGHT_CMD":
            self.counters.commands += 1
            version = msg.command == self.d.ROSFLIGHT_CMD_SEND_VERSION
            ok = 1 if msg.command <= self.d.ROSFLIGHT_CMD_WRITE_PARAMS or version else 0
            self.counters.denied += 1 - ok
            self.board.send(self.d.MAVLink_rosflight_cmd_ack_message(msg.command, ok))
            if version:
                text = self.cfg.version or ("v2.0.1-sitl" if self.cfg.dialect == "2"
                                            else "v1.3.1-sitl")
                self.board.send(self.d.MAVLink_rosflight_version_message(text.encode()))
        elif kind in ("PARAM_REQUEST_READ", "PARAM_SET"):
            self._on_param(msg)
        elif kind == "HEARTBEAT" and not self.heard_companion:
            self.heard_companion = True
            self.board.send(self.d.MAVLink_statustext_message(6, b"companion heard"))
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            self.board.send(self.d.MAVLink_timesync_message(int(self.t_s * 1e9), msg.ts1))

    def _on_param(self, msg: Any) -> None:
        name = msg.param_id.split("\x00", 1)[0] if isinstance(msg.param_id, str) else ""
        is_set = msg.get_type() == "PARAM_SET"
        if name not in self.params:
            self.counters.denied += is_set
            return
        ptype = 9 if isinstance(self.cfg.params[name], float) else 6  # REAL32 | INT32
        if is_set:
            value = decode_param(msg.param_value, ptype)
            lo, hi = PARAM_LIMITS[name]
            if lo <= value <= hi:  # False for NaN too
                self.params[name] = value
            else:
                self.counters.denied += 1
        names = sorted(self.params)
        self.board.send(self.d.MAVLink_param_value_message(
            name.encode(), encode_param(self.params[name], ptype), ptype, len(names),
            names.index(name)))

    def _on_offboard(self, msg: Any) -> None:
        if self.cfg.dialect == "2":  # u[3..5] roll, pitch, yaw rate, u[2] throttle
            ch = (msg.u[3], msg.u[4], msg.u[5], msg.u[2])
            ignore = sum(1 << i for i, bit in enumerate((3, 4, 5, 2)) if msg.ignore >> bit & 1)
        else:
            ch, ignore = (msg.x, msg.y, msg.z, msg.F), msg.ignore
        if msg.mode not in (MODE_PASS_THROUGH, MODE_RATE, MODE_ANGLE):
            self.counters.rejected_mode += 1
            return
        xy, z = CHANNEL_LIMITS[msg.mode]
        if not (all(math.isfinite(v) for v in ch) and abs(ch[0]) <= xy and abs(ch[1]) <= xy
                and abs(ch[2]) <= z and 0.0 <= ch[3] <= 1.0):
            self.counters.bad_values += 1
            return
        if msg.mode == MODE_PASS_THROUGH:
            self.counters.passthrough += 1
        self.counters.offboard += 1
        ch = (ch[0], ch[1], ch[2], ch[3] * self.params["RC_MAX_THR"])
        self._cmd = (self.t_s, msg.mode, ignore, ch)

    def drop_summary(self) -> str:
        """One line of what the board ignored or refused, board and wire level ("" if none)."""
        c, w = self.counters, self.board.counters
        parts = {"foreign": c.foreign, "rejected_mode": c.rejected_mode,
                 "bad_values": c.bad_values, "denied": c.denied, "malformed": w.malformed,
                 "unknown": w.unknown, "kernel_drops": self.board.kernel_drops() or 0}
        return " ".join(f"{k}={v}" for k, v in parts.items() if v)

    def _event(self, kind: str, detail: str = "") -> None:
        self.events.append(VehicleEvent(self.t_s, kind, detail))

    # -- telemetry ----------------------------------------------------------------------
    def _send_heartbeat(self) -> None:
        # MAV_TYPE_QUADROTOR, autopilot 0, MAV_MODE_FLAG_SAFETY_ARMED, MAV_STATE ACTIVE/STANDBY
        self.board.send(self.d.MAVLink_heartbeat_message(2, 0, 128 if self.armed else 0, 0,
                                                         4 if self.armed else 3, 3))

    def _send_attitude(self) -> None:
        t = self.sim.truth()
        w, x, y, z = t.quat_wxyz
        p, q, r = self.sim.imu().gyro_frd_rad_s
        self.board.send(self.d.MAVLink_attitude_quaternion_message(
            int(self.t_s * 1000) & 0xFFFFFFFF, w, x, y, z, p, q, r))

    def _send_imu(self) -> None:
        imu = self.sim.imu()
        (ax, ay, az), (gx, gy, gz) = imu.accel_frd_mps2, imu.gyro_frd_rad_s
        self.board.send(self.d.MAVLink_small_imu_message(int(self.t_s * 1e6), ax, ay, az,
                                                         gx, gy, gz, 308.0))

    def _send_baro(self) -> None:
        h = -self.sim.vehicle_state().pos_ned_m[2]
        pressure = 101325.0 * (1.0 - 2.25577e-5 * h) ** 5.25588
        self.board.send(self.d.MAVLink_small_baro_message(h, pressure, 298.15))

    def _send_range(self) -> None:
        c = self.cfg
        rng = self.sim.vehicle_state().altitude_m  # as measured: the receiver checks the limits
        self.board.send(self.d.MAVLink_small_range_message(
            self.d.ROSFLIGHT_RANGE_LIDAR, rng, c.range_max_m, c.range_min_m))

    def _send_status(self) -> None:
        mode = self._cmd[1] if self._cmd is not None else MODE_ANGLE
        rc = (0x3F if self.cfg.dialect == "2" else 1) if self.rc_control else 0
        self.board.send(self.d.MAVLink_rosflight_status_message(
            int(self.armed), 0, rc, int(not self.rc_control), 0, mode, 0, 200))

    def _send_mocap(self) -> None:
        if self.mocap is None:
            return
        m2, est, truth = self.m2, self.sim.vehicle_state(), self.sim.truth()
        ms = int(self.t_s * 1000) & 0xFFFFFFFF
        self.mocap.send(m2.MAVLink_local_position_ned_message(ms, *est.pos_ned_m,
                                                              *est.vel_ned_mps))
        pn, pe, pd = truth.pad_pos_ned_m
        self.mocap.send(m2.MAVLink_landing_target_message(
            int(self.t_s * 1e6), 0, MAV_FRAME_LOCAL_NED, 0.0, 0.0, 0.0, 0.0, 0.0, pn, pe, pd,
            [1.0, 0.0, 0.0, 0.0], m2.LANDING_TARGET_TYPE_VISION_OTHER, 1))
