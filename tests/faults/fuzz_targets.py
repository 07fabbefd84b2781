"""What the fuzzer sends to each target, and a whole fuzz run against the SITL endpoints.

Templates (valid messages each target acts on, with the fields it uses) for the PX4-like
SITL vehicle, the emulated ROSflight board, the LANDING_TARGET/mocap source and a
ROSflight link's board port; :func:`fuzz_px4` and :func:`fuzz_board` run a vehicle on
loopback, fuzz it paced (every datagram accounted for), flood it, and then check it still
answers a well-formed request. Shared by ``tests/faults`` and ``tools/fuzz_mavlink.py``.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import random
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from typing import Any

from mavlink_fuzz import (
    Case,
    Fuzzer,
    Tally,
    Template,
    flood,
    kernel_drops,
    raw_socket,
    send_paced,
)

from aerolearn.core.types import StartPose
from aerolearn.links.mavlink_target import UdpMavlink, parse_udp_url

SPEED = 4.0  # vehicle time runs 4x the wall clock
START = StartPose(0.0, 0.0, 1.5, 0.0)
MAX_SPEED_SEEN_MPS = 5.0  # the vehicle flies at most ~2 m/s here; beyond this it flew junk
_HANDLED_CMDS = {21, 22, 176, 400, 511, 512, 520}


def _small(rng: random.Random, r: float = 0.3) -> float:
    return rng.uniform(-r, r)


# -- the PX4-like vehicle -------------------------------------------------------------------

def px4_templates(m: Any) -> list[Template]:
    """Messages the SITL's PX4-like vehicle acts on (it is in OFFBOARD at START)."""

    def cmd(c: int, *p: float, target: int = 1) -> Any:
        params = list(p) + [0.0] * (7 - len(p))
        return m.MAVLink_command_long_message(target, 1, c, 0, *params)

    def vel(rng: random.Random) -> Any:
        return m.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, 8, 1479, 0, 0, 0, _small(rng), _small(rng), _small(rng, 0.1), 0, 0, 0,
            0, _small(rng, 0.2))

    def pos(rng: random.Random) -> Any:
        return m.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, 1, 2552, _small(rng), _small(rng), -1.5 + _small(rng, 0.1), 0, 0, 0,
            0, 0, 0, _small(rng, 0.2), 0)

    def bad_frame(rng: random.Random) -> tuple[Any, bool]:
        msg = vel(rng)
        msg.coordinate_frame = rng.choice([f for f in range(256) if f not in (1, 8)])
        return msg, True

    def unknown_cmd(rng: random.Random) -> tuple[Any, bool]:
        c = rng.choice([c for c in range(65536) if c not in _HANDLED_CMDS][::97])
        return cmd(c, *(rng.uniform(-1e3, 1e3) for _ in range(7))), True

    def bad_mode(rng: random.Random) -> tuple[Any, bool]:
        main = rng.choice([x for x in range(256) if x not in (3, 4, 6)])
        return m.MAVLink_set_mode_message(1, 1, (main << 16) | (rng.randrange(256) << 24)), True

    def bad_param(rng: random.Random) -> tuple[Any, bool]:
        name = rng.choice([b"NO_SUCH_PARAM", b"MIS_TAKEOFF_AL", b"", b"\xff\xfe"])
        return m.MAVLink_param_set_message(1, 1, name, 1.0, 9), True

    def param(rng: random.Random) -> Any:
        name, value = rng.choice([(b"MIS_TAKEOFF_ALT", 1.5), (b"COM_OF_LOSS_T", 1.0),
                                  (b"MPC_LAND_SPEED", 0.5), (b"MPC_TKO_SPEED", 1.0),
                                  (b"COM_DISARM_LAND", 2.0), (b"SIM_OBL_LAND_T", 5.0)])
        return m.MAVLink_param_set_message(1, 1, name, value, 9)

    def foreign(rng: random.Random) -> Any:  # a LAND for another vehicle: must be ignored
        return cmd(21, 0, 0, 0, 0, 0, 0, 0, target=rng.randint(2, 255))

    def landing_target(rng: random.Random) -> Any:
        return m.MAVLink_landing_target_message(0, 0, 12, 0.1, 0.1, 2.0, 0, 0, _small(rng),
                                                _small(rng), 1.5, [1, 0, 0, 0], 2, 1)

    params = frozenset(f"param{i}" for i in range(1, 8))
    return [
        Template(vel, frozenset({"vx", "vy", "vz", "yaw_rate"}), bad_frame),
        Template(pos, frozenset({"x", "y", "z", "yaw"}), bad_frame),
        Template(lambda r: cmd(400, 1.0), frozenset({"param1"}), unknown_cmd),  # arm (armed)
        Template(lambda r: cmd(176, 1.0, 6.0, 0.0), frozenset({"param1", "param2"}), bad_mode),
        Template(lambda r: cmd(22, 0, 0, 0, 0, 0, 0, 489.5), frozenset({"param7"})),  # flying
        Template(lambda r: cmd(511, 0.0, 1e6), frozenset({"param1", "param2"})),  # heartbeat
        Template(lambda r: cmd(512, 242.0), frozenset({"param1"})),  # HOME_POSITION
        Template(param, frozenset({"param_value"}), bad_param),
        Template(foreign, params),
        Template(landing_target),  # the vehicle ignores LANDING_TARGET: no requirement
        Template(lambda r: m.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3)),
    ]


