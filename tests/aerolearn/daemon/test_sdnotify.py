"""systemd notify protocol: READY then WATCHDOG from the tick loop; a stalled loop starves
the watchdog (modelled by watchdog_fire_time), a healthy one does not.

The service manager's side is a real unix datagram socket bound by the test, passed to the
daemon in $NOTIFY_SOCKET exactly as systemd does."""

from __future__ import annotations

import asyncio
import socket
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import pytest

from aerolearn.core.types import EpisodeKind, StartPose
from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.sdnotify import (
    Notifier,
    socket_address,
    watchdog_fire_time,
    watchdog_interval_s,
)
from aerolearn.daemon.service import Daemon, EpisodeSpec
from aerolearn.daemon.settings import AppConfig, load_settings
from sitl.world.pad import PadConfig

START = StartPose(north_m=2.0, east_m=1.0, altitude_m=1.5, yaw_rad=0.3)
WATCHDOG_S = 4.0  # generous: the healthy run pings every 2 s of wall time


@dataclass
class Manager:
    """The service manager's end: a bound datagram socket and what arrived, with wall time."""

    path: str
    messages: list[tuple[float, str]] = field(default_factory=list)
    stop: threading.Event = field(default_factory=threading.Event)

    def times(self, key: str) -> list[float]:
        return [t for t, m in self.messages if key in m.split("\n")]


@pytest.fixture
def manager(monkeypatch: pytest.MonkeyPatch) -> Iterator[Manager]:
    folder = tempfile.mkdtemp(prefix="sdn", dir="/tmp")  # unix socket paths are short
    mgr = Manager(path=f"{folder}/notify")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(mgr.path)
    sock.settimeout(0.05)

    def receive() -> None:  # a thread: its clock keeps running while the loop is stalled
        while not mgr.stop.is_set():
            try:
                data = sock.recv(4096)
            except TimeoutError:
                continue
            mgr.messages.append((time.monotonic(), data.decode()))

    th = threading.Thread(target=receive, daemon=True)
    th.start()
    monkeypatch.setenv("NOTIFY_SOCKET", mgr.path)
    monkeypatch.setenv("WATCHDOG_USEC", str(int(WATCHDOG_S * 1e6)))
    try:
        yield mgr
    finally:
        mgr.stop.set()
        th.join(timeout=2.0)
        sock.close()
        Path(mgr.path).unlink(missing_ok=True)
        Path(folder).rmdir()


def _cfg(tmp_path: Path) -> AppConfig:
    cfg = load_settings("configs/sitl.toml")
    link = replace(cfg.link, sim=replace(cfg.link.sim, max_episode_s=3.0))
    return replace(cfg, link=link, run=replace(cfg.run, data_dir=str(tmp_path)))


async def _session(d: Daemon, idle_s: float) -> None:
    spec = EpisodeSpec(EpisodeKind.AUTONOMOUS, START, seed=1, phase="t", pad=PadConfig(),
                       controller="pid")
    await d.fly_episode(spec)
    await asyncio.sleep(idle_s)  # between episodes the idle tick loop still feeds it


async def test_ready_then_watchdog_pings_and_no_fire(tmp_path: Path, manager: Manager) -> None:
    async with open_daemon(_cfg(tmp_path)) as d:
        assert d.notifier.interval_s == WATCHDOG_S
        await d.run(lambda dd: _session(dd, idle_s=4.5))
    time.sleep(0.2)  # let the receiver drain the last datagrams
    ready, pings = manager.times("READY=1"), manager.times("WATCHDOG=1")
    stopping = manager.times("STOPPING=1")
    assert len(ready) == 1
    assert manager.messages[0][1].startswith("READY=1")  # READY before any ping
    assert len(pings) >= 3
    assert manager.messages[-1][1] == "STOPPING=1"  # systemd disarms the watchdog here
    gaps = [b - a for a, b in zip([ready[0], *pings], [*pings, stopping[0]], strict=True)]
    print(f"pings {len(pings)}, gaps {[round(g, 2) for g in gaps]} s of {WATCHDOG_S} s")
    assert watchdog_fire_time(ready[0], pings, stopping[0], WATCHDOG_S) is None


