"""Talking to a ROSflight board: dialect detection, parameters, commands, status text.

Shared by :class:`~aerolearn.links.rosflight_link.RosflightLink` and ``aerolearn rosflight
setup``. :class:`BoardEndpoint` is a UDP MAVLink endpoint that, until the firmware
generation is known, tries every dialect on each datagram (:func:`dialect.detect_version`)
and then parses with the one the board's ROSFLIGHT_STATUS passes. :class:`BoardClient`
answers the request/response parts of the protocol (PARAM_* by name, ROSFLIGHT_CMD with its
ACK) with bounded waits, and logs the firmware's STATUSTEXT and error-flag changes.
"""

from __future__ import annotations

import asyncio
import logging
import math
import re
import struct
from collections.abc import Callable
from typing import Any

from aerolearn.core.errors import LinkError
from aerolearn.links.mavlink_target import UdpMavlink, UdpUrl
from aerolearn.links.rosflight import dialect

log = logging.getLogger("aerolearn.rosflight")

ERROR_FLAGS = {0x01: "INVALID_MIXER", 0x02: "IMU_NOT_RESPONDING", 0x04: "RC_LOST",
               0x08: "UNHEALTHY_ESTIMATOR", 0x10: "TIME_GOING_BACKWARDS",
               0x20: "UNCALIBRATED_IMU", 0x40: "BUFFER_OVERRUN", 0x80: "INVALID_FAILSAFE"}
MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32 = 6, 9
INT_PARAM_TYPES = (1, 2, 3, 4, 5, 6)  # MAV_PARAM_TYPE_(U)INT8/16/32: carried bytewise
MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID = 18, 8
MODE_ROLL_PITCH_YAWRATE_THROTTLE = 2
#: 2.x OFFBOARD_CONTROL in ROLL_PITCH_YAWRATE_THROTTLE: u[2] throttle, u[3..5] roll, pitch,
#: yaw rate; every other channel (u[0], u[1], u[6..9]) carries its ignore bit
IGNORE_UNUSED_V2 = 0x001 | 0x002 | 0x040 | 0x080 | 0x100 | 0x200


def error_names(code: int) -> str:
    """``error_code`` bits as names ("none" for 0)."""
    names = [n for bit, n in ERROR_FLAGS.items() if code & bit]
    rest = code & ~sum(ERROR_FLAGS)
    if rest:
        names.append(f"0x{rest:x}")
    return "|".join(names) or "none"


class BoardEndpoint(UdpMavlink):
    """A UDP MAVLink endpoint that settles on the board's dialect ("auto") or checks it."""

    def __init__(self, version: str, url: UdpUrl, on_message: Callable[[Any], None], *,
                 system_id: int, component_id: int, peer: tuple[str, int]) -> None:
        self.wanted = version  # "auto", "1" or "2"
        self.ids = (system_id, component_id)
        self.version: str | None = None  # the dialect the board's status passes
        self.d = dialect.load_dialect("2" if version == "auto" else version)
        super().__init__(self.d.MAVLink(None, system_id, component_id), url, on_message,
                         peer=peer)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.version is None:
            found = dialect.detect_version(data)
            if found is not None:
                self.version = found
                if self.wanted == "auto" and found != self._current():
                    self.d = dialect.load_dialect(found)
                    self.mav = self.d.MAVLink(None, *self.ids)
                    self.mav.robust_parsing = True
                    self.mav.file = self
        super().datagram_received(data, addr)

    def _current(self) -> str:
        return "2" if self.wanted == "auto" else self.wanted