@dataclass
class FuzzReport:
    """A run's figures and findings."""

    tally: Tally
    flooded: int = 0
    flood_received: int = 0
    kernel_dropped: int | None = None
    violations: list[str] = field(default_factory=list)
    heartbeats_after: int = 0
    answered: bool = False
    alive: bool = False
    summary: str = ""

    def lines(self) -> list[str]:
        t = self.tally
        return [f"paced: {t.sent.total()} sent, {t.dropped.total()} dropped, "
                f"{t.accepted.total()} accepted, {len(t.missed)} not counted",
                f"by kind: {t.line()}",
                f"flood: {self.flooded} sent, {self.flood_received} received, kernel dropped "
                f"{self.kernel_dropped}",
                f"violations: {len(self.violations)}; alive: {self.alive}; heartbeats after: "
                f"{self.heartbeats_after}; answered a well-formed request: {self.answered}",
                f"receiver: {self.summary}"]


@contextlib.asynccontextmanager
async def _task(coro: Any) -> AsyncIterator[asyncio.Task[Any]]:
    task = asyncio.create_task(coro)
    try:
        await asyncio.sleep(0)
        yield task
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


async def _until(cond: Any, timeout_s: float, what: str) -> None:
    async with asyncio.timeout(timeout_s):
        while not cond():
            await asyncio.sleep(0.01)
    del what


async def _heartbeats_over(vehicle: Any, received: Any, vehicle_s: float = 2.5) -> int:
    """HEARTBEATs received over the next ``vehicle_s`` of *vehicle* time (1 Hz: two at
    least), however slowly a loaded machine runs it (the wait is bounded at 60 s wall)."""
    n0, t0 = sum(x.get_type() == "HEARTBEAT" for x in received()), vehicle.t_s
    await _until(lambda: vehicle.t_s >= t0 + vehicle_s, 60, "vehicle time")
    await asyncio.sleep(0.05)  # the last one on its way through loopback
    return sum(x.get_type() == "HEARTBEAT" for x in received()) - n0


async def _flood(report: FuzzReport, ep: Any, send: Any, cases: list[Case]) -> None:
    """Flood ``cases`` at ``ep``; then wait (bounded) until each one was read or dropped by
    the kernel, and record both counts."""
    port = ep.bound_port
    k0, seen0 = kernel_drops(port), ep.counters.datagrams
    report.flooded = await flood(send, [c.data for c in cases])

    def settled() -> bool:
        k1 = kernel_drops(port)
        report.flood_received = ep.counters.datagrams - seen0
        report.kernel_dropped = None if k0 is None or k1 is None else k1 - k0
        return report.flood_received + (report.kernel_dropped or 0) >= report.flooded \
            or report.kernel_dropped is None

    with contextlib.suppress(TimeoutError):  # the test then reports the shortfall
        await _until(settled, 30, "flood read or dropped")
    if report.kernel_dropped is None:  # no kernel counts here: give the receiver a moment
        await asyncio.sleep(0.3)
        settled()


