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
import contextlib
import fcntl
import logging
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIXED_PORT_BASES = (14580, 18570, 19450, 14280, 13030)  # bound by PX4 instance N at base+N
PX4_PARAMS = ("SDLOG_BACKEND=0",  # no ULog files
              "COM_OBL_RC_ACT=4")  # offboard lost (daemon killed): land, not RTL


def sitl_dir() -> Path | None:
    env = os.environ.get("AEROLEARN_PX4_SITL")
    d = Path(env) if env else ROOT.parent / "shared" / "px4-sitl"
    return d if (d / "run-sih").is_file() and (d / "stop-sih").is_file() else None


@contextlib.contextmanager
def runnable(sitl: Path) -> Iterator[Path]:
    """``sitl``, or a temporary mirror whose ``bin/px4-*`` are symlinks to ``px4`` when a
    copy flattened them into 3-byte text files (run-sih and PX4's startup call them)."""
    if os.access(sitl / "bin" / "px4-ver", os.X_OK):
        yield sitl
        return
    mirror = Path(tempfile.mkdtemp(prefix="run-px4-sitl."))
    try:
        for f in sitl.iterdir():
            if f.name != "bin":
                (mirror / f.name).symlink_to(f)
        (mirror / "bin").mkdir()
        for f in (sitl / "bin").iterdir():
            keep = f.name in ("px4", "px4-alias.sh")
            (mirror / "bin" / f.name).symlink_to(f if keep else Path("px4"))
        yield mirror
    finally:
        shutil.rmtree(mirror, ignore_errors=True)


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


def _instance_free(n: int) -> bool:
    if os.path.exists(f"/tmp/px4-sock-{n}"):
        return False
    lock = f"/tmp/px4_lock-{n}"
    if os.path.exists(lock):
        try:
            with open(lock, "rb") as f:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                fcntl.flock(f, fcntl.LOCK_UN)
        except OSError:
            return False
    return all(_udp_free(base + n) for base in FIXED_PORT_BASES)


def free_ports(k: int) -> list[int]:
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(k)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        ports = [int(s.getsockname()[1]) for s in socks]
    finally:
        for s in socks:
            s.close()
    if {14540, 14550} & set(ports):
        return free_ports(k)
    return ports


def start_px4(sitl: Path, params: list[str]) -> dict[str, str]:
    """run-sih --wait on a free instance 1-9; its SIH_* values."""
    candidates = [n for n in range(1, 10) if _instance_free(n)]
    random.shuffle(candidates)
    for n in candidates[:4]:
        o, g, t = free_ports(3)
        cmd = [str(sitl / "run-sih"), "--wait", "--timeout", "85", "-i", str(n), "-o", str(o),
               "-g", str(g), "-t", str(t), *(a for p in params for a in ("-p", p))]
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=90, check=False)
        if res.returncode == 0:
            print(res.stderr.strip(), file=sys.stderr, flush=True)
            return dict(line.split("=", 1) for line in res.stdout.splitlines() if "=" in line)
        if res.returncode == 2:
            raise SystemExit(f"run_px4: run-sih refused: {res.stderr.strip()}")
        print(f"run_px4: instance {n}: {res.stderr.strip()[-200:]}", file=sys.stderr)
    raise RuntimeError("PX4 SIH did not start (no free instance 1-9 took it)")


def stop_px4(sitl: Path, sih: dict[str, str]) -> None:
    subprocess.run([str(sitl / "stop-sih"), sih["SIH_PID"]], timeout=30, check=False)


def start_camera(sih: dict[str, str], control_port: int) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "sitl.endpoints.sih_camera",
           "--truth", f"udpin:127.0.0.1:{sih['SIH_TRUTH_PORT']}",
           "--target", f"udpout:127.0.0.1:{sih['SIH_OFFBOARD_PORT']}",
           "--control", f"udpin:127.0.0.1:{control_port}", "--sysid", sih["SIH_SYSID"]]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)}
    return subprocess.Popen(cmd, cwd=ROOT, env=env)


def session_config(path: str, sih: dict[str, str], control_port: int, quick: bool,
                   data_dir: str | None) -> object:
    from aerolearn.daemon.settings import load_settings

    cfg = load_settings(path)
    link = replace(cfg.link, url=f"udpin://127.0.0.1:{sih['SIH_OFFBOARD_PORT']}")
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
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger("aerolearn.links.truth").setLevel(logging.INFO)  # PX4 estimate vs truth
    sys.path.insert(0, str(ROOT))
    from aerolearn.commands import run_session
    from aerolearn.core.errors import AerolearnError

    found = sitl_dir()
    if found is None:
        print(f"run_px4: no PX4 SITL at {ROOT.parent / 'shared' / 'px4-sitl'}; set "
              "AEROLEARN_PX4_SITL to its folder", file=sys.stderr)
        return 2
    with runnable(found) as sitl:
        sih = start_px4(sitl, [*PX4_PARAMS, *args.param])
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
            stop_px4(sitl, sih)


if __name__ == "__main__":
    raise SystemExit(main())
