"""MavsdkLink against a real PX4 (SITL with SIH physics, ../shared/px4-sitl).

Each test starts its own PX4 (``px4_sih`` fixture: free instance and ports) and runs in
wall time, bounded. Timing figures are read in PX4's time (``time_boot_ms`` of its own
messages, seen by a separate pymavlink observer on the GCS port), not the test's clock.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from aerolearn.core.clock import RealClock
from aerolearn.core.errors import LinkError
from aerolearn.core.types import StartPose, VelocityCommand
from aerolearn.links.mavsdk_link import MavsdkLink, MavsdkLinkConfig

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[3]
CLIENT = Path(__file__).with_name("px4_client.py")
START = StartPose(0.0, 0.0, 2.0, 0.0)
# PX4 custom_mode (main << 16 | sub << 24) of the modes the tests expect
OFFBOARD, HOLD, LAND, RTL = 0x00060000, 0x03040000, 0x06040000, 0x05040000
MODE_OF_OBL_ACT = {3: RTL, 4: LAND, 5: HOLD}  # COM_OBL_RC_ACT -> the mode PX4 enters


def link_for(url: str, **kw: Any) -> MavsdkLink:
    cfg = MavsdkLinkConfig(url=url, fly_to_start=False, failsafe_params={"COM_OBL_RC_ACT": 4},
                           set_failsafe_params=True, **kw)
    return MavsdkLink(cfg, RealClock())


async def descend_until_done(link: MavsdkLink, timeout_s: float = 40.0) -> float:
    """Descend at 0.5 m/s (like a landing policy) until the link says the episode is over;
    returns the altitude at that moment."""
    async with asyncio.timeout(timeout_s):
        while not link.episode_done:
            link.send(VelocityCommand(0.0, 0.0, 0.5, 0.0))
            await asyncio.sleep(0.02)
    v = link.latest_vehicle()
    assert v is not None
    return v.altitude_m


async def velocity_step(link: MavsdkLink, speed_mps: float, duration_s: float
                        ) -> list[tuple[float, float]]:
    """After 2 s of zero velocity (settle), command ``speed_mps`` forward for
    ``duration_s``; returns (telemetry time since the step, forward speed) samples."""
    t_end = time.monotonic() + 2.0
    while time.monotonic() < t_end:
        link.send(VelocityCommand())
        await asyncio.sleep(0.02)
    out: list[tuple[float, float]] = []
    t0 = link.clock.now()
    while link.clock.now() - t0 < duration_s:
        link.send(VelocityCommand(speed_mps, 0.0, 0.0, 0.0))
        v = link.latest_vehicle()
        assert v is not None
        fwd = v.vel_ned_mps[0] * math.cos(v.yaw_rad) + v.vel_ned_mps[1] * math.sin(v.yaw_rad)
        if not out or v.t_s - t0 > out[-1][0]:
            out.append((v.t_s - t0, fwd))
        await asyncio.sleep(0.02)
    return out


async def test_two_consecutive_episodes_land_disarm_rearm(px4_sih: Any, run_link: Any,
                                                        wait: Any, report: Any) -> None:
    """Episode 1 (with a 1 m/s body-velocity step), LAND below land_below_m, PX4's own
    disarm; PX4 is then back in OFFBOARD (where it refuses ARM), and episode 2 must arm
    (HOLD first), take off and fly offboard again."""
    sih = px4_sih()
    link = link_for(sih.url)
    async with run_link(link):
        assert "COM_OBL_RC_ACT=4 (Land)" in link.failsafe_report
        assert "offboard loss -> Land" in link.failsafe_report
        for episode in (1, 2):
            await link.start_episode(START)
            await wait(lambda: link.flight_mode == "OFFBOARD", 3.0, "OFFBOARD (1 Hz HEARTBEAT)")
            assert link.in_air and link.tel.armed
            if episode == 1:
                step = await velocity_step(link, 1.0, 3.0)
                for t_s in (1.0, 2.0, 3.0):
                    speed = min(step, key=lambda p: abs(p[0] - t_s))[1]
                    report(f"px4 sih: forward speed {t_s:.0f} s after a 1 m/s step", speed)
                assert step[-1][1] > 0.5  # it does follow the command
            alt = await descend_until_done(link)
            assert alt <= link.cfg.land_below_m + 0.05
            await link.end_episode()
            assert link.tel.on_ground and not link.tel.armed
            report(f"px4 sih: episode {episode} end altitude m", alt)
        assert link.refused_arms == 0  # the second arm went through first time


async def test_a_landing_that_overruns_is_a_link_error_then_the_configured_hold(
        px4_sih: Any, run_link: Any, wait: Any) -> None:
    """land_timeout_s far too short for PX4's LAND: end_episode raises a LinkError (the
    daemon records a failed episode) after switching PX4 to HOLD (on_land_timeout)."""
    sih = px4_sih()
    link = link_for(sih.url, land_timeout_s=1.0, on_land_timeout="hold")
    async with run_link(link):
        await link.start_episode(START)
        with pytest.raises(LinkError, match="PX4 reported no landing within 1.0 s"):
            await link.end_episode()
        await wait(lambda: link.flight_mode == "HOLD", 3.0, "HOLD after the land timeout")
        assert link.in_air and link.tel.armed


async def test_a_refused_arm_is_a_link_error_with_px4s_reason(px4_sih: Any, run_link: Any,
                                                              wait: Any) -> None:
    """PX4 set to require arm authorisation (no authoriser runs): the link retries once
    after HOLD, then raises a LinkError carrying what PX4 said, and stays connected."""
    sih = px4_sih(COM_ARM_AUTH_REQ=1)
    link = link_for(sih.url)
    async with run_link(link):
        with pytest.raises(LinkError, match="arm refused") as err:
            await link.start_episode(START)
        assert link.refused_arms == 2  # the first try and the one retry after HOLD
        reason = str(err.value).split("arm refused: ", 1)[1]
        assert reason and "COMMAND_DENIED" not in reason  # PX4's words, not MAVSDK's code
        assert not link.tel.armed
        await wait(lambda: link.flight_mode == "HOLD", 3.0, "HOLD (1 Hz HEARTBEAT)")


@dataclass
class Observer:
    """pymavlink on PX4's GCS port (a thread): HEARTBEAT modes (1 Hz; PX4 refuses a
    faster HEARTBEAT) and EXTENDED_SYS_STATE landed states (asked for at 20 Hz), each with
    PX4's time (the newest ``time_boot_ms`` seen, 50 Hz messages)."""

    port: int
    t_boot_s: float = math.nan  # newest time_boot_ms seen, s
    modes: list[tuple[float, int, bool]] = field(default_factory=list)  # (t_boot_s, mode, armed)
    landed: list[tuple[float, int]] = field(default_factory=list)  # (t_boot_s, landed_state)
    stop: threading.Event = field(default_factory=threading.Event)

    def run(self) -> None:
        from pymavlink import mavutil

        m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}", source_system=250)
        asked = False
        while not self.stop.is_set():
            msg = m.recv_match(blocking=True, timeout=0.1)
            if msg is None:
                continue
            kind = msg.get_type()
            if hasattr(msg, "time_boot_ms"):
                self.t_boot_s = msg.time_boot_ms / 1000.0
            if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                armed = bool(msg.base_mode & 128)
                self.modes.append((self.t_boot_s, msg.custom_mode, armed))
                if not asked:  # EXTENDED_SYS_STATE (id 245) at 20 Hz
                    m.mav.command_long_send(msg.get_srcSystem(), 1, 511, 0, 245, 50000,
                                            0, 0, 0, 0, 0)
                    asked = True
            elif kind == "EXTENDED_SYS_STATE":
                self.landed.append((self.t_boot_s, msg.landed_state))
        m.close()

    def first_after(self, t_s: float, pred: Any) -> tuple[float, int, bool] | None:
        return next((e for e in self.modes if e[0] >= t_s and pred(e)), None)

    def landing_after(self, t_s: float) -> float | None:
        """PX4 time of the first landed state LANDING (4) at or after ``t_s``."""
        return next((t for t, s in self.landed if t >= t_s and s == 4), None)


