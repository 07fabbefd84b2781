"""``make run-px4``: the paper's static-pad session on a real PX4 (SITL with SIH physics).

1. PX4 SIH from ``$AEROLEARN_PX4_SITL`` (default ``../shared/px4-sitl``) with
   ``run-sih --wait`` on a free instance 1-9 and free ports (never 14540/14550);
2. the pad camera component (``python -m sitl.endpoints.sih_camera``) reading SIH's truth
   port and sending LANDING_TARGET to the daemon's MAVSDK port as the vehicle's camera;
3. ``aerolearn run --config configs/px4-sih.toml`` (in this process) with ``[link] url``
   and ``[truth] url`` set to those ports; ``--quick``: 2 demonstrations, 1 rollout,
   1 intervention episode, a few epochs;
4. then (also on error or Ctrl-C) the camera and PX4 are stopped (``stop-sih``).

Exit status: the session's (0, 130 when stopped by a signal), 2 for a bad option or a
missing PX4 SITL folder, 1 if PX4 or the camera did not come up.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import signal
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from sitl.endpoints.ports import free_ports  # noqa: E402
from sitl.endpoints.px4_sih import Sih, sitl_dir, start_sih, stop_sih  # noqa: E402

PX4_PARAMS = {"COM_OBL_RC_ACT": 4}  # offboard lost (daemon killed): land, not RTL


def start_camera(sih: Sih, control_port: int) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "sitl.endpoints.sih_camera",
           "--truth", f"udpin:127.0.0.1:{sih.truth_port}",
           "--target", f"udpout:127.0.0.1:{sih.offboard_port}",
           "--control", f"udpin:127.0.0.1:{control_port}", "--sysid", str(sih.sysid)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)}
    return subprocess.Popen(cmd, cwd=ROOT, env=env)


def session_config(path: str, sih: Sih, control_port: int, quick: bool,
                   data_dir: str | None) -> object:
    from aerolearn.daemon.settings import load_settings

    cfg = load_settings(path)
    link = replace(cfg.link, url=sih.url)
    truth = replace(cfg.truth, url=f"udpout:127.0.0.1:{control_port}")
    cfg = replace(cfg, link=link, truth=truth)
    if data_dir is not None:
        cfg = replace(cfg, run=replace(cfg.run, data_dir=data_dir))
    if quick:
        cfg = replace(
            cfg, session=replace(cfg.session, demos=2, rollouts=1, intervention_episodes=1),
            trainer=replace(cfg.trainer, initial_epochs=5, intervention_epochs=3))
    return cfg


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="run_px4", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default="configs/px4-sih.toml")
    p.add_argument("--quick", action="store_true", help="2 demos, 1 rollout, few epochs")
    p.add_argument("--data-dir", default=None, help="override [run] data_dir")
    p.add_argument("--keep-data", action="store_true", help="do not clear the data dir first")
    p.add_argument("-p", "--param", action="append", default=[], help="PX4 NAME=VALUE")
    p.add_argument("--log-file", default=None,
                   help="also write aerolearn's INFO log to this file (default: none)")
    args = p.parse_args(argv)
    fmt = "%(asctime)s %(levelname)s %(name)s: %(message)s"
    logging.basicConfig(level=logging.WARNING, format=fmt)
    if args.log_file:
        handler = logging.FileHandler(args.log_file)
        handler.setFormatter(logging.Formatter(fmt))
        logging.getLogger().addHandler(handler)
        logging.getLogger("aerolearn").setLevel(logging.INFO)
    logging.getLogger("aerolearn.links.truth").setLevel(logging.INFO)  # PX4 estimate vs truth
    from aerolearn.commands import run_session
    from aerolearn.core.errors import AerolearnError

    found = sitl_dir()
    if found is None:
        print(f"run_px4: no PX4 SITL at {ROOT.parent / 'shared' / 'px4-sitl'}; set "
              "AEROLEARN_PX4_SITL to its folder", file=sys.stderr)
        return 2
    params: dict[str, float | int | str] = dict(PX4_PARAMS)
    for item in args.param:
        name, sep, value = item.partition("=")
        if not sep:
            print(f"run_px4: [--param] {item!r} is not NAME=VALUE", file=sys.stderr)
            return 2
        params[name] = value  # run-sih checks names and values (exit 2)
    try:
        sih = start_sih(params, sitl=found)
    except RuntimeError as exc:
        print(f"run_px4: {exc}", file=sys.stderr)
        return 1
    print(f"run_px4: PX4 SIH instance {sih.instance} ready after {sih.ready_s:.1f} s "
          f"(offboard {sih.offboard_port}, truth {sih.truth_port})", file=sys.stderr, flush=True)
    camera = None
    try:
        (control,) = free_ports(1)
        camera = start_camera(sih, control)
        cfg = session_config(args.config, sih, control, args.quick, args.data_dir)
        try:
            return asyncio.run(run_session(cfg, fresh=not args.keep_data))  # type: ignore[arg-type]
        except AerolearnError as exc:
            print(f"aerolearn: {exc}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            return 130
    finally:
        if camera is not None:
            camera.send_signal(signal.SIGTERM)
            try:
                camera.wait(10)
            except subprocess.TimeoutExpired:
                camera.kill()
        stop_sih(sih)


if __name__ == "__main__":
    raise SystemExit(main())
