"""``aerolearn sitl``: run the SITL as a MAVLink vehicle (PX4-like) or a ROSflight board.

    aerolearn sitl --mavlink udpout:127.0.0.1:14540 --gcs udpout:127.0.0.1:14550 \\
        [--seed 0] [--start N,E,ALT[,YAW_DEG]] [--pad-speed 0.25] [--speed-factor 1]
    aerolearn sitl rosflight [--board 127.0.0.1:14525] [--companion 127.0.0.1:14520] \\
        [--mocap udpout:127.0.0.1:14530] [--dialect 1|2] [...same episode options]
    aerolearn sitl demo   (the simulated pilot landing in a pygame window)
    aerolearn sitl camera [--truth ...] [--target ...] [--control ...]  (sitl.endpoints.sih_camera)

The PX4-like vehicle serves MAVSDK on ``--mavlink`` and a ground station (MAVProxy, QGC)
on ``--gcs`` (``--gcs none`` to disable); ``--truth udpout:127.0.0.1:19410`` also streams
its ground truth as PX4 SIH does (HIL_STATE_QUATERNION, 25 Hz) for the pad camera. Runs
until SIGINT/SIGTERM (or ``--duration``
seconds of wall time), then prints the landing outcomes. Bad options exit with status 2
and one line naming the option.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import signal
import sys
from collections.abc import Sequence
from typing import Any

from aerolearn.core.argparsing import Parser, float_in, int_in, one_line
from aerolearn.core.errors import AerolearnError, ConfigError
from aerolearn.core.types import StartPose

EXIT_USAGE = 2
_OPTION_OF_KEY = {"mavlink_url": "--mavlink", "gcs_url": "--gcs", "board_bind": "--board",
                  "truth_url": "--truth",
                  "companion_addr": "--companion", "mocap_url": "--mocap",
                  "speed_factor": "--speed-factor"}


def _parser() -> argparse.ArgumentParser:
    p = Parser(prog="aerolearn sitl", description=__doc__)
    p.add_argument("vehicle", nargs="?", choices=("px4", "rosflight"), default="px4",
                   help="px4: a PX4-like MAVLink vehicle; rosflight: a ROSflight board")
    p.add_argument("--mavlink", default="udpout:127.0.0.1:14540", help="companion/MAVSDK URL")
    p.add_argument("--gcs", default="udpout:127.0.0.1:14550", help="ground-station URL or none")
    p.add_argument("--board", default="127.0.0.1:14525", help="ROSflight board bind HOST:PORT")
    p.add_argument("--companion", default="127.0.0.1:14520", help="ROSflight companion HOST:PORT")
    p.add_argument("--mocap", default="udpout:127.0.0.1:14530", help="mocap feed URL or none")
    p.add_argument("--truth", default="none",
                   help="px4: SIH-like truth port URL (udpout:...) for the pad camera, or none")
    p.add_argument("--dialect", choices=("1", "2"), default="1",
                   help="rosflight: the firmware generation the board speaks (default: 1)")
    p.add_argument("--seed", type=int_in(0), default=0, help="episode seed, >= 0")
    p.add_argument("--start", default="0,-2,1.5,0", help="N,E,ALT[,YAW_DEG] in metres/degrees")
    p.add_argument("--start-mode", choices=("air", "ground"), default="air",
                   help="px4: hovering at the start, or disarmed on the floor below it")
    p.add_argument("--pad-speed", type=float_in(0.0, 20.0), default=0.0,
                   help="pad speed in m/s: 0 = static pad, else towed")
    p.add_argument("--pad-heading-deg", type=float_in(-360.0, 360.0), default=0.0,
                   help="direction the towed pad moves (NED yaw, degrees)")
    p.add_argument("--speed-factor", type=float_in(0.01, 100.0), default=1.0,
                   help="vehicle time / wall time")
    p.add_argument("--allow-remote", action="store_true",
                   help="allow non-loopback addresses (default: loopback only)")
    p.add_argument("--duration", type=float_in(0.0, 1e6), default=0.0,
                   help="stop after this many wall seconds (0 = run until SIGINT/SIGTERM)")
    return p


def parse_start(text: str) -> StartPose:
    """``N,E,ALT[,YAW_DEG]`` → StartPose (ConfigError naming ``--start``)."""
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise ConfigError("--start", f"got {text!r}; expected N,E,ALT[,YAW_DEG]") from None
    if len(vals) not in (3, 4) or not all(math.isfinite(v) for v in vals):
        raise ConfigError("--start", f"got {text!r}; expected 3 or 4 finite numbers")
    if vals[2] <= 0:
        raise ConfigError("--start", f"altitude must be > 0, got {vals[2]}")
    yaw = math.radians(vals[3]) if len(vals) == 4 else 0.0
    return StartPose(vals[0], vals[1], vals[2], yaw)


def build(args: argparse.Namespace) -> Any:
    """The vehicle object the options describe (not started)."""
    from sitl.sim import PadConfig, SimConfig, Simulator

    start = parse_start(args.start)
    if args.pad_speed < 0:
        raise ConfigError("--pad-speed", f"must be >= 0, got {args.pad_speed}")
    pad = (PadConfig(motion="line", speed_mps=args.pad_speed,
                     heading_rad=math.radians(args.pad_heading_deg))
           if args.pad_speed > 0 else PadConfig(motion="static"))
    sim = Simulator(SimConfig())
    none = ("", "none")
    if args.vehicle == "rosflight":
        from sitl.endpoints.rosflight_vehicle import RosflightVehicle, RosflightVehicleConfig

        rcfg = RosflightVehicleConfig(
            board_bind=args.board, companion_addr=args.companion,
            mocap_url="" if args.mocap in none else args.mocap,
            allow_remote=args.allow_remote, speed_factor=args.speed_factor,
            dialect=args.dialect)
        return RosflightVehicle(rcfg, sim, seed=args.seed, start=start, pad=pad)
    from sitl.endpoints.mavlink_vehicle import MavlinkVehicle, MavlinkVehicleConfig
    from sitl.endpoints.px4_emulation import LogicConfig

    cfg = MavlinkVehicleConfig(
        mavlink_url=args.mavlink, gcs_url="" if args.gcs in none else args.gcs,
        allow_remote=args.allow_remote, speed_factor=args.speed_factor,
        logic=LogicConfig(start_mode=args.start_mode))
    return MavlinkVehicle(cfg, sim, seed=args.seed, start=start, pad=pad)


def build_truth_port(args: argparse.Namespace, vehicle: Any) -> Any:
    """The SIH-like truth port of the px4 vehicle, if ``--truth`` asks for one."""
    if args.truth in ("", "none"):
        return None
    if args.vehicle != "px4":
        raise ConfigError("--truth", "only the px4 vehicle has a truth port")
    from sitl.endpoints.truth_port import TruthPort

    return TruthPort(vehicle, args.truth, system_id=vehicle.cfg.system_id,
                     allow_remote=args.allow_remote)


async def serve(vehicle: Any, duration_s: float = 0.0, *extra: Any) -> None:
    """Run ``vehicle`` (and ``extra`` endpoints) until SIGINT/SIGTERM or ``duration_s``."""
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    try:
        async with asyncio.TaskGroup() as tg:
            tasks = [tg.create_task(v.run(), name="sitl-vehicle") for v in (vehicle, *extra)]
            try:
                async with asyncio.timeout(duration_s if duration_s > 0 else None):
                    await stop.wait()
            except TimeoutError:
                pass
            for task in tasks:
                task.cancel()
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["camera"]:
        from sitl.endpoints.sih_camera import main as camera_main

        return camera_main(argv[1:])
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:  # --help (0) or a one-line parse error (2)
        return int(exc.code or 0)
    try:
        vehicle = build(args)
        truth = build_truth_port(args, vehicle)
    except ConfigError as exc:
        option = _OPTION_OF_KEY.get(exc.key.split(".")[0], exc.key)
        print(f"aerolearn sitl: [{option}] {one_line(exc.detail)}", file=sys.stderr)
        return EXIT_USAGE
    except AerolearnError as exc:
        print(f"aerolearn sitl: {one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    where = (f"board {args.board} -> {args.companion}" if args.vehicle == "rosflight"
             else f"mavlink {args.mavlink}, gcs {args.gcs}")
    print(f"aerolearn sitl: {args.vehicle} vehicle on {where}, "
          f"speed factor {args.speed_factor}", flush=True)
    try:
        asyncio.run(serve(vehicle, args.duration, *([truth] if truth else [])))
    except (AerolearnError, OSError) as exc:  # OSError: an address in use or unreachable
        print(f"aerolearn sitl: {one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    for e in vehicle.events:
        print(f"  t={e.t_s:8.2f} s  {e.kind:10s} {e.detail}")
    drops = getattr(vehicle, "drop_summary", lambda: "")()
    print(f"  ignored or refused: {drops or 'nothing'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
