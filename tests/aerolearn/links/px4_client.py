"""A daemon-like client for the PX4 SIH tests, run as its own process.

``python px4_client.py URL FORWARD_MPS [ON_SHUTDOWN]`` connects a MavsdkLink configured by
configs/px4.toml's ``[link]`` (URL and optionally ``on_shutdown`` replaced), takes off,
enters offboard and streams ``FORWARD_MPS`` forward at 50 Hz like the daemon's tick;
prints ``FLYING`` once in offboard.
SIGINT/SIGTERM: ``link.on_shutdown()`` (the configured land/hold), then exit 130, as the
daemon does. The tests kill it with -9 (failsafe) or SIGINT (shutdown action).
"""

from __future__ import annotations

import asyncio
import logging
import signal
import sys
from dataclasses import replace
from pathlib import Path

from aerolearn.core.clock import RealClock
from aerolearn.core.config import from_mapping, load_toml
from aerolearn.core.types import StartPose, VelocityCommand
from aerolearn.links.mavsdk_link import MavsdkLink, MavsdkLinkConfig

ROOT = Path(__file__).resolve().parents[3]


def shipped_config(url: str) -> MavsdkLinkConfig:
    table = dict(load_toml(ROOT / "configs" / "px4.toml")["link"])
    table.pop("type")
    return replace(from_mapping(MavsdkLinkConfig, table, prefix="link"), url=url)


async def main(url: str, forward_mps: float, on_shutdown: str | None) -> int:
    cfg = replace(shipped_config(url), fly_to_start=False)
    if on_shutdown is not None:
        cfg = replace(cfg, on_shutdown=on_shutdown)  # type: ignore[arg-type]
    link = MavsdkLink(cfg, RealClock())
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    await link.connect()
    print("FAILSAFE", link.failsafe_report, flush=True)
    runner = asyncio.create_task(link.run())
    try:
        await link.start_episode(StartPose(0.0, 0.0, 2.0, 0.0))
        print("FLYING", flush=True)
        while not stop.is_set():
            link.send(VelocityCommand(forward_mps, 0.0, 0.0, 0.0))
            await asyncio.sleep(0.02)
    finally:
        runner.cancel()
        done = await link.on_shutdown()
        print("SHUTDOWN", done, flush=True)
        await link.close()
    return 130


if __name__ == "__main__":
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    on_shutdown = sys.argv[3] if len(sys.argv) > 3 else None
    sys.exit(asyncio.run(main(sys.argv[1], float(sys.argv[2]), on_shutdown)))