def px4_check(vehicle: Any, violations: list[str]) -> Any:
    """After each datagram: the setpoint the vehicle would fly and the flight are sane."""
    from sitl.endpoints.px4_inputs import MAX_POSITION_M, MAX_SPEED_MPS

    def check(case: Case) -> None:
        sp = vehicle.logic.setpoint
        if sp is not None:
            lim = MAX_POSITION_M if sp.kind == "position_ned" else MAX_SPEED_MPS
            vals = [*sp.xyz, *(v for v in (sp.yaw_rad, sp.yaw_rate_rad_s) if v is not None)]
            if not all(math.isfinite(v) for v in vals) or max(abs(v) for v in sp.xyz) > lim:
                violations.append(f"setpoint {sp} after {case.what or case.kind}")
        truth = vehicle.sim.truth()
        speed = math.sqrt(sum(v * v for v in truth.vel_ned_mps))
        if not all(math.isfinite(v) for v in truth.pos_ned_m) or speed > MAX_SPEED_SEEN_MPS:
            violations.append(f"flight {truth.pos_ned_m} {speed:.1f} m/s after {case.kind}")

    return check


async def fuzz_px4(n: int, seed: int, *, flood_n: int = 0) -> FuzzReport:
    """Fuzz the SITL's PX4-like vehicle (in OFFBOARD) with ``n`` paced datagrams and
    ``flood_n`` flooded ones; see :class:`FuzzReport`."""
    from pymavlink.dialects.v20 import common as m

    from sitl.endpoints.mavlink_vehicle import MavlinkVehicle, MavlinkVehicleConfig
    from sitl.sim import PadConfig, SimConfig, Simulator

    client_sock = await raw_socket()
    port = client_sock.port
    msgs: list[Any] = []
    parser = m.MAVLink(None, 245, 190)
    parser.robust_parsing = True
    cfg = MavlinkVehicleConfig(mavlink_url=f"udpout:127.0.0.1:{port}", gcs_url="",
                               speed_factor=SPEED)
    vehicle = MavlinkVehicle(cfg, Simulator(SimConfig()), seed=seed, start=START,
                             pad=PadConfig(motion="static"))
    fz = Fuzzer(m, px4_templates(m), seed=seed)
    cases, flood_cases = fz.cases(n), fz.cases(flood_n)  # fixed by the seed alone
    fz = Fuzzer(m, [], seed=0)  # packs the run's own control messages
    report = FuzzReport(Tally())
    try:
        async with _task(vehicle.run()) as task:
            ep = vehicle.endpoints[0]
            await _until(lambda: ep._transport is not None, 5, "vehicle open")
            addr = ("127.0.0.1", ep.bound_port)

            n_sent = [0]

            def send(data: bytes) -> None:
                client_sock.sendto(data, addr)
                n_sent[0] += 1

            def received() -> list[Any]:
                for raw in client_sock.received:
                    msgs.extend(parser.parse_buffer(raw) or [])
                client_sock.received.clear()
                return msgs

            def keepalive() -> bytes:
                return fz.pack(m.MAVLink_set_position_target_local_ned_message(
                    0, 1, 1, 8, 1479, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))

            await _until(lambda: any(x.get_type() == "HEARTBEAT" for x in received()), 10,
                         "heartbeat")
            offboard = fz.pack(m.MAVLink_command_long_message(1, 1, 176, 0, 1, 6, 0, 0, 0, 0,
                                                              0))

            def in_offboard() -> bool:  # PX4 wants the setpoint stream first; ask until it is
                send(keepalive())
                send(offboard)
                return bool(vehicle.logic.mode.value == "OFFBOARD")

            await _until(in_offboard, 30, "offboard")
            # every datagram so far read: from here each one's effect is its own
            await _until(lambda: ep.counters.datagrams >= n_sent[0], 30, "drained")
            report.tally = await send_paced(
                cases, send, lambda: ep.counters.datagrams, lambda: _px4_drops(vehicle),
                check=px4_check(vehicle, report.violations),
                keepalive=keepalive, keepalive_s=0.1, clock=lambda: vehicle.t_s)
            if flood_n:
                await _flood(report, ep, send, flood_cases)
            report.answered = await _px4_answers(vehicle, send, fz, m, received)
            report.heartbeats_after = await _heartbeats_over(vehicle, received)
            report.alive = not task.done()
            report.summary = vehicle.drop_summary()
    finally:
        client_sock.close()
    return report


