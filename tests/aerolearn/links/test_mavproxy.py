"""MAVProxy (a real ground station) on the SITL vehicle's GCS port, time-bounded.

MAVProxy runs as a child process with its interactive shell fed from a pipe: it must
detect the vehicle, decode its PX4 mode, print the HEARTBEAT and GLOBAL_POSITION_INT it
received, and change the mode with a COMMAND_LONG DO_SET_MODE (``long DO_SET_MODE 1 4 6``
= AUTO.LAND) and get it acknowledged. (MAVProxy 1.8.75's ``mode LAND`` cannot be used for
PX4 with pymavlink 2.4.50: its mode module hands pymavlink's ``set_mode`` the PX4 mode
tuple, which ``set_mode_px4`` packs as a float and fails — a MAVProxy/pymavlink quirk,
not a vehicle one.)
"""

from __future__ import annotations

import asyncio
import re
import sys
from pathlib import Path
from typing import Any

from aerolearn.core.types import StartPose
from sitl.endpoints.mavlink_vehicle import MavlinkVehicle, MavlinkVehicleConfig
from sitl.endpoints.px4_emulation import Mode
from sitl.sim import PadConfig, SimConfig, Simulator

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")
START = StartPose(0.5, -1.0, 1.5, 0.0)


async def test_mavproxy_sees_heartbeat_position_and_changes_mode(
        free_port: Any, run_vehicle: Any, wait: Any, tmp_path: Path) -> None:
    gcs, companion = free_port(), free_port()
    cfg = MavlinkVehicleConfig(mavlink_url=f"udpout:127.0.0.1:{companion}",
                               gcs_url=f"udpout:127.0.0.1:{gcs}", speed_factor=1.0)
    vehicle = MavlinkVehicle(cfg, Simulator(SimConfig()), seed=1, start=START,
                             pad=PadConfig(motion="static"))
    async with run_vehicle(vehicle):
        proc = await asyncio.create_subprocess_exec(
            sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{gcs}", "--no-state",
            "--default-modules=cmdlong", f"--state-basedir={tmp_path}",
            stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.STDOUT, cwd=tmp_path)
        assert proc.stdin is not None and proc.stdout is not None
        out = bytearray()

        async def read_all() -> None:
            assert proc.stdout is not None
            while chunk := await proc.stdout.read(4096):
                out.extend(chunk)

        reader = asyncio.create_task(read_all())
        try:
            await wait(lambda: b"Detected vehicle" in out, 40, "MAVProxy to detect the vehicle")
            for cmd in (b"status HEARTBEAT\n", b"status GLOBAL_POSITION_INT\n",
                        b"long DO_SET_MODE 1 4 6\n"):
                proc.stdin.write(cmd)
                await proc.stdin.drain()
            await wait(lambda: vehicle.logic.mode is Mode.LAND and b"Mode LAND" in out
                       and b"GLOBAL_POSITION_INT {" in out, 20, "LAND from MAVProxy")
            proc.stdin.write(b"exit\n")
            await proc.stdin.drain()
            proc.stdin.close()
            await asyncio.wait_for(proc.wait(), 20)
            await reader
        finally:
            if proc.returncode is None:
                proc.kill()
                await proc.wait()
            await reader
    text = out.decode(errors="replace")
    assert "Detected vehicle 1:1" in text
    hb = re.search(r"HEARTBEAT \{type : (\d+), autopilot : (\d+)", text)
    assert hb is not None and hb.groups() == ("2", "12")
    pos = re.search(r"GLOBAL_POSITION_INT \{.*?relative_alt : (-?\d+)", text)
    assert pos is not None and abs(int(pos.group(1)) - 1500) < 100
    assert "Mode LOITER" in text  # PX4 HOLD = AUTO.LOITER, decoded by MAVProxy's PX4 table
    assert "DO_SET_MODE: ACCEPTED" in text
    land = [e for e in vehicle.events if e.kind == "mode" and "->LAND" in e.detail]
    assert land and "mode command" in land[0].detail