@contextlib.contextmanager
def client(url: str, forward_mps: float, *extra: str) -> Iterator[subprocess.Popen[str]]:
    """tests/aerolearn/links/px4_client.py as a process; killed (if still running) after."""
    yield from _process([sys.executable, str(CLIENT), url, str(forward_mps), *extra])


@contextlib.contextmanager
def daemon_cli(config: Path, data_dir: Path) -> Iterator[subprocess.Popen[str]]:
    """``aerolearn run --config CONFIG`` as a process; killed (if still running) after."""
    yield from _process([sys.executable, "-m", "aerolearn.cli", "run", "--config",
                         str(config), "--data-dir", str(data_dir)])


def _process(cmd: list[str]) -> Iterator[subprocess.Popen[str]]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)
        assert proc.stdout is not None
        proc.stdout.close()


def wait_line(proc: subprocess.Popen[str], word: str, timeout_s: float) -> list[str]:
    """Lines of ``proc`` up to one starting with ``word`` (fails after ``timeout_s``)."""
    lines: list[str] = []
    timer = threading.Timer(timeout_s, proc.kill)
    timer.start()
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line.rstrip())
            if line.startswith(word):
                return lines
    finally:
        timer.cancel()
    pytest.fail(f"client never printed {word} within {timeout_s} s: {lines[-10:]}")