class BoardClient:
    """Parameters and commands on a :class:`BoardEndpoint` (feed it every board message)."""

    def __init__(self, endpoint: BoardEndpoint, board_system_id: int) -> None:
        self.ep, self.board_system_id = endpoint, board_system_id
        self.params: dict[str, float] = {}
        self.param_types: dict[str, int] = {}
        self.version_text: str | None = None
        self.status: Any = None
        self.texts: list[tuple[int, str]] = []
        self._acks: dict[int, int] = {}
        self._errors: int | None = None

    def on_message(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "PARAM_VALUE":
            name = _param_name(msg.param_id)
            value = decode_param(msg.param_value, msg.param_type)
            self.params[name], self.param_types[name] = value, msg.param_type
        elif kind == "ROSFLIGHT_CMD_ACK":
            self._acks[msg.command] = msg.success
        elif kind == "ROSFLIGHT_VERSION":
            self.version_text = _param_name(msg.version)
        elif kind == "STATUSTEXT":
            text = _param_name(msg.text)
            if self.texts[-1:] != [(msg.severity, text)]:  # a refusal repeats at 50 Hz
                level = logging.WARNING if msg.severity <= 4 else logging.INFO
                log.log(level, "board: %s", text)
            self.texts.append((msg.severity, text))
            del self.texts[:-200]
        elif kind == "ROSFLIGHT_STATUS":
            self.status = msg
            if msg.error_code != self._errors:
                self._errors = msg.error_code
                level = logging.WARNING if msg.error_code else logging.INFO
                log.log(level, "board error flags: %s", error_names(msg.error_code))

    def heartbeat(self) -> None:
        """The companion's HEARTBEAT (the firmware withholds STATUSTEXT until it hears one)."""
        self.ep.send(self.ep.d.MAVLink_heartbeat_message(
            MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))

    async def get_param(self, name: str, timeout_s: float = 1.0) -> float:
        """The board's value of ``name`` (re-asked every 0.2 s until ``timeout_s``)."""
        self.params.pop(name, None)

        def ask() -> None:
            self.ep.send(self.ep.d.MAVLink_param_request_read_message(
                self.board_system_id, dialect.FIRMWARE_COMPONENT_ID, name.encode(), -1))

        await self._ask(ask, lambda: name in self.params, timeout_s, f"parameter {name}")
        return self.params[name]

    async def set_param(self, name: str, value: float, timeout_s: float = 1.0) -> float:
        """Set ``name`` (type as the board reported it) and return the value it echoes."""
        if name not in self.param_types:
            await self.get_param(name, timeout_s)
        ptype = self.param_types[name]
        self.params.pop(name, None)

        def ask() -> None:
            self.ep.send(self.ep.d.MAVLink_param_set_message(
                self.board_system_id, dialect.FIRMWARE_COMPONENT_ID, name.encode(),
                encode_param(value, ptype), ptype))

        await self._ask(ask, lambda: name in self.params and
                        math.isclose(self.params[name], value, abs_tol=1e-6), timeout_s,
                        f"parameter {name} = {value} echoed")
        return self.params[name]

    async def command(self, command: int, timeout_s: float = 2.0) -> bool:
        """Send ROSFLIGHT_CMD ``command`` and wait for its ACK; True on SUCCESS."""
        self._acks.pop(command, None)

        def ask() -> None:
            self.ep.send(self.ep.d.MAVLink_rosflight_cmd_message(command))

        await self._ask(ask, lambda: command in self._acks, timeout_s,
                        f"ROSFLIGHT_CMD {command} acknowledged", every_s=timeout_s)
        return self._acks[command] == 1

    async def _ask(self, ask: Callable[[], None], done: Callable[[], bool], timeout_s: float,
                   what: str, every_s: float = 0.2) -> None:
        loop = asyncio.get_running_loop()
        t_end, t_ask = loop.time() + timeout_s, -math.inf
        while not done():
            now = loop.time()
            if now >= t_end:
                raise LinkError("rosflight", f"no answer: {what} within {timeout_s} s")
            if now - t_ask >= every_s:
                ask()
                t_ask = now
            await asyncio.sleep(0.01)


def version_major(text: str | None) -> str | None:
    """The firmware generation a ROSFLIGHT_VERSION text names ("v2.0.1" → "2"), if any (a
    build from git may say only "latest-0-ge8cf6a0f": then None, and the status decides)."""
    m = re.match(r"\s*v?(\d+)\.\d+", text or "")
    return m.group(1) if m and m.group(1) in dialect.VERSIONS else None


def offboard_control(d: Any, version: str, roll_rad: float, pitch_rad: float,
                     yaw_rate_rad_s: float, throttle: float) -> Any:
    """OFFBOARD_CONTROL in ROLL_PITCH_YAWRATE_THROTTLE for dialect module ``d`` of
    ``version`` (1.x: x, y, z, F; 2.x: ``u[10]`` with the unused channels ignored);
    ``throttle`` as the firmware takes it (before its RC_MAX_THR scaling)."""
    mode = MODE_ROLL_PITCH_YAWRATE_THROTTLE
    if version == "1":
        return d.MAVLink_offboard_control_message(mode, 0, roll_rad, pitch_rad,
                                                  yaw_rate_rad_s, throttle)
    u = [0.0, 0.0, throttle, roll_rad, pitch_rad, yaw_rate_rad_s, 0.0, 0.0, 0.0, 0.0]
    return d.MAVLink_offboard_control_message(mode, IGNORE_UNUSED_V2, u)


def decode_param(wire: float, ptype: int) -> float:
    """A PARAM_VALUE's value: integer types travel as the int32's bytes in the float field
    (MAVLink's bytewise parameter encoding, which ROSflight uses)."""
    if ptype in INT_PARAM_TYPES:
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return float(wire)


def encode_param(value: float, ptype: int) -> float:
    """The float field carrying ``value`` of type ``ptype`` (inverse of :func:`decode_param`)."""
    if ptype in INT_PARAM_TYPES:
        return float(struct.unpack("<f", struct.pack("<i", round(value)))[0])
    return float(value)


def _param_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]