def _px4_drops(vehicle: Any) -> int:
    c = vehicle.counters
    wire = sum(e.counters.malformed + e.counters.unknown for e in vehicle.endpoints)
    return wire + c.foreign + c.unsupported_setpoints + c.bad_setpoints + \
        c.unsupported_commands + c.denied_commands + c.denied_params


async def _px4_answers(vehicle: Any, send: Any, fz: Fuzzer, m: Any, received: Any) -> bool:
    """A well-formed SET_MESSAGE_INTERVAL is acknowledged ACCEPTED."""
    n0 = len(received())
    send(fz.pack(m.MAVLink_command_long_message(1, 1, 511, 0, 0, 1e6, 0, 0, 0, 0, 0)))
    try:
        await _until(lambda: any(x.get_type() == "COMMAND_ACK" and x.command == 511 and
                                 x.result == 0 for x in received()[n0:]), 30, "ack")
    except TimeoutError:
        return False
    return True


def client_endpoint(m: Any, port: int, sink: list[Any]) -> UdpMavlink:
    """A udpin MAVLink endpoint on ``port`` appending every message to ``sink``."""
    return UdpMavlink(m.MAVLink(None, 245, 190), parse_udp_url(f"udpin:127.0.0.1:{port}"),
                      sink.append)


# -- the emulated ROSflight board -----------------------------------------------------------

def board_templates(d: Any, dialect: str, hover_f: float) -> list[Template]:
    """Messages the SITL's ROSflight board acts on, from the companion (system 1)."""
    from aerolearn.links.rosflight.board import IGNORE_UNUSED_V2, encode_param

    def offboard(rng: random.Random) -> Any:
        r, p, y = _small(rng, 0.05), _small(rng, 0.05), _small(rng, 0.1)
        if dialect == "1":
            return d.MAVLink_offboard_control_message(2, 0, r, p, y, hover_f)
        u = [0.0, 0.0, hover_f, r, p, y, 0.0, 0.0, 0.0, 0.0]
        return d.MAVLink_offboard_control_message(2, IGNORE_UNUSED_V2, u)

    def bad_mode(rng: random.Random) -> tuple[Any, bool]:
        msg = offboard(rng)
        msg.mode = rng.randint(3, 255)
        return msg, True

    def param(rng: random.Random) -> Any:
        name, value, ptype = rng.choice([(b"RC_MAX_THR", 1.0 if dialect == "1" else 0.7, 9),
                                         (b"FAILSAFE_THR", 0.3, 9),
                                         (b"OFFBOARD_TIMEOUT", 100, 6)])
        return d.MAVLink_param_set_message(1, 250, name, encode_param(value, ptype), ptype)

    def bad_param(rng: random.Random) -> tuple[Any, bool]:
        return d.MAVLink_param_set_message(1, 250, b"NO_SUCH", 1.0, 9), True

    def bad_cmd(rng: random.Random) -> tuple[Any, bool]:
        return d.MAVLink_rosflight_cmd_message(rng.randint(d.ROSFLIGHT_CMD_WRITE_PARAMS + 1,
                                                           255)), True

    def foreign(rng: random.Random) -> Any:
        msg = offboard(rng)
        msg.fuzz_src = (rng.randint(2, 255), 191)
        return msg

    used = frozenset({"x", "y", "z", "F"} if dialect == "1" else
                     {"u[2]", "u[3]", "u[4]", "u[5]"})
    return [
        Template(offboard, used, bad_mode),
        Template(param, frozenset({"param_value"}), bad_param),
        Template(foreign, frozenset({"x", "y", "z", "F", "u"}), bad_cmd),
        Template(lambda r: d.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3)),
        Template(lambda r: d.MAVLink_timesync_message(0, r.randrange(1 << 62))),
    ]


