"""The ROSflight link on the real firmware (rf_sil, ../shared/rosflight-sil) and dialect choice.

Each rf_sil test starts its own rf_sil on free ports with a fresh EEPROM file in tmp_path
(first boot: the firmware's defaults) and kills it in ``finally``. rf_sil runs in real time.
"""

from __future__ import annotations

import asyncio
import math
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from aerolearn.control.reef import ReefConfig
from aerolearn.core.clock import RealClock
from aerolearn.core.errors import LinkError
from aerolearn.core.types import HOLD
from aerolearn.links.mavlink_target import MavlinkTargetConfig
from aerolearn.links.rosflight import dialect
from aerolearn.links.rosflight.setup import SESSION_PARAMS, setup_board
from aerolearn.links.rosflight_link import RosflightLink, RosflightLinkConfig
from sitl.endpoints.mocap_bridge import MocapBridge, MocapBridgeConfig
from sitl.endpoints.rf_sil_session import board_monitor, start_rf_sil
from sitl.endpoints.rosflight_vehicle import RosflightVehicle, RosflightVehicleConfig
from sitl.sim import PadConfig, SimConfig, Simulator
from sitl.world.sensors import SensorConfig

ROOT = Path(__file__).resolve().parents[3]
SIL_DIR = Path(os.environ.get("AEROLEARN_ROSFLIGHT_SIL") or ROOT.parent / "shared" /
               "rosflight-sil")
FIRMWARE_XML = SIL_DIR / "firmware-rosflight.xml"
needs_xml = pytest.mark.skipif(not FIRMWARE_XML.exists(),
                               reason=f"no firmware dialect at {FIRMWARE_XML}")
needs_sil = pytest.mark.skipif(not (SIL_DIR / "rf_sil").exists(),
                               reason=f"no rf_sil in {SIL_DIR} (set AEROLEARN_ROSFLIGHT_SIL)")
ARM_CH, OVERRIDE_CH = 4, 5  # SESSION_PARAMS' RC_ARM_CHN and RC_*_OVRD_CHN
HOVER_M = 1.5


# -- the dialect against the firmware's own definitions -------------------------------------

def _signature(module: Any) -> dict[int, tuple[Any, ...]]:
    return {i: (c.msgname, tuple(c.fieldnames), tuple(c.fieldtypes), tuple(c.array_lengths),
                c.crc_extra, c.unpacker.size) for i, c in module.mavlink_map.items()}


@needs_xml
def test_2x_dialect_matches_the_firmware_xml_field_by_field() -> None:
    theirs = _signature(dialect.load_dialect_file(FIRMWARE_XML))  # mavgen on their file
    ours = _signature(dialect.load_dialect("2"))
    assert set(ours) == set(theirs)
    for msg_id, sig in theirs.items():
        assert ours[msg_id] == sig, msg_id
    d = dialect.load_dialect("2")
    assert (d.MAVLink_offboard_control_message.crc_extra, ours[180][5]) == (90, 43)
    assert ours[191][2][2] == "uint16_t" and ours[191][5] == 11
    mav = d.MAVLink(None, 1, 191)
    u = [0.0, 0.0, 0.5, 0.1, -0.2, 0.3, 0.0, 0.0, 0.0, 0.0]
    (msg,) = d.MAVLink(None, 1, 250).parse_buffer(
        d.MAVLink_offboard_control_message(2, 0x3C3, u).pack(mav))
    assert (msg.mode, msg.ignore) == (2, 0x3C3) and msg.u == pytest.approx(u)


def test_a_status_passes_exactly_one_dialect() -> None:
    for version in dialect.VERSIONS:
        d = dialect.load_dialect(version)
        buf = d.MAVLink_rosflight_status_message(1, 0, 1, 0, 0, 2, 0, 200).pack(
            d.MAVLink(None, 1, 250))
        assert dialect.detect_version(buf) == version
    hb = dialect.load_dialect("2").MAVLink_heartbeat_message(2, 0, 0, 0, 3, 3)
    assert dialect.detect_version(hb.pack(dialect.load_dialect("2").MAVLink(None, 1, 250))) \
        is None


# -- dialect choice against the emulated board (1.x and 2.x) ----------------------------------

