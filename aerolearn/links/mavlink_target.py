"""MAVLink-over-UDP plumbing for the pymavlink-based links, and the LANDING_TARGET source.

Three things live here because the ROSFlight link, the pad source and the SITL endpoints
all need them, and ``aerolearn`` must not import ``sitl``:

* :func:`parse_udp_url` / :class:`UdpMavlink` — one asyncio datagram socket carrying
  MAVLink through a pymavlink codec (``MAVLink`` object of any generated dialect). Each
  datagram is parsed on its own (the parser is reset first), so a torn or corrupt packet
  never spoils the next one; malformed datagrams and unknown message ids are counted.
  Endpoints refuse non-loopback addresses unless ``allow_remote`` is set (docs/design.md §7);
  what the kernel dropped before the endpoint read it (a flood) is :meth:`kernel_drops`.
* pure frame conversions from a LANDING_TARGET to the policy's heading frame:
  ``MAV_FRAME_BODY_FRD`` (a camera on the vehicle: de-rotated by roll and pitch) and
  ``MAV_FRAME_LOCAL_NED`` (an absolute pad position, as a mocap system or the towing
  robot reports it: differenced with the vehicle position and rotated by yaw).
* :class:`MavlinkTargetSource` — a ``TargetSource`` listening on its own UDP port for
  LANDING_TARGET (and the LOCAL_POSITION_NED a mocap system sends alongside it). The
  MAVSDK link does not need it: it reads LANDING_TARGET through MAVSDK's MavlinkDirect
  plugin and uses only the conversions.

Range checks: a finite but absurd target (seen: 1e30 m) is no measurement. Beyond
``max_range_m`` (:data:`MAX_TARGET_RANGE_M` unless configured) a conversion gives None and
the source counts it in ``rejected_range``; the daemon applies a tighter bound from its
envelope on top (:func:`envelope_range_m`), whatever link the target came through.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, NamedTuple

from aerolearn.core.clock import Clock
from aerolearn.core.config import check_choice, check_range
from aerolearn.core.errors import ConfigError, LinkError
from aerolearn.core.types import TargetState

MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_FRD = 12
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1")
MAX_TARGET_RANGE_M = 100.0  # farther than any pad a landing session can see
#: range checks on what arrives: a pad or a mocap position farther than this from the
#: vehicle / origin, or a mocap speed above this, is a unit error or an attack, not data
MAX_TARGET_M = 1000.0
MAX_MOCAP_SPEED_MPS = 100.0


def sane(values: tuple[float, ...] | list[float], limit: float) -> bool:
    """All finite and within ±``limit``."""
    return all(math.isfinite(v) and abs(v) <= limit for v in values)


@dataclass(frozen=True, slots=True)
class UdpUrl:
    """``udpin:HOST:PORT`` binds HOST:PORT and answers the last sender; ``udpout:HOST:PORT``
    sends to HOST:PORT from an ephemeral port (or ``local_port``) and takes replies."""

    mode: Literal["udpin", "udpout"]
    host: str
    port: int

    @property
    def addr(self) -> tuple[str, int]:
        return (self.host, self.port)


def parse_udp_url(url: str, *, key: str = "url", allow_remote: bool = False) -> UdpUrl:
    """Parse ``udpin:H:P`` / ``udpout:H:P`` (``://`` also accepted); ConfigError names ``key``."""
    text = url.replace("://", ":", 1)
    parts = text.split(":")
    if len(parts) != 3 or parts[0] not in ("udpin", "udpout"):
        raise ConfigError(key, f"got {url!r}; expected udpin:HOST:PORT or udpout:HOST:PORT")
    mode, host, port_s = parts
    try:
        port = int(port_s)
    except ValueError:
        raise ConfigError(key, f"port must be an integer, got {port_s!r}") from None
    if not 0 < port < 65536:
        raise ConfigError(key, f"port {port} outside 1..65535")
    if not allow_remote and host not in LOOPBACK_HOSTS:
        raise ConfigError(key, f"host {host!r} is not loopback; set allow_remote = true "
                          "(aerolearn sitl: --allow-remote) to use it")
    return UdpUrl(mode, "127.0.0.1" if host == "localhost" else host, port)  # type: ignore[arg-type]


@dataclass(slots=True)
class WireCounters:
    """What one endpoint has seen on the wire."""

    datagrams: int = 0
    messages: int = 0
    malformed: int = 0  # bad prefix, CRC, length, truncated datagram
    unknown: int = 0  # well-formed but not in the dialect
    sent: int = 0
    send_errors: int = 0


class UdpMavlink(asyncio.DatagramProtocol):
    """A MAVLink endpoint on one UDP socket; ``on_message`` is called for every good message.

    ``peer`` fixes where a udpin endpoint sends (instead of answering the last sender).
    """

    def __init__(
        self,
        mav: Any,
        url: UdpUrl,
        on_message: Callable[[Any], None],
        *,
        local_port: int | None = None,
        peer: tuple[str, int] | None = None,
    ) -> None:
        self.mav = mav
        self.mav.robust_parsing = True
        self.mav.file = self  # pymavlink's MAVLink.send() writes through .write()
        self.url = url
        self.on_message = on_message
        self.local_port = local_port
        self.counters = WireCounters()
        self.peer = peer  # fixed destination of a udpin endpoint (ROSflight: bind 14525 -> 14520)
        self.remote: tuple[str, int] | None = peer or (url.addr if url.mode == "udpout" else None)
        self._transport: asyncio.DatagramTransport | None = None

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        if self.url.mode == "udpin":
            local: tuple[str, int] = self.url.addr
        else:  # send from loopback to a loopback peer; from any interface to a remote one
            any_host = "127.0.0.1" if self.url.host in LOOPBACK_HOSTS else "0.0.0.0"
            local = (any_host, self.local_port or 0)
        try:
            transport, _ = await loop.create_datagram_endpoint(lambda: self, local_addr=local)
        except OSError as exc:
            raise LinkError("udp", f"cannot bind {local[0]}:{local[1]}: {exc}") from exc
        self._transport = transport

    @property
    def bound_port(self) -> int:
        if self._transport is None:
            raise LinkError("udp", "endpoint not open")
        return int(self._transport.get_extra_info("sockname")[1])

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    # -- sending -----------------------------------------------------------------------------
    def send(self, msg: Any) -> None:
        """Pack and send ``msg`` to the remote (dropped until a udpin endpoint has a peer)."""
        self.mav.send(msg)

    def write(self, buf: bytes) -> None:
        if self._transport is None or self.remote is None:
            return
        try:
            self._transport.sendto(bytes(buf), self.remote)
            self.counters.sent += 1
        except OSError:
            self.counters.send_errors += 1

    # -- receiving ---------------------------------------------------------------------------
    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.counters.datagrams += 1
        if self.url.mode == "udpin" and self.peer is None:
            self.remote = addr
        for msg in parse_datagram(self.mav, data, self.counters):
            self.on_message(msg)

    def error_received(self, exc: Exception) -> None:  # ICMP port unreachable etc.
        self.counters.send_errors += 1

    def kernel_drops(self) -> int | None:
        """Datagrams the kernel dropped before this endpoint read them (a full receive
        buffer: a flood), or None where that is not known (not open, not Linux)."""
        return None if self._transport is None else kernel_drops(self.bound_port)


def kernel_drops(port: int, table: Path = Path("/proc/net/udp")) -> int | None:
    """The kernel's drop count of the IPv4 UDP socket(s) bound to ``port`` (Linux's
    ``/proc/net/udp``, last column); None where the table does not exist."""
    try:
        rows = table.read_text().splitlines()[1:]
    except OSError:
        return None
    total = 0
    for row in rows:
        cols = row.split()
        if len(cols) >= 13 and int(cols[1].rsplit(":", 1)[1], 16) == port:
            total += int(cols[-1])
    return total


def parse_datagram(mav: Any, data: bytes, counters: WireCounters) -> list[Any]:
    """Decode one datagram with a freshly reset parser; count what is not a good message."""
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = 8  # HEADER_LEN_V1 + 2: the parser's idle state
    good: list[Any] = []
    for msg in mav.parse_buffer(data) or []:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            counters.malformed += 1
        elif kind == "UNKNOWN" or kind.startswith("UNKNOWN_"):
            counters.unknown += 1
        else:
            counters.messages += 1
            good.append(msg)
    if mav.buf_len() > 0:  # a packet cut short inside this datagram
        counters.malformed += 1
    return good


# -- frames -----------------------------------------------------------------------------------


class VehiclePose(NamedTuple):
    """What a LANDING_TARGET conversion needs to know about the vehicle."""

    pos_ned_m: tuple[float, float, float]
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


def euler_from_quat(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """ZYX roll, pitch, yaw (rad) of a w-x-y-z quaternion (body FRD -> NED)."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def body_frd_to_heading(
    v: tuple[float, float, float], roll_rad: float, pitch_rad: float
) -> tuple[float, float, float]:
    """Rotate a body-FRD vector into the heading frame: ``R_y(pitch) · R_x(roll) · v``."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    x, y, z = v
    y1, z1 = cr * y - sr * z, sr * y + cr * z
    return (cp * x + sp * z1, y1, -sp * x + cp * z1)


def heading_to_body_frd(
    v: tuple[float, float, float], roll_rad: float, pitch_rad: float
) -> tuple[float, float, float]:
    """Inverse of :func:`body_frd_to_heading`."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    x, y, z = v
    x1, z1 = cp * x - sp * z, sp * x + cp * z
    return (x1, cr * y + sr * z1, -sr * y + cr * z1)


def ned_to_heading(d_ned: tuple[float, float, float], yaw_rad: float) -> tuple[float, float, float]:
    """Rotate a NED vector by -yaw: x forward, y right, z down (level)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    n, e, d = d_ned
    return (c * n + s * e, -s * n + c * e, d)


def heading_to_ned(v: tuple[float, float, float], yaw_rad: float) -> tuple[float, float, float]:
    """Inverse of :func:`ned_to_heading`."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    x, y, z = v
    return (c * x - s * y, s * x + c * y, z)


def landing_target_to_heading(
    frame: int, xyz: tuple[float, float, float], pose: VehiclePose | None,
    max_range_m: float = MAX_TARGET_RANGE_M,
) -> tuple[float, float, float] | None:
    """Pad relative to the vehicle in the heading frame, or None if it cannot be known
    (no pose, non-finite or absurd (beyond ``MAX_TARGET_M``), an unknown frame, or farther
    than ``max_range_m``)."""
    if pose is None or not sane(xyz, MAX_TARGET_M):
        return None
    if frame == MAV_FRAME_BODY_FRD:
        rel = body_frd_to_heading(xyz, pose.roll_rad, pose.pitch_rad)
    elif frame == MAV_FRAME_LOCAL_NED:
        p = pose.pos_ned_m
        rel = ned_to_heading((xyz[0] - p[0], xyz[1] - p[1], xyz[2] - p[2]), pose.yaw_rad)
    else:
        return None
    return rel if within_range(rel, max_range_m) else None


def within_range(rel: tuple[float, float, float], max_range_m: float) -> bool:
    """Finite and no farther than ``max_range_m`` (the pad cannot be beyond that)."""
    r = math.hypot(*rel)
    return math.isfinite(r) and r <= max_range_m


def envelope_range_m(geofence_half_m: float, ceiling_m: float) -> float:
    """Bound on the vehicle–pad distance inside an envelope: twice the fence box's diagonal
    (the vehicle may stray past a wall before it is turned back, the pad may sit on one)."""
    return 2.0 * math.hypot(2.0 * geofence_half_m, 2.0 * geofence_half_m, ceiling_m)


# -- the TargetSource -------------------------------------------------------------------------


class LocalPosition(NamedTuple):
    """A LOCAL_POSITION_NED as received (a mocap system's vehicle estimate)."""

    t_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_mps: tuple[float, float, float]


@dataclass(frozen=True)
class MavlinkTargetConfig:
    """Where the LANDING_TARGET stream arrives (MAVLink 2, common dialect)."""

    url: str = "udpin:127.0.0.1:14530"
    allow_remote: bool = False
    source_system_id: int = 0  # accept only this sender (0 = any); others are counted foreign
    frame: Literal["any", "body_frd", "local_ned"] = "any"
    max_range_m: float = MAX_TARGET_RANGE_M  # a target farther away is rejected and counted

    def __post_init__(self) -> None:
        parse_udp_url(self.url, key="url", allow_remote=self.allow_remote)
        check_choice("frame", self.frame, ("any", "body_frd", "local_ned"))
        check_range("max_range_m", self.max_range_m, 0.1, 10_000.0)
        if not 0 <= self.source_system_id <= 255:
            raise ConfigError("source_system_id", f"got {self.source_system_id}; allowed 0..255")


class MavlinkTargetSource:
    """``TargetSource`` fed by LANDING_TARGET on a UDP port; converts with ``pose_fn``."""

    name = "mavlink_target"

    def __init__(
        self,
        cfg: MavlinkTargetConfig,
        clock: Clock,
        pose_fn: Callable[[], VehiclePose | None],
    ) -> None:
        from pymavlink.dialects.v20 import common as mavlink2  # hardware-side import

        self.cfg = cfg
        self.clock = clock
        self.pose_fn = pose_fn
        url = parse_udp_url(cfg.url, allow_remote=cfg.allow_remote)
        self.endpoint = UdpMavlink(mavlink2.MAVLink(None, 255, 191), url, self._on_message)
        self.foreign = 0
        self.rejected_frame = 0
        self.rejected_range = 0  # finite but absurd: farther than max_range_m
        self.bad_values = 0  # non-finite or absurd positions, speeds (see MAX_*)
        self._target: TargetState | None = None
        self._local: LocalPosition | None = None

    async def open(self) -> None:
        await self.endpoint.open()

    def close(self) -> None:
        self.endpoint.close()

    def latest_target(self) -> TargetState | None:
        return self._target

    def latest_local_position(self) -> LocalPosition | None:
        return self._local

    def _on_message(self, msg: Any) -> None:
        sysid = msg.get_srcSystem()
        if self.cfg.source_system_id and sysid != self.cfg.source_system_id:
            self.foreign += 1
            return
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            if not (sane((msg.x, msg.y, msg.z), MAX_TARGET_M) and
                    sane((msg.vx, msg.vy, msg.vz), MAX_MOCAP_SPEED_MPS)):
                self.bad_values += 1
                return
            self._local = LocalPosition(
                self.clock.now(), (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz)
            )
        elif kind == "LANDING_TARGET":
            self._on_landing_target(msg)

    def _on_landing_target(self, msg: Any) -> None:
        wanted = {"any": None, "body_frd": MAV_FRAME_BODY_FRD, "local_ned": MAV_FRAME_LOCAL_NED}
        frame_ok = wanted[self.cfg.frame]
        valid = bool(getattr(msg, "position_valid", 0))
        if (frame_ok is not None and msg.frame != frame_ok) or not valid:
            self.rejected_frame += 1
            return
        if not sane((msg.x, msg.y, msg.z), MAX_TARGET_M):
            self.bad_values += 1
            return
        rel = landing_target_to_heading(msg.frame, (msg.x, msg.y, msg.z), self.pose_fn(),
                                        math.inf)
        if rel is None:
            self.rejected_frame += 1
            return
        if not within_range(rel, self.cfg.max_range_m):
            self.rejected_range += 1
            return
        self._target = TargetState(self.clock.now(), rel, True)