def board_check(board: Any, violations: list[str]) -> Any:
    """After each datagram: what the board would fly and its parameters are sane."""
    from sitl.endpoints.rosflight_vehicle import CHANNEL_LIMITS, PARAM_LIMITS

    def check(case: Case) -> None:
        cmd = board._cmd
        if cmd is not None:
            _, mode, _, ch = cmd
            xy, z = CHANNEL_LIMITS[mode]
            if not (all(math.isfinite(v) for v in ch) and max(abs(ch[0]), abs(ch[1])) <= xy
                    and abs(ch[2]) <= z and 0.0 <= ch[3] <= 1.0):
                violations.append(f"command {cmd} after {case.what or case.kind}")
        for name, value in board.params.items():
            lo, hi = PARAM_LIMITS[name]
            if not lo <= value <= hi:
                violations.append(f"param {name}={value} after {case.what or case.kind}")
        truth = board.sim.truth()
        speed = math.sqrt(sum(v * v for v in truth.vel_ned_mps))
        if not all(math.isfinite(v) for v in truth.pos_ned_m) or speed > MAX_SPEED_SEEN_MPS:
            violations.append(f"flight {truth.pos_ned_m} {speed:.1f} m/s after {case.kind}")

    return check


async def fuzz_board(n: int, seed: int, *, dialect: str = "2", flood_n: int = 0) -> FuzzReport:
    """Fuzz the SITL's ROSflight board (flying offboard) like :func:`fuzz_px4`."""
    from aerolearn.links.rosflight.dialect import load_dialect
    from sitl.endpoints.rosflight_vehicle import RosflightVehicle, RosflightVehicleConfig
    from sitl.sim import PadConfig, SimConfig, Simulator

    d = load_dialect(dialect)
    sock, probe = await raw_socket(), await raw_socket()
    board_port = probe.port
    probe.close()  # a free port for the board to bind
    cfg = RosflightVehicleConfig(board_bind=f"127.0.0.1:{board_port}",
                                 companion_addr=f"127.0.0.1:{sock.port}", mocap_url="",
                                 speed_factor=SPEED, dialect=dialect)
    board = RosflightVehicle(cfg, Simulator(SimConfig()), seed=seed, start=START,
                             pad=PadConfig(motion="static"))
    hover_f = board.sim.hover_throttle / board.params["RC_MAX_THR"]
    fz = Fuzzer(d, board_templates(d, dialect, hover_f), seed=seed, sysid=1, compid=191)
    cases, flood_cases = fz.cases(n), fz.cases(flood_n)  # fixed by the seed alone
    fz = Fuzzer(d, [], seed=0, sysid=1, compid=191)  # packs the run's own control messages
    parser = d.MAVLink(None, 1, 191)
    parser.robust_parsing = True
    msgs: list[Any] = []
    report = FuzzReport(Tally())

    def received() -> list[Any]:
        for raw in sock.received:
            msgs.extend(parser.parse_buffer(raw) or [])
        sock.received.clear()
        return msgs

    def send(data: bytes) -> None:
        sock.sendto(data, ("127.0.0.1", board_port))

    def keepalive() -> bytes:
        return fz.pack(board_templates(d, dialect, hover_f)[0].make(random.Random(0)))

    try:
        async with _task(board.run()) as task:
            await _until(lambda: any(x.get_type() == "HEARTBEAT" for x in received()), 10,
                         "heartbeat")
            ep = board.board
            report.tally = await send_paced(
                cases, send, lambda: ep.counters.datagrams, lambda: _board_drops(board),
                check=board_check(board, report.violations), keepalive=keepalive,
                keepalive_s=0.04, clock=lambda: board.t_s)
            if flood_n:
                await _flood(report, ep, send, flood_cases)
            n0 = len(received())
            send(fz.pack(d.MAVLink_param_request_read_message(1, 250, b"RC_MAX_THR", -1)))
            with contextlib.suppress(TimeoutError):
                await _until(lambda: any(x.get_type() == "PARAM_VALUE" and
                                         x.param_id == "RC_MAX_THR" for x in received()[n0:]),
                             30, "param value")
                report.answered = True
            report.heartbeats_after = await _heartbeats_over(board, received)
            report.alive = not task.done()
            report.summary = board.drop_summary()
    finally:
        sock.close()
    return report


