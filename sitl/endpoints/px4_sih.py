"""Start and stop a real PX4 SITL with SIH physics (../shared/px4-sitl): tests, ``make run-px4``.

Each start gets an instance 1-9 whose lock and fixed ports are free and its own free UDP
ports for the offboard, GCS and truth links (never 14540/14550), so several PX4s (and
several test runs) can share the machine. ``run-sih --wait`` returns once PX4 says "Ready
for takeoff"; ``stop-sih`` ends it (SIGTERM, SIGKILL after its timeout) in ``finally``.
"""

from __future__ import annotations

import atexit
import contextlib
import fcntl
import os
import random
import shutil
import socket
import subprocess
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from sitl.endpoints.ports import free_ports

ROOT = Path(__file__).resolve().parents[2]
START_TIMEOUT_S = 90.0  # run-sih's own --timeout is this minus a margin
# Ports PX4 binds for instance N (README "Ports"): these must be free for that instance.
FIXED_PORT_BASES = (14580, 18570, 19450, 14280, 13030)


def sitl_dir() -> Path | None:
    """The px4-sitl folder ($AEROLEARN_PX4_SITL or <repo>/../shared/px4-sitl), if usable."""
    env = os.environ.get("AEROLEARN_PX4_SITL")
    d = Path(env) if env else ROOT.parent / "shared" / "px4-sitl"
    return d if (d / "run-sih").is_file() and (d / "stop-sih").is_file() else None


_MIRRORS: dict[Path, Path] = {}


def usable(sitl: Path) -> Path:
    """``sitl`` itself, or a private mirror of it if its bin/px4-* clients are not
    executable (a copy that turned the symlinks into 3-byte text files "px4"): run-sih and
    PX4's startup script call those clients by name, so the mirror links each to bin/px4.
    """
    if os.access(sitl / "bin" / "px4-ver", os.X_OK):
        return sitl
    if sitl not in _MIRRORS:
        m = Path(tempfile.mkdtemp(prefix="aerolearn-px4-sitl."))
        atexit.register(shutil.rmtree, m, True)
        for f in sitl.iterdir():
            if f.name != "bin":
                (m / f.name).symlink_to(f)
        (m / "bin").mkdir()
        for f in (sitl / "bin").iterdir():
            target = f if f.name in ("px4", "px4-alias.sh") else Path("px4")
            (m / "bin" / f.name).symlink_to(target)
        _MIRRORS[sitl] = m
    return _MIRRORS[sitl]


def skip_reason() -> str:
    env = os.environ.get("AEROLEARN_PX4_SITL")
    where = f"AEROLEARN_PX4_SITL={env}" if env else str(ROOT.parent / "shared" / "px4-sitl")
    return f"PX4 SITL (run-sih, stop-sih) not found at {where}"


@dataclass(frozen=True)
class Sih:
    """One running PX4 SIH (the values run-sih printed)."""

    pid: int
    instance: int
    sysid: int
    offboard_port: int
    gcs_port: int
    truth_port: int
    workdir: str
    log: str
    ready_s: float
    sitl: Path

    @property
    def url(self) -> str:
        """MAVSDK URL of the offboard link."""
        return f"udpin://127.0.0.1:{self.offboard_port}"

    def shell(self, *args: str, timeout_s: float = 10.0) -> str:
        """A PX4 shell command through the bin/ clients (e.g. ``"param", "show", "X"``)."""
        exe = self.sitl / "bin" / f"px4-{args[0]}"
        out = subprocess.run([str(exe), "--instance", str(self.instance), *args[1:]],
                             capture_output=True, text=True, timeout=timeout_s, check=False)
        return out.stdout + out.stderr


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


def _lock_free(instance: int) -> bool:
    path = f"/tmp/px4_lock-{instance}"
    if not os.path.exists(path):
        return True
    try:
        with open(path, "rb") as f:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            fcntl.flock(f, fcntl.LOCK_UN)
    except OSError:
        return False
    return True


def candidate_instances() -> list[int]:
    """Instances 1-9 whose lock and fixed ports look free, in random order."""
    free = [n for n in range(1, 10) if _lock_free(n)
            and not os.path.exists(f"/tmp/px4-sock-{n}")
            and all(_udp_free(b + n) for b in FIXED_PORT_BASES)]
    random.shuffle(free)
    return free


Params = dict[str, float | int | str]


def start_sih(params: Params | None = None, *, sitl: Path | None = None) -> Sih:
    """Start PX4 SIH on a free instance with free ports; waits until ready to arm.

    Tries the next free instance when run-sih refuses one (another process won the race).
    """
    sitl = sitl or sitl_dir()
    if sitl is None:
        raise FileNotFoundError(skip_reason())
    sitl = usable(sitl)
    pargs = [f"{k}={v}" for k, v in (params or {}).items()]
    errors = []
    for inst in candidate_instances()[:4]:
        o, g, t = free_ports(3)
        cmd = [str(sitl / "run-sih"), "--wait", "--timeout", str(int(START_TIMEOUT_S - 5)),
               "-i", str(inst), "-o", str(o), "-g", str(g), "-t", str(t),
               "-p", "SDLOG_BACKEND=0", *[a for p in pargs for a in ("-p", p)]]
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=START_TIMEOUT_S,
                             check=False)
        if res.returncode == 0:
            kv = dict(line.split("=", 1) for line in res.stdout.splitlines() if "=" in line)
            return Sih(int(kv["SIH_PID"]), int(kv["SIH_INSTANCE"]), int(kv["SIH_SYSID"]),
                       int(kv["SIH_OFFBOARD_PORT"]), int(kv["SIH_GCS_PORT"]),
                       int(kv["SIH_TRUTH_PORT"]), kv["SIH_WORKDIR"], kv["SIH_LOG"],
                       float(kv.get("SIH_READY_S", "nan")), sitl)
        if res.returncode == 2:  # bad option or parameter: no point trying elsewhere
            raise RuntimeError(f"run-sih refused {cmd}: {res.stderr.strip()}")
        errors.append(f"instance {inst}: {res.stderr.strip().splitlines()[-1:]}")
    raise RuntimeError(f"PX4 SIH did not start: {errors or 'no free instance 1-9'}")


def stop_sih(sih: Sih) -> None:
    """stop-sih (SIGTERM, SIGKILL after its timeout, working directory removed)."""
    subprocess.run([str(sih.sitl / "stop-sih"), str(sih.pid)], capture_output=True,
                   timeout=30, check=False)


@contextlib.contextmanager
def running_sih(params: Params | None = None) -> Iterator[Sih]:
    """A started PX4 SIH for the block, stopped in ``finally``."""
    sih = start_sih(params)
    try:
        yield sih
    finally:
        stop_sih(sih)