async def test_stalled_tick_loop_starves_the_watchdog(tmp_path: Path, manager: Manager) -> None:
    stall: list[float] = []

    def block_once(d: Daemon, sample: object) -> None:  # a hung tick: blocks the loop
        if d.counters.ticks == 20 and not stall:
            stall.append(time.monotonic())
            time.sleep(WATCHDOG_S + 3.0)
            stall.append(time.monotonic())

    async with open_daemon(_cfg(tmp_path)) as d:
        d.on_tick = block_once
        await d.run(lambda dd: _session(dd, idle_s=0.0))
    time.sleep(0.2)
    ready, pings = manager.times("READY=1"), manager.times("WATCHDOG=1")
    assert len(stall) == 2 and len(ready) == 1
    assert not [p for p in pings if stall[0] < p < stall[1]]  # nothing while it hung
    stopping = manager.times("STOPPING=1")
    fired = watchdog_fire_time(ready[0], pings, stopping[0], WATCHDOG_S)
    if fired is not None:
        print(f"stall {stall[1] - stall[0]:.2f} s; fired {fired - stall[0]:.2f} s into it")
    assert fired is not None and stall[0] < fired < stall[1]


def test_fire_rule() -> None:
    assert watchdog_fire_time(None, [], 100.0, 1.0) is None  # never READY: no watchdog
    assert watchdog_fire_time(0.0, [0.5, 1.2, 2.0], 2.5, 1.0) is None
    assert watchdog_fire_time(0.0, [0.5, 2.0], 2.5, 1.0) == 1.5  # gap 0.5 → 2.0
    assert watchdog_fire_time(0.0, [0.5], 3.0, 1.0) == 1.5  # silence to the end
    assert watchdog_fire_time(10.0, [], 10.8, 1.0) is None


def test_environment_parsing(monkeypatch: pytest.MonkeyPatch) -> None:
    assert socket_address("@systemd/notify") == b"\0systemd/notify"
    assert socket_address("/run/systemd/notify") == "/run/systemd/notify"
    assert socket_address("") is None and socket_address("vsock:2:1") is None
    assert watchdog_interval_s({"WATCHDOG_USEC": "3000000"}) == 3.0
    assert watchdog_interval_s({"WATCHDOG_USEC": "3000000", "WATCHDOG_PID": "1"}) is None
    assert watchdog_interval_s({"WATCHDOG_USEC": "x"}) is None
    off = Notifier.from_env({})
    assert not off.enabled and not off.send("READY=1")
    assert off.until_next_ping_s() is None  # off systemd an idle loop just waits


def test_ping_rate_limit_and_vanished_manager(tmp_path: Path) -> None:
    """Pings at most every half interval; a manager gone mid-run drops messages, no error."""
    now = [0.0]
    folder = tempfile.mkdtemp(prefix="sdn", dir="/tmp")
    path = f"{folder}/n"
    rx = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    rx.bind(path)
    rx.settimeout(0.5)
    n = Notifier(path, interval_s=1.0, monotonic=lambda: now[0])
    try:
        for t in (0.0, 0.2, 0.49, 0.5, 0.7, 1.0):
            now[0] = t
            n.ping()
        assert [rx.recv(64) for _ in range(3)] == [b"WATCHDOG=1"] * 3  # at 0, 0.5, 1.0
        now[0] = 1.3
        assert n.until_next_ping_s() == pytest.approx(0.2)  # an idle loop sleeps this long
        assert n.sent == 3
        rx.close()
        Path(path).unlink()
        now[0] = 2.0
        n.ping()
        assert n.dropped == 1
    finally:
        n.close()
        rx.close()
        Path(path).unlink(missing_ok=True)
        Path(folder).rmdir()