def wait_obs(cond: Any, timeout_s: float, what: str) -> Any:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if (r := cond()) is not None:
            return r
        time.sleep(0.05)
    pytest.fail(f"timed out after {timeout_s} s waiting for {what}")


@pytest.fixture
def observed(px4_sih: Any) -> Any:
    """A PX4 SIH with its default failsafe parameters and an observer on its GCS port."""
    sih = px4_sih()
    obs = Observer(sih.gcs_port)
    th = threading.Thread(target=obs.run, daemon=True)
    th.start()
    try:
        yield sih, obs
    finally:
        obs.stop.set()
        th.join(5)


def test_kill_9_mid_offboard_engages_the_shipped_failsafe(observed: Any, report: Any) -> None:
    """A client with configs/px4.toml's [link] (which sets COM_OBL_RC_ACT on connect)
    streams 0.5 m/s forward in offboard and is killed with -9: PX4 keeps the last setpoint
    for COM_OF_LOSS_T, then within 0.5 s enters the mode the shipped config names (Land),
    lands and disarms by itself."""
    sih, obs = observed
    with client(sih.url, 0.5) as proc:
        lines = wait_line(proc, "FLYING", 120)
        report_line = next(x for x in lines if x.startswith("FAILSAFE"))
        assert "COM_OBL_RC_ACT=4 (Land)" in report_line and "set COM_OBL_RC_ACT" in report_line
        time.sleep(1.5)
        t_kill = obs.t_boot_s
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    loss_t = 1.0  # the shipped COM_OF_LOSS_T (configs/px4.toml checks it)
    changed = wait_obs(lambda: obs.first_after(t_kill, lambda e: e[1] != OFFBOARD), 10,
                       "PX4 leaving OFFBOARD after the kill")
    assert changed[1] == MODE_OF_OBL_ACT[4], f"mode {changed[1]:#x}, wanted LAND"
    t_landing = obs.landing_after(t_kill)  # the LAND failsafe, to within 50 ms
    assert t_landing is not None and t_landing <= changed[0]
    delay = t_landing - t_kill
    report("px4 sih kill -9: Land failsafe after the kill s (PX4 time)", delay)
    assert loss_t - 0.15 <= delay <= loss_t + 0.5
    wait_obs(lambda: obs.first_after(changed[0], lambda e: not e[2]), 40,
             "PX4 landing and disarming after the failsafe")


def flying_steady(obs: Observer) -> Any:
    """The newest HEARTBEAT if PX4 is armed and in the air in OFFBOARD or HOLD."""
    if not obs.modes or not obs.landed or obs.landed[-1][1] != 2:  # 2: IN_AIR
        return None
    t, mode, armed = obs.modes[-1]
    return (t, mode, armed) if armed and mode in (OFFBOARD, HOLD) else None


def daemon_config(tmp_path: Path, url: str, extra: str = "") -> Path:
    """configs/px4.toml for ``url``, with a scripted pad that never moves (the daemon then
    holds in offboard), no real-time priority (a shared machine), no fly-to-start."""
    text = (ROOT / "configs" / "px4.toml").read_text()
    for old, new in (('url = "udpin://127.0.0.1:14540"', f'url = "{url}"'),
                     ("realtime_priority = 20", "realtime_priority = 0"),
                     ("fly_to_start = true", "fly_to_start = false")):
        assert old in text
        text = text.replace(old, new)
    config = tmp_path / "px4-test.toml"
    pygame = '[gamepad]\ntype = "pygame"'
    assert pygame in text  # as shipped: the operator's pad; here a scripted one
    text = text.replace(pygame, '[gamepad]\ntype = "scripted"')
    config.write_text(text + '\n[session]\nlive_status = false\n' + extra)
    return config


