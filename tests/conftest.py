"""Test-wide environment (headless pygame, one BLAS/torch thread) and the shared helpers of
the networked tests (link end-to-end and SITL endpoint): free UDP ports, a fault-injecting
UDP proxy, a pad-seeking test controller, and running an asyncio vehicle for a test.

Every test picks its own free loopback ports (never the well-known 14540/14550/...), so
these tests do not clash with each other or with anything else on the machine.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import random
import socket
import sys
from collections.abc import AsyncIterator, Callable, Iterator
from typing import Any

import pytest

from aerolearn.core.types import VelocityCommand
from sitl.endpoints import px4_sih as _px4_sih

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("GPIOZERO_PIN_FACTORY", "mock")


# test modules ``import px4_sih`` (tests/ is not on sys.path under --import-mode=importlib)
px4_sih_mod = sys.modules.setdefault("px4_sih", _px4_sih)


@pytest.fixture
def px4_sih() -> Iterator[Callable[..., Any]]:
    """Factory: ``px4_sih(COM_OBL_RC_ACT=4, ...)`` starts a real PX4 SIH (``run-sih --wait``
    on a free instance 1-9 with free offboard/GCS/truth ports, never 14540/14550) and
    returns its :class:`px4_sih.Sih`; every one started is stopped with ``stop-sih`` after
    the test. Skips, with one line, where ../shared/px4-sitl ($AEROLEARN_PX4_SITL) is absent."""
    if px4_sih_mod.sitl_dir() is None:
        pytest.skip(px4_sih_mod.skip_reason())
    started: list[Any] = []

    def start(**params: float) -> Any:
        sih = px4_sih_mod.start_sih(params)
        started.append(sih)
        return sih

    try:
        yield start
    finally:
        for sih in started:
            px4_sih_mod.stop_sih(sih)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def free_port() -> Callable[[], int]:
    """A function returning an unused loopback UDP port each call."""
    used: set[int] = set()

    def pick() -> int:
        while True:
            p = _free_udp_port()
            if p not in used:
                used.add(p)
                return p

    return pick


class _Side(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: Callable[[bytes, tuple[str, int]], None]) -> None:
        self.on_datagram = on_datagram
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:
        return None


class UdpFaultProxy:
    """UDP man-in-the-middle with packet loss, added latency, and a cut switch.

    ``front_port`` is where the vehicle sends; packets go on from ``back_port`` to
    ``target_port`` (the client), and the client's replies come back the same way.
    Loss and latency apply to each direction independently (seeded).
    """

    def __init__(self, target_port: int, *, loss: float = 0.0, latency_s: float = 0.0,
                 seed: int = 0) -> None:
        self.target = ("127.0.0.1", target_port)
        self.loss, self.latency_s = loss, latency_s
        self.cut = False
        self.rng = random.Random(seed)
        self.forwarded = self.dropped = 0
        self._vehicle_addr: tuple[str, int] | None = None
        self._front = _Side(self._from_vehicle)
        self._back = _Side(self._from_client)

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        await loop.create_datagram_endpoint(lambda: self._front, local_addr=("127.0.0.1", 0))
        await loop.create_datagram_endpoint(lambda: self._back, local_addr=("127.0.0.1", 0))

    @property
    def front_port(self) -> int:
        assert self._front.transport is not None
        return int(self._front.transport.get_extra_info("sockname")[1])

    @property
    def back_port(self) -> int:
        assert self._back.transport is not None
        return int(self._back.transport.get_extra_info("sockname")[1])

    def close(self) -> None:
        for side in (self._front, self._back):
            if side.transport is not None:
                side.transport.close()

    def _from_vehicle(self, data: bytes, addr: tuple[str, int]) -> None:
        self._vehicle_addr = addr
        self._forward(self._back, data, self.target)

    def _from_client(self, data: bytes, addr: tuple[str, int]) -> None:
        if self._vehicle_addr is not None:
            self._forward(self._front, data, self._vehicle_addr)

    def _forward(self, side: _Side, data: bytes, dest: tuple[str, int]) -> None:
        if self.cut or self.rng.random() < self.loss:
            self.dropped += 1
            return
        self.forwarded += 1

        def send() -> None:
            if side.transport is not None and not side.transport.is_closing():
                side.transport.sendto(data, dest)

        if self.latency_s > 0:
            asyncio.get_running_loop().call_later(self.latency_s, send)
        else:
            send()


@pytest.fixture
async def fault_proxy() -> AsyncIterator[Callable[..., Any]]:
    """Factory: ``await fault_proxy(target_port, loss=, latency_s=)`` → a started proxy."""
    proxies: list[UdpFaultProxy] = []

    async def make(target_port: int, **kw: Any) -> UdpFaultProxy:
        p = UdpFaultProxy(target_port, **kw)
        await p.start()
        proxies.append(p)
        return p

    yield make
    for p in proxies:
        p.close()


@contextlib.asynccontextmanager
async def running(vehicle: Any) -> AsyncIterator[Any]:
    """Run ``vehicle.run()`` as a task for the block; cancelled and awaited on exit."""
    task = asyncio.create_task(vehicle.run(), name="test-vehicle")
    try:
        await asyncio.sleep(0)
        yield vehicle
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


@pytest.fixture
def run_vehicle() -> Callable[[Any], Any]:
    return running


@contextlib.asynccontextmanager
async def connected(link: Any) -> AsyncIterator[Any]:
    """``link`` connected, with its ``run()`` task for the block; closed on exit."""
    try:
        await link.connect()
        async with running(link):
            yield link
    finally:
        await link.close()


@pytest.fixture
def run_link() -> Callable[[Any], Any]:
    return connected


def pad_seek(rel: tuple[float, float, float] | None, *, gain: float = 0.8,
             vmax: float = 0.6, align_m: float = 0.12, descend_mps: float = 0.35
             ) -> VelocityCommand:
    """Test controller: velocity ∝ pad offset (heading frame); descend when aligned."""
    if rel is None:
        return VelocityCommand()
    x, y, _ = rel
    f = max(-vmax, min(vmax, gain * x))
    r = max(-vmax, min(vmax, gain * y))
    down = descend_mps if math.hypot(x, y) < align_m else 0.0
    return VelocityCommand(f, r, down, 0.0)


@pytest.fixture
def seek() -> Callable[..., VelocityCommand]:
    return pad_seek


async def wait_until(cond: Callable[[], bool], timeout_s: float, what: str) -> None:
    """Poll ``cond`` every 10 ms; fail the test (not hang) after ``timeout_s`` of wall time."""
    try:
        async with asyncio.timeout(timeout_s):
            while not cond():
                await asyncio.sleep(0.01)
    except TimeoutError:
        pytest.fail(f"timed out after {timeout_s} s waiting for {what}")


@pytest.fixture(scope="session")
def wait() -> Callable[..., Any]:
    """:func:`wait_until` (a plain function: session scope, so module fixtures can use it)."""
    return wait_until


def js_exponential(u: float | None) -> str:
    """What JavaScript's ``u.toExponential(2)`` prints (the ground-station page's fmtU)."""
    if u is None:
        return "n/a"
    mantissa, exp = f"{u:.2e}".split("e")
    return f"{mantissa}e{'+' if int(exp) >= 0 else '-'}{abs(int(exp))}"


@pytest.fixture(scope="session")
def js_exp() -> Callable[[float | None], str]:
    return js_exponential


_FIGURES: list[tuple[str, float]] = []


@pytest.fixture
def report(record_property: Any) -> Callable[[str, float], None]:
    """Record a measured figure: shown in the terminal summary and the JUnit properties."""

    def add(name: str, value: float) -> None:
        _FIGURES.append((name, value))
        record_property(name, value)

    return add


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if _FIGURES:
        terminalreporter.section("link figures (vehicle time)")
        for name, value in _FIGURES:
            terminalreporter.write_line(f"{name:50s} {value:.4f}")