async def _emulated(free_port: Any, run_vehicle: Any, board_dialect: str,
                    link_dialect: str, version: str = "",
                    ) -> tuple[RosflightLink, RosflightVehicle, Any]:
    pb, pc, pm = free_port(), free_port(), free_port()
    board = RosflightVehicle(RosflightVehicleConfig(
        board_bind=f"127.0.0.1:{pb}", companion_addr=f"127.0.0.1:{pc}",
        mocap_url=f"udpout:127.0.0.1:{pm}", dialect=board_dialect, version=version),
        Simulator(SimConfig()),
        seed=3, pad=PadConfig(motion="static"))
    cfg = RosflightLinkConfig(bind=f"127.0.0.1:{pc}", board=f"127.0.0.1:{pb}",
                              mocap=MavlinkTargetConfig(url=f"udpin:127.0.0.1:{pm}"),
                              dialect=link_dialect,  # type: ignore[arg-type]
                              reef=ReefConfig(hover_throttle=board.sim.hover_throttle))
    return RosflightLink(cfg, RealClock()), board, run_vehicle(board)


@pytest.mark.parametrize("version", ["1", "2"])
async def test_auto_dialect_recognises_1x_and_2x_boards(
        version: str, free_port: Any, run_vehicle: Any, wait: Any) -> None:
    link, board, running = await _emulated(free_port, run_vehicle, version, "auto")
    async with running:
        try:
            await link.connect()
            assert link.endpoint.version == version
            assert link.client.version_text == f"v{'2.0.1' if version == '2' else '1.3.1'}-sitl"
            assert link.rc_max_thr == pytest.approx(board.params["RC_MAX_THR"])
            await wait(lambda: board.heard_companion, 5, "companion heartbeat")
            await link.start_episode(None)
            await wait(lambda: not board.rc_control, 5, "offboard")
            await wait(lambda: not link.rc_in_control, 5, "status: offboard")
            await wait(lambda: board.counters.offboard > 20, 5, "offboard stream")
            assert board.counters.foreign == 0
            (_, _, _, thr) = board._cmd[3] if board._cmd else (0, 0, 0, math.nan)
        finally:
            await link.close()
    # the board multiplies by RC_MAX_THR: what it flies is again in motor units (~hover)
    assert thr == pytest.approx(board.sim.hover_throttle, abs=0.1)
    assert any("companion heard" in t for _, t in link.client.texts)


async def test_a_board_of_the_other_dialect_is_a_clear_error(
        free_port: Any, run_vehicle: Any) -> None:
    link, _, running = await _emulated(free_port, run_vehicle, "1", "2")
    async with running:
        with pytest.raises(LinkError, match=r'dialect = "2" but the board speaks the '
                                            r"ROSflight 1.x dialect"):
            await link.connect()
    link, _, running = await _emulated(free_port, run_vehicle, "2", "auto", "v1.3.0")
    async with running:
        with pytest.raises(LinkError, match=r"reports firmware v1.3.0 but speaks the "
                                            r"ROSflight 2.x dialect"):
            await link.connect()


def test_version_texts_name_a_generation_or_none() -> None:
    from aerolearn.links.rosflight.board import version_major

    assert [version_major(t) for t in ("v2.0.1", "1.3.1-12-gabc", " v1.0", "latest-0-ge8cf6a0f",
                                       "v3.1", "", None)] == ["2", "1", "1", None, None, None,
                                                              None]


# -- rf_sil ---------------------------------------------------------------------------------

@dataclass
class RfSil:
    """A running rf_sil and its ports."""

    proc: subprocess.Popen[bytes]
    bind: int  # the firmware's MAVLink port
    remote: int  # where it sends (the companion)
    ctl: int
    truth: int
    mirror: int

    async def ctl_cmd(self, text: str, timeout_s: float = 2.0) -> str:
        """Send one control-port command and return rf_sil's reply."""
        loop = asyncio.get_running_loop()
        reply: asyncio.Future[bytes] = loop.create_future()

        class Proto(asyncio.DatagramProtocol):
            def datagram_received(self, data: bytes, addr: Any) -> None:
                if not reply.done():
                    reply.set_result(data)

        tr, _ = await loop.create_datagram_endpoint(Proto, remote_addr=("127.0.0.1", self.ctl))
        try:
            tr.sendto(text.encode())
            return (await asyncio.wait_for(reply, timeout_s)).decode().strip()
        finally:
            tr.close()

    def link_config(self, mocap: int, **kw: Any) -> RosflightLinkConfig:
        return RosflightLinkConfig(
            bind=f"127.0.0.1:{self.remote}", board=f"127.0.0.1:{self.bind}",
            mocap=MavlinkTargetConfig(url=f"udpin:127.0.0.1:{mocap}"), dialect="2",
            reef=ReefConfig(hover_throttle=0.373), **kw)


