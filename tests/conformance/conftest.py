"""The two conformance targets, each flown once per test session by :func:`probes.measure`:
the SITL emulation (lockstep-free, 4x the wall clock) and a real PX4 SIH (skips with one
line where ../shared/px4-sitl is absent). The tests then only compare numbers."""

from __future__ import annotations

import asyncio
import contextlib
import importlib.util
import socket
import sys
from pathlib import Path
from typing import Any

import pytest

from aerolearn.core.types import StartPose
from sitl.endpoints.mavlink_vehicle import MavlinkVehicle, MavlinkVehicleConfig
from sitl.endpoints.px4_emulation import LogicConfig
from sitl.sim import PadConfig, SimConfig, Simulator


def _load(name: str) -> Any:
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name(f"{name}.py"))
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


probes = _load("probes")
EMULATION_SPEED = 2.0  # vehicle time / wall time; 2 keeps up on a loaded machine


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def fly_emulation() -> dict[str, Any]:
    port = _free_port()
    cfg = MavlinkVehicleConfig(mavlink_url=f"udpout:127.0.0.1:{port}", gcs_url="",
                               speed_factor=EMULATION_SPEED,
                               landing_target_rate_hz=0.0,  # PX4 has no camera of its own
                               logic=LogicConfig(start_mode="ground",
                                                 velocity_response="px4_sih"))
    vehicle = MavlinkVehicle(cfg, Simulator(SimConfig()), seed=1,
                             start=StartPose(0.0, 0.0, 2.5, 0.0), pad=PadConfig(motion="static"))
    tg = probes.Target(port, sysid=1, speed=EMULATION_SPEED)
    await tg.ep.open()
    task = asyncio.create_task(vehicle.run())
    try:
        out = await probes.measure(tg)
        out["events"] = [f"{e.t_s:.2f} {e.kind} {e.detail}" for e in vehicle.events]
        return out
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        tg.ep.close()


async def fly_px4(sih: Any) -> dict[str, Any]:
    tg = probes.Target(sih.offboard_port, sysid=sih.sysid, speed=1.0)
    await tg.ep.open()
    try:
        return await probes.measure(tg)
    finally:
        tg.ep.close()


@pytest.fixture(scope="session")
def emulation_measured() -> dict[str, Any]:
    return asyncio.run(fly_emulation())


@pytest.fixture(scope="session")
def px4_measured() -> dict[str, Any]:
    sih_mod = sys.modules["px4_sih"]
    if sih_mod.sitl_dir() is None:
        pytest.skip(sih_mod.skip_reason())
    sih = sih_mod.start_sih({})
    try:
        return asyncio.run(fly_px4(sih))
    finally:
        sih_mod.stop_sih(sih)


@pytest.fixture(params=["emulation", "px4"])
def measured(request: pytest.FixtureRequest) -> dict[str, Any]:
    """The probes' figures of one target (each test runs on both)."""
    return dict(request.getfixturevalue(f"{request.param}_measured"))