def _board_drops(board: Any) -> int:
    c, w = board.counters, board.board.counters
    return c.foreign + c.rejected_mode + c.bad_values + c.denied + w.malformed + w.unknown


# -- the daemon's link side -----------------------------------------------------------------

def mocap_templates(m: Any) -> list[Template]:
    """What a mocap system / camera sends a MavlinkTargetSource (MAVLink 2, common)."""

    def local(rng: random.Random) -> Any:
        return m.MAVLink_local_position_ned_message(0, _small(rng), _small(rng), -1.5,
                                                    _small(rng), _small(rng), 0.0)

    def target(frame: int) -> Any:
        def make(rng: random.Random) -> Any:
            return m.MAVLink_landing_target_message(0, 0, frame, 0, 0, 0, 0, 0, _small(rng),
                                                    _small(rng), 0.0 if frame == 1 else 1.5,
                                                    [1, 0, 0, 0], 2, 1)
        return make

    xyz = frozenset({"x", "y", "z"})
    return [Template(local, frozenset({"x", "y", "z", "vx", "vy", "vz"})),
            Template(target(1), xyz), Template(target(12), xyz)]


def board_link_templates(d: Any) -> list[Template]:
    """What a ROSflight board sends the companion's link (system 1, component 250)."""
    t_ms = [0]

    def attitude(rng: random.Random) -> Any:
        t_ms[0] += 10
        a = _small(rng, 0.1)
        return d.MAVLink_attitude_quaternion_message(t_ms[0], math.cos(a), 0.0, 0.0,
                                                     math.sin(a), _small(rng, 0.1),
                                                     _small(rng, 0.1), 0.0)

    return [
        Template(attitude, frozenset({"q1", "q2", "q3", "q4", "rollspeed", "pitchspeed",
                                      "yawspeed"})),
        Template(lambda r: d.MAVLink_small_range_message(0, 1.5 + _small(r, 0.1), 8.0, 0.25),
                 frozenset({"range", "max_range", "min_range"})),
        Template(lambda r: d.MAVLink_small_imu_message(0, _small(r), _small(r), -9.8, 0, 0, 0,
                                                       300.0), frozenset({"xacc", "yacc",
                                                                          "zacc"})),
        Template(lambda r: d.MAVLink_heartbeat_message(2, 0, 128, 0, 4, 3)),
        Template(lambda r: d.MAVLink_statustext_message(6, bytes(r.getrandbits(8)
                                                                 for _ in range(50)))),
    ]


def link_check(link: Any, violations: list[str]) -> Any:
    """After each datagram: what the daemon would read from the link is sane."""
    from aerolearn.links.mavlink_target import MAX_TARGET_M, sane

    def check(case: Case) -> None:
        s = link.latest_vehicle()
        if s is not None and not (sane(s.pos_ned_m, MAX_TARGET_M) and
                                  sane(s.vel_ned_mps, 100.0) and sane((s.yaw_rad,), 4.0) and
                                  sane((s.altitude_m, s.accel_up_mps2), 1000.0)):
            violations.append(f"state {s} after {case.what or case.kind}")
        tgt = link.latest_target()
        if tgt is not None and not sane(tgt.pad_rel_heading_m, 2 * MAX_TARGET_M):
            violations.append(f"target {tgt} after {case.what or case.kind}")

    return check
