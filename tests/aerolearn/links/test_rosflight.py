"""ROSflight: the generated dialect, the SITL board, and RosflightLink + REEF over UDP.

The board runs at ``SPEED`` × real time (the REEF loop takes its dt from the board's own
timestamps, so it runs in vehicle time too); timing figures come from the board's events.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import pytest

from aerolearn.control.reef import ReefConfig
from aerolearn.core.clock import RealClock
from aerolearn.core.config import from_mapping, load_toml
from aerolearn.core.errors import ConfigError, LinkError
from aerolearn.core.types import StartPose
from aerolearn.links.mavlink_target import MavlinkTargetConfig, UdpMavlink, parse_udp_url
from aerolearn.links.rosflight import dialect
from aerolearn.links.rosflight_link import RosflightLink, RosflightLinkConfig
from sitl.endpoints.rosflight_vehicle import RosflightVehicle, RosflightVehicleConfig
from sitl.sim import PadConfig, SimConfig, Simulator

ROOT = Path(__file__).resolve().parents[3]
SPEED = 2.0
START = StartPose(1.2, 0.9, 1.4, -0.5)


def make_board(board: int, companion: int, mocap: int | None = None,
               **kw: Any) -> RosflightVehicle:
    cfg = RosflightVehicleConfig(board_bind=f"127.0.0.1:{board}",
                                 companion_addr=f"127.0.0.1:{companion}",
                                 mocap_url=f"udpout:127.0.0.1:{mocap}" if mocap else "",
                                 speed_factor=SPEED, **kw)
    return RosflightVehicle(cfg, Simulator(SimConfig()), seed=4, start=START,
                            pad=PadConfig(motion="static"))


@contextlib.asynccontextmanager
async def linked(run_link: Any, bind: int, board: int, mocap: int, hover_throttle: float,
                 **kw: Any) -> AsyncIterator[RosflightLink]:
    cfg = RosflightLinkConfig(bind=f"127.0.0.1:{bind}", board=f"127.0.0.1:{board}",
                              mocap=MavlinkTargetConfig(url=f"udpin:127.0.0.1:{mocap}"),
                              reef=ReefConfig(hover_throttle=hover_throttle), **kw)
    async with run_link(RosflightLink(cfg, RealClock())) as link:
        yield link


# -- the dialect ----------------------------------------------------------------------------

def test_dialect_is_generated_once_into_the_cache(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    v1 = dialect.XML_PATHS["1"]
    out = tmp_path / "aerolearn" / f"rosflight_{dialect.xml_digest(v1)}.py"
    dialect.generate(v1, out)
    assert out.exists()
    d = dialect.load_dialect("1")  # (cached per process; same XML -> same module contents)
    assert d.MAVLINK_MSG_ID_OFFBOARD_CONTROL == 180
    assert d.MAVLink_offboard_control_message.crc_extra == 93  # the firmware's CRC_EXTRA
    assert d.MAVLink_rosflight_status_message.crc_extra == 183
    for msg_id in (181, 183, 187, 188, 191, 31, 0):
        assert msg_id in d.mavlink_map
    mav = d.MAVLink(None, 1, 250)
    buf = d.MAVLink_offboard_control_message(2, 0, 0.1, -0.2, 0.3, 0.5).pack(mav)
    assert buf[0] == 0xFE  # MAVLink 1 framing
    (msg,) = d.MAVLink(None, 1, 50).parse_buffer(buf)
    assert (msg.mode, msg.F) == (2, pytest.approx(0.5))


def test_mavgen_validation_rejects_a_message_without_description(tmp_path: Path) -> None:
    bad = tmp_path / "bad.xml"
    bad.write_text('<?xml version="1.0"?><mavlink><messages><message id="180" '
                   'name="OFFBOARD_CONTROL"><field type="uint8_t" name="mode">m</field>'
                   '</message></messages></mavlink>')
    with pytest.raises(LinkError, match="mavgen failed.*description"):
        dialect.generate(bad, tmp_path / "bad.py")
    assert not (tmp_path / "bad.py").exists()


def test_link_config_refuses_non_loopback() -> None:
    with pytest.raises(ConfigError) as err:
        RosflightLinkConfig(board="192.168.0.7:14525")
    assert err.value.key == "board"


async def test_connect_without_a_board_fails_cleanly(free_port: Any) -> None:
    pc, pb, pm = free_port(), free_port(), free_port()
    cfg = RosflightLinkConfig(bind=f"127.0.0.1:{pc}", board=f"127.0.0.1:{pb}",
                              mocap=MavlinkTargetConfig(url=f"udpin:127.0.0.1:{pm}"),
                              connect_timeout_s=0.3)
    link = RosflightLink(cfg, RealClock())
    with pytest.raises(LinkError, match="no ROSflight board"):
        await link.connect()
    again = RosflightLink(cfg, RealClock())  # the ports were released
    with pytest.raises(LinkError):
        await again.connect()


# -- the board ------------------------------------------------------------------------------

class Companion:
    """A raw dialect client standing in for rosflight_io."""

    def __init__(self, port: int, board_port: int, sysid: int = 1) -> None:
        self.d = dialect.load_dialect("1")
        self.msgs: list[Any] = []
        self.ep = UdpMavlink(self.d.MAVLink(None, sysid, 240),
                             parse_udp_url(f"udpin:127.0.0.1:{port}"), self.msgs.append,
                             peer=("127.0.0.1", board_port))

    def offboard(self, mode: int, x: float, y: float, z: float, f: float,
                 ignore: int = 0) -> None:
        self.ep.send(self.d.MAVLink_offboard_control_message(mode, ignore, x, y, z, f))

    def status(self) -> Any:
        return [m for m in self.msgs if m.get_type() == "ROSFLIGHT_STATUS"][-1]


async def test_board_flies_only_fresh_offboard_modes_then_rc_takes_over(
        free_port: Any, run_vehicle: Any, wait: Any, report: Any) -> None:
    pb, pc = free_port(), free_port()
    comp = Companion(pc, pb)
    await comp.ep.open()
    board = make_board(pb, pc)
    hover = board.sim.hover_throttle
    try:
        async with run_vehicle(board):
            await wait(lambda: any(m.get_type() == "HEARTBEAT" for m in comp.msgs), 10, "hb")
            hb = next(m for m in comp.msgs if m.get_type() == "HEARTBEAT")
            for mode in (3, 4, 5, 9):  # altitude/velocity/position modes: not offboard
                comp.offboard(mode, 0, 0, 0, 0.5)
            comp.offboard(2, math.nan, 0, 0, hover)
            await wait(lambda: board.counters.rejected_mode == 4, 5, "rejections")
            assert board.rc_control
            t_end = board.t_s + 1.0
            while board.t_s < t_end:  # 1 s (vehicle time) of a gentle right roll
                comp.offboard(2, 0.05, 0.0, 0.0, hover)
                await asyncio.sleep(0.01)
            assert not board.rc_control
            await wait(lambda: comp.status().offboard == 1, 5, "status offboard")
            last_cmd_t = board._cmd[0] if board._cmd else math.nan
            await wait(lambda: board.rc_control, 5, "RC takeover")
            rc = [e for e in board.events if e.kind == "control"][-1]
            await wait(lambda: comp.status().rc_override == 1, 5, "status rc")
    finally:
        comp.ep.close()
    assert (hb.autopilot, hb.get_srcComponent()) == (0, 250)
    assert board.counters.bad_values == 1
    assert rc.detail == "rc"
    takeover = rc.t_s - last_cmd_t
    assert 0.1 < takeover <= 0.1 + 2 * board.cfg.physics_dt_s  # OFFBOARD_TIMEOUT 100 ms
    report("rosflight RC takeover after last OFFBOARD_CONTROL s", takeover)


async def test_board_ignores_foreign_senders_and_garbage(
        free_port: Any, run_vehicle: Any, wait: Any) -> None:
    pb, pc, pf = free_port(), free_port(), free_port()
    comp = Companion(pc, pb)
    stranger = Companion(pf, pb, sysid=9)
    await comp.ep.open()
    await stranger.ep.open()
    board = make_board(pb, pc)
    try:
        async with run_vehicle(board):
            await wait(lambda: comp.msgs, 10, "telemetry")
            for _ in range(3):
                stranger.offboard(2, 0.2, 0.0, 0.0, 0.9)
            stranger.ep.write(b"\xfe\x05garbage")  # truncated MAVLink 1 frame
            stranger.ep.write(b"\x01\x02\x03")
            await wait(lambda: board.counters.foreign == 3, 5, "foreign counted")
            await asyncio.sleep(0.1)
    finally:
        comp.ep.close()
        stranger.ep.close()
    assert board.board.counters.malformed >= 2
    assert board.counters.offboard == 0 and board.rc_control


# -- link + REEF ----------------------------------------------------------------------------

async def test_reef_hovers_and_lands_on_the_pad(
        free_port: Any, run_vehicle: Any, run_link: Any, seek: Any, wait: Any, report: Any) -> None:
    pb, pc, pm = free_port(), free_port(), free_port()
    board = make_board(pb, pc, pm)
    async with run_vehicle(board), linked(run_link, pc, pb, pm, board.sim.hover_throttle) as link:
        await link.start_episode(None)
        t0, n0 = board.t_s, board.counters.offboard
        await wait(lambda: board.t_s > t0 + 0.5, 5, "settle")
        alt0, p0 = board.sim.truth().altitude_m, board.sim.truth().pos_ned_m
        worst_alt = 0.0
        while board.t_s < t0 + 4.5:  # 4 s of hover (vehicle time)
            worst_alt = max(worst_alt, abs(board.sim.truth().altitude_m - alt0))
            await asyncio.sleep(0.02)
        drift = math.dist(board.sim.truth().pos_ned_m, p0)
        rate = (board.counters.offboard - n0) / (board.t_s - t0)
        assert not board.rc_control
        async with asyncio.timeout(60):
            while not board.sim.done:
                tgt = link.latest_target()
                link.send(seek(tgt.pad_rel_heading_m if tgt else None, gain=0.6, vmax=0.4))
                await asyncio.sleep(0.02)
        await link.end_episode()
    assert worst_alt < 0.08 and drift < 0.3
    assert rate >= 50.0  # OFFBOARD_CONTROL per second of vehicle time
    out = board.outcome
    assert out is not None and out.landed and out.on_pad and out.r_m < 0.15
    assert not board.armed  # the safety pilot disarmed after the touchdown
    report("rosflight REEF hover altitude error max m", worst_alt)
    report("rosflight REEF hover drift m (4 s)", drift)
    report("rosflight REEF landing r_m", out.r_m)
    report("rosflight offboard rate Hz", rate)


async def test_reef_lands_or_rc_holds_through_loss_and_latency(
        free_port: Any, run_vehicle: Any, run_link: Any, fault_proxy: Any, seek: Any,
        report: Any) -> None:
    pb, pc, pm = free_port(), free_port(), free_port()
    px_board = await fault_proxy(pc, loss=0.2, latency_s=0.05, seed=8)
    px_mocap = await fault_proxy(pm, loss=0.2, latency_s=0.05, seed=9)
    board = make_board(pb, px_board.front_port, px_mocap.front_port)
    async with run_vehicle(board), linked(run_link, pc, px_board.back_port, pm,
                                          board.sim.hover_throttle) as link:
        await link.start_episode(None)
        async with asyncio.timeout(90):
            while not board.sim.done:
                tgt = link.latest_target()
                link.send(seek(tgt.pad_rel_heading_m if tgt else None, gain=0.6, vmax=0.4))
                await asyncio.sleep(0.02)
        await link.end_episode()
    takeovers = [e for e in board.events if e.kind == "control" and e.detail == "rc"]
    out = board.outcome
    assert px_board.dropped > 100 and px_mocap.dropped > 100
    assert out is not None and out.landed and out.on_pad and out.r_m < 0.25
    report("rosflight landing r_m with 20% loss + 50 ms", out.r_m)
    report("rosflight RC takeovers during the lossy landing", float(len(takeovers)))


async def test_hold_hands_control_to_rc(
        free_port: Any, run_vehicle: Any, run_link: Any, wait: Any) -> None:
    pb, pc, pm = free_port(), free_port(), free_port()
    board = make_board(pb, pc, pm)
    async with run_vehicle(board), linked(run_link, pc, pb, pm, board.sim.hover_throttle,
                                          setpoint_timeout_s=0.2) as link:
        await link.start_episode(None)
        await wait(lambda: not board.rc_control, 5, "offboard")
        await wait(lambda: link.stale_setpoints > 0, 5, "stale send() flown as HOLD")
        assert not board.rc_control  # still offboard: REEF hovers on the HOLD setpoint
        await link.hold()
        await wait(lambda: board.rc_control, 5, "RC")
        assert not link.offboard_active
    assert board.flying and board.armed


def test_shipped_config_loads() -> None:
    table = dict(load_toml(ROOT / "configs" / "rosflight.toml")["link"])
    assert table.pop("type") == "rosflight"
    cfg = from_mapping(RosflightLinkConfig, table, prefix="link", source="rosflight.toml")
    sim = Simulator(SimConfig())
    assert cfg.reef.hover_throttle == pytest.approx(sim.hover_throttle, abs=0.001)
    default = RosflightLinkConfig()
    assert cfg.mocap == default.mocap and cfg.bind == default.bind