@pytest.fixture
def rf_sil(tmp_path: Path, free_port: Any) -> Iterator[RfSil]:
    if not (SIL_DIR / "rf_sil").exists():
        pytest.skip(f"no rf_sil in {SIL_DIR} (set AEROLEARN_ROSFLIGHT_SIL)")
    ports = [free_port() for _ in range(5)]
    names = dict(zip(("board", "companion", "ctl", "truth", "mirror"), ports, strict=True))
    proc = start_rf_sil(SIL_DIR, tmp_path / "rf_mem.bin", names, tmp_path / "rf_sil.log")
    try:
        yield RfSil(proc, *ports)
    finally:
        proc.kill()
        proc.wait(timeout=5)




async def _set_up(sil: RfSil) -> Any:
    return await setup_board(sil.link_config(sil.truth), dict(SESSION_PARAMS))


@needs_sil
async def test_setup_makes_the_firmware_defaults_armable(rf_sil: RfSil, report: Any) -> None:
    first = await _set_up(rf_sil)
    again = await _set_up(rf_sil)
    changed = {name: (old, new) for name, old, new in first.changed}
    assert changed["PRIMARY_MIXER"] == (255, 2) and changed["FAILSAFE_THR"][1] == \
        pytest.approx(0.3)
    assert set(changed) == set(SESSION_PARAMS)  # every default differs from a session's
    assert first.calibrated == ["ACCEL", "BARO"] and first.errors_after == "none"
    assert first.dialect == "2" and "e8cf6a0f" in first.version
    assert again.changed == [] and again.errors_after == "none"
    report("rf_sil setup: parameters changed on a fresh board", float(len(first.changed)))


@needs_sil
async def test_rc_arm_switch_arms_and_disarms(rf_sil: RfSil, wait: Any) -> None:
    await _set_up(rf_sil)
    async with board_monitor(rf_sil.mirror) as board:
        await wait(lambda: board.status is not None and not board.status.armed, 5, "status")
        assert await rf_sil.ctl_cmd(f"ch {ARM_CH} 1") == "ok"  # override switch off:
        await wait(lambda: "RC throttle override must be active to arm" in  # refused
                   [t for _, t in board.texts], 5, "the firmware's refusal")
        assert not board.status.armed
        assert await rf_sil.ctl_cmd(f"ch {ARM_CH} 0") == "ok"
        assert await rf_sil.ctl_cmd(f"ch {OVERRIDE_CH} 1") == "ok"
        await asyncio.sleep(0.1)
        assert await rf_sil.ctl_cmd(f"ch {ARM_CH} 1") == "ok"
        await wait(lambda: board.status.armed, 5, "armed by the RC switch")
        assert await rf_sil.ctl_cmd(f"ch {ARM_CH} 0") == "ok"
        await wait(lambda: not board.status.armed, 5, "disarmed by the RC switch")


async def _take_off(sil: RfSil, bridge: MocapBridge, status: Any, wait: Any) -> None:
    """The safety pilot: override switch on, arm, hold HOVER_M with the throttle stick."""
    for cmd in (f"ch {OVERRIDE_CH} 1", f"ch {ARM_CH} 1"):
        assert await sil.ctl_cmd(cmd) == "ok"
    await wait(lambda: status() is not None and status().armed, 5, "armed by RC")
    assert await sil.ctl_cmd(f"pilot {HOVER_M}") == "ok"
    await wait(lambda: bridge.latest is not None and
               abs(bridge.latest.height_m - HOVER_M) < 0.1 and
               abs(bridge.latest.vel_ned_mps[2]) < 0.1, 20, "RC take-off to the hover")