def test_kill_9_of_the_daemon_mid_offboard_lands_px4(observed: Any, tmp_path: Path,
                                                     report: Any) -> None:
    """``aerolearn run`` (configs/px4.toml) flying its first episode in OFFBOARD (no pad
    camera here, so the pad is not required: the daemon streams zero velocity) is killed
    with -9: PX4's failsafe engages within COM_OF_LOSS_T + 0.5 s and lands (the shipped
    COM_OBL_RC_ACT = 4, set by the daemon at connect)."""
    sih, obs = observed
    config = daemon_config(tmp_path, sih.url, "\n[telemetry]\nrequire_target = false\n")
    with daemon_cli(config, tmp_path / "data") as proc:
        wait_obs(lambda: (e := flying_steady(obs)) and e[1] == OFFBOARD or None, 150,
                 "the daemon's first episode in OFFBOARD")
        time.sleep(1.0)
        assert obs.modes[-1][1] == OFFBOARD  # still offboard: the daemon is in control
        t_kill = obs.t_boot_s
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    t_landing = wait_obs(lambda: obs.landing_after(t_kill), 10, "PX4's Land failsafe")
    report("px4 sih daemon kill -9: Land failsafe after the kill s (PX4 time)",
           t_landing - t_kill)
    assert 1.0 - 0.15 <= t_landing - t_kill <= 1.0 + 0.5
    land = wait_obs(lambda: obs.first_after(t_kill, lambda e: e[1] == LAND), 5, "LAND mode")
    wait_obs(lambda: obs.first_after(land[0], lambda e: not e[2]), 40,
             "PX4 landing and disarming after the daemon died")


def test_sigint_to_the_daemon_in_the_air_lands_and_exits_130(observed: Any,
                                                              tmp_path: Path) -> None:
    """``aerolearn run`` with configs/px4.toml (url, a scripted pad that never moves, no
    real-time priority on this shared machine) against PX4: once the first episode flies,
    SIGINT → the daemon lands the vehicle (on_shutdown = "land"), exits 130, and PX4 lands
    and disarms. (No pad camera here, so the daemon holds in the air, as it should.)"""
    sih, obs = observed
    config = daemon_config(tmp_path, sih.url)
    with daemon_cli(config, tmp_path / "data") as proc:
        wait_obs(lambda: flying_steady(obs), 150, "the daemon's first episode in the air")
        time.sleep(1.0)
        t_int = obs.t_boot_s
        proc.send_signal(signal.SIGINT)
        lines = wait_line(proc, "aerolearn: stopped by signal", 30)
        assert proc.wait(15) == 130
    assert any("exiting with the vehicle armed in the air: land" in x for x in lines)
    assert not any("Traceback" in x for x in lines)
    landing = wait_obs(lambda: obs.first_after(t_int, lambda e: e[1] == LAND), 5,
                       "PX4 in LAND after SIGINT")
    wait_obs(lambda: obs.first_after(landing[0], lambda e: not e[2]), 40,
             "PX4 landing and disarming after SIGINT")


def test_sigint_with_on_shutdown_hold_leaves_px4_holding(observed: Any) -> None:
    """The link's other exit action: on_shutdown = "hold" → PX4 holds in the air (armed)
    after the client exits 130, instead of flying on or landing."""
    sih, obs = observed
    with client(sih.url, 0.0, "hold") as proc:
        wait_line(proc, "FLYING", 120)
        time.sleep(0.5)
        t_int = obs.t_boot_s
        proc.send_signal(signal.SIGINT)
        lines = wait_line(proc, "SHUTDOWN", 20)
        assert lines[-1] == "SHUTDOWN hold"
        assert proc.wait(15) == 130
    held = wait_obs(lambda: obs.first_after(t_int, lambda e: e[1] == HOLD), 5,
                    "PX4 in HOLD after SIGINT")
    time.sleep(2.0)  # still holding, armed, a while after the client is gone
    assert obs.modes[-1][1] == HOLD and obs.modes[-1][2] and obs.modes[-1][0] > held[0]