def _bridge(sil: RfSil, mocap: int, **kw: Any) -> MocapBridge:
    return MocapBridge(MocapBridgeConfig(
        truth_bind=f"127.0.0.1:{sil.truth}", mocap_url=f"udpout:127.0.0.1:{mocap}",
        pad=PadConfig(start_ne_m=(0.0, 0.0), height_m=0.0),
        sensors=SensorConfig(mocap_pos_noise_m=0.002, mocap_vel_noise_mps=0.01), **kw))


@needs_sil
async def test_reef_holds_altitude_under_offboard_then_lands(
        rf_sil: RfSil, free_port: Any, wait: Any, report: Any) -> None:
    await _set_up(rf_sil)
    pm = free_port()
    bridge = _bridge(rf_sil, pm, latency_s=0.01, dropout_prob=0.02)
    await bridge.open()
    link = RosflightLink(rf_sil.link_config(pm), RealClock())
    try:
        await link.connect()
        await _take_off(rf_sil, bridge, lambda: link.status, wait)
        await link.start_episode(None)
        for cmd in (f"ch {OVERRIDE_CH} 0", "pilot off"):  # hand over to offboard
            await rf_sil.ctl_cmd(cmd)
        await wait(lambda: not link.rc_in_control, 5, "offboard in control")
        t0, n0 = bridge.latest.t_s if bridge.latest else 0.0, link.commands_sent
        await asyncio.sleep(2.0)  # settle
        hold_m = link.reef.alt_sp_m or math.nan
        p0, errs = bridge.latest.pos_ned_m if bridge.latest else (0, 0, 0), []
        for _ in range(400):  # 8 s of hover
            link.send(HOLD)
            errs.append(bridge.latest.height_m - hold_m if bridge.latest else math.nan)
            await asyncio.sleep(0.02)
        drift = math.dist(bridge.latest.pos_ned_m if bridge.latest else (9, 9, 9), p0)
        rate = (link.commands_sent - n0) / ((bridge.latest.t_s if bridge.latest else 0) - t0)
        assert not link.rc_in_control and link.rc_takeovers == 0
        landing = asyncio.create_task(link.end_episode())
        await wait(lambda: (s := link.latest_vehicle()) is not None and s.landed, 30, "landed")
        rest = link.latest_vehicle()
        rest_truth = bridge.latest.height_m if bridge.latest else math.nan
        await rf_sil.ctl_cmd(f"ch {ARM_CH} 0")  # the safety pilot disarms after touchdown
        await asyncio.wait_for(landing, 15)
    finally:
        await link.close()
        bridge.close()
    mean = sum(errs) / len(errs)
    rms = math.sqrt(sum(e * e for e in errs) / len(errs))
    assert abs(mean) < 0.1 and rms < 0.15 and drift < 0.5
    assert 50.0 <= rate <= 110.0  # offboard_rate_hz 100, not one per 400 Hz attitude
    assert link.rc_max_thr == pytest.approx(0.7)
    (out,) = bridge.outcomes
    assert out.landed and out.touchdown_speed_mps < 0.6
    # at rest the sonar reads below its 0.25 m floor: the altitude is mocap's (CG 0.12 m)
    assert rest is not None and rest.altitude_m == pytest.approx(rest_truth, abs=0.02)
    assert rest.altitude_m < 0.2
    report("rf_sil REEF hover altitude error mean m", mean)
    report("rf_sil REEF hover altitude error rms m", rms)
    report("rf_sil REEF hover drift m (8 s)", drift)
    report("rf_sil offboard rate Hz", rate)
    report("rf_sil landing r_m (mocap truth)", out.r_m)
    report("rf_sil touchdown speed m/s", out.touchdown_speed_mps)


LINK_PROCESS = """
import asyncio, sys
from aerolearn.core.clock import RealClock
from aerolearn.core.types import HOLD
from aerolearn.control.reef import ReefConfig
from aerolearn.links.mavlink_target import MavlinkTargetConfig
from aerolearn.links.rosflight_link import RosflightLink, RosflightLinkConfig
bind, board, mocap = sys.argv[1:4]
async def main():
    link = RosflightLink(RosflightLinkConfig(bind=bind, board=board, dialect="2",
        mocap=MavlinkTargetConfig(url="udpin:" + mocap), reef=ReefConfig(hover_throttle=0.373)),
        RealClock())
    await link.connect()
    await link.start_episode(None)
    print("offboard", flush=True)
    while True:
        link.send(HOLD)
        await asyncio.sleep(0.02)
asyncio.run(main())
"""


@needs_sil
async def test_rc_takes_over_when_the_link_process_is_killed(
        rf_sil: RfSil, free_port: Any, wait: Any, report: Any) -> None:
    await _set_up(rf_sil)
    pm = free_port()
    bridge = _bridge(rf_sil, pm, latency_s=0.0)
    await bridge.open()
    proc = None
    try:
        async with board_monitor(rf_sil.mirror) as board:
            # the pilot keeps holding HOVER_M on RC
            await _take_off(rf_sil, bridge, lambda: board.status, wait)
            proc = await asyncio.create_subprocess_exec(
                sys.executable, "-c", LINK_PROCESS, f"127.0.0.1:{rf_sil.remote}",
                f"127.0.0.1:{rf_sil.bind}", f"127.0.0.1:{pm}", stdout=subprocess.PIPE,
                env={**os.environ, "PYTHONPATH": str(ROOT)})
            assert proc.stdout is not None
            assert await asyncio.wait_for(proc.stdout.readline(), 30) == b"offboard\n"
            await rf_sil.ctl_cmd(f"ch {OVERRIDE_CH} 0")
            await wait(lambda: board.status.rc_override == 0 and board.status.offboard, 5,
                       "offboard in control")
            await asyncio.sleep(2.0)
            loop = asyncio.get_running_loop()
            proc.send_signal(signal.SIGKILL)
            t_kill = loop.time()
            await wait(lambda: board.status.rc_override != 0, 5, "RC takeover")
            takeover = loop.time() - t_kill
            await asyncio.sleep(1.0)
            height = bridge.latest.height_m if bridge.latest else math.nan
    finally:
        if proc is not None and proc.returncode is None:
            proc.kill()
        if proc is not None:
            await proc.wait()
        bridge.close()
    assert takeover < 1.0  # OFFBOARD_TIMEOUT 100 ms; the status arrives at 10 Hz
    assert height > 1.0  # the RC safety pilot holds the vehicle
    report("rf_sil RC takeover after kill -9 of the link s (status 10 Hz)", takeover)


# -- the setup command's bad input (no board needed) ----------------------------------------

def test_setup_command_refuses_bad_input_in_one_line(
        tmp_path: Path, free_port: Any, capsys: pytest.CaptureFixture[str]) -> None:
    from aerolearn.cli import main

    silent = tmp_path / "silent.toml"
    silent.write_text(f'[link]\ntype = "rosflight"\nbind = "127.0.0.1:{free_port()}"\n'
                      f'board = "127.0.0.1:{free_port()}"\nconnect_timeout_s = 0.3\n')
    cases = [(["--config", str(ROOT / "configs" / "px4.toml")], "link.type"),
             (["--config", str(silent), "--set", "RC_MAX_THR"], "--set"),
             (["--config", str(silent), "--set", "RC_MAX_THR=abc"], "--set"),
             (["--config", str(silent)], "no ROSflight board status")]
    for args, needle in cases:
        assert main(["rosflight", "setup", *args]) == 2
        err = capsys.readouterr().err
        assert needle in err and err.count("\n") == 1 and "Traceback" not in err


def test_the_rf_sil_session_config_loads_as_a_whole_daemon_config() -> None:
    from aerolearn.daemon.settings import load_settings

    cfg = load_settings(ROOT / "configs" / "rosflight-sil.toml")
    link = cfg.link
    assert isinstance(link, RosflightLinkConfig)
    assert (link.dialect, link.attach_timeout_s > 0, link.fly_to_start) == ("2", True, True)
    assert link.reef.hover_throttle == pytest.approx(0.373)  # rf_sil's motor command at hover
    assert cfg.gamepad.type == "sim_pilot" and cfg.session.demos == 10
