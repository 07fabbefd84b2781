"""The daemon as a systemd service: the unit file, and ``aerolearn service install``.

``Type=notify``: the daemon tells systemd READY=1 once the link is up and the tasks run,
then feeds the watchdog from its tick loop (:mod:`aerolearn.daemon.sdnotify`); a stalled
loop for ``WatchdogSec`` gets the process killed (SIGABRT) and, with
``Restart=on-failure``, started again — which continues the dataset and the newest good
policy. The data dir must be on persistent storage: a tmpfs (``/tmp``, ``/run`` on most
systems) would lose every recording at the next boot, so install refuses it.
"""

from __future__ import annotations

import os
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path

from aerolearn.core.errors import AerolearnError

UNIT_NAME = "aerolearn.service"
VOLATILE_FS = frozenset({"tmpfs", "ramfs", "devtmpfs", "squashfs", "overlay", "proc", "sysfs"})
SUCCESS_EXIT = 130  # SIGINT/SIGTERM: hold, save, flush, exit 130 (docs/design.md §7)


@dataclass(frozen=True)
class UnitSpec:
    """What the unit needs to know; absolute paths only (systemd has no working dir guess)."""

    python: str
    project_dir: str
    config: str
    data_dir: str
    command: str = "run"
    watchdog_s: float = 10.0
    log_level: str = "INFO"
    user: str | None = None  # system units: run as this account (None: root)
    user_unit: bool = False  # a unit for `systemctl --user`
    pin_factory: str = "lgpio"

    def __post_init__(self) -> None:
        for key in ("python", "project_dir", "config", "data_dir"):
            if not Path(getattr(self, key)).is_absolute():
                raise AerolearnError(f"service: {key} must be an absolute path, "
                                     f"got {getattr(self, key)!r}")
        if not 1.0 <= self.watchdog_s <= 600.0:
            raise AerolearnError(f"--watchdog-s got {self.watchdog_s:g}; must be 1..600 s")


# packaging/aerolearn.service is this spec rendered (a test keeps the two equal): the
# project checked out in /opt/aerolearn with its venv, run as the account "aerolearn".
PACKAGED_SPEC = UnitSpec(python="/opt/aerolearn/.venv/bin/python", project_dir="/opt/aerolearn",
                         config="/opt/aerolearn/configs/px4.toml",
                         data_dir="/var/lib/aerolearn", user="aerolearn")


def render_unit(spec: UnitSpec) -> str:
    """The unit file text for ``spec``."""
    q = shlex.quote
    log_file = f"{spec.data_dir}/aerolearn.log"
    exec_start = " ".join([
        q(spec.python), "-m", "aerolearn.cli", spec.command, "--config", q(spec.config),
        "--data-dir", q(spec.data_dir), "--log-file", q(log_file),
        "--log-level", spec.log_level])
    account = "" if spec.user_unit or spec.user is None else (
        f"User={spec.user}\n")
    wanted = "default.target" if spec.user_unit else "multi-user.target"
    state = ""  # under /var/lib: systemd creates it, owned by the service's account
    if not spec.user_unit and spec.data_dir.startswith("/var/lib/"):
        state = f"StateDirectory={spec.data_dir.removeprefix('/var/lib/')}\n"
    return f"""\
# aerolearn daemon on the companion computer (written by `aerolearn service install`).
[Unit]
Description=aerolearn: learning flight control daemon
After=network-online.target
Wants=network-online.target
# the data dir (dataset journal, policies, log) must be mounted before the daemon starts
RequiresMountsFor={spec.data_dir}

[Service]
Type=notify
NotifyAccess=main
{account}{state}WorkingDirectory={spec.project_dir}
ExecStart={exec_start}
Environment=PYTHONUNBUFFERED=1
Environment=GPIOZERO_PIN_FACTORY={spec.pin_factory}
# fed from the tick loop: a loop stalled this long is killed and restarted
WatchdogSec={spec.watchdog_s:g}
Restart=on-failure
RestartSec=5
# importing torch and loading the policy takes a while on a Pi-class board
TimeoutStartSec=180
# SIGTERM: hold, cues off, open episode saved, journal flushed, then exit {SUCCESS_EXIT}
KillSignal=SIGTERM
TimeoutStopSec=20
SuccessExitStatus={SUCCESS_EXIT}
# [run] realtime_priority needs these (refused → normal priority, with a warning)
LimitRTPRIO=99
LimitMEMLOCK=infinity
{"" if spec.user_unit else "AmbientCapabilities=CAP_SYS_NICE" + chr(10)}
[Install]
WantedBy={wanted}
"""


def is_persistent(path: Path, mounts_text: str | None = None) -> tuple[bool, str]:
    """Whether ``path`` lies on a disk-backed file system (the longest mount prefix wins);
    returns (ok, fstype). Reads /proc/mounts unless given its text."""
    if mounts_text is None:
        try:
            mounts_text = Path("/proc/mounts").read_text()
        except OSError:
            return True, "unknown"
    resolved = str(path.resolve())
    best, fstype = "", "unknown"
    for line in mounts_text.splitlines():
        parts = line.split()
        if len(parts) < 3:
            continue
        mnt = parts[1].replace("\\040", " ")
        inside = resolved == mnt or resolved.startswith(mnt.rstrip("/") + "/")
        if inside and len(mnt) >= len(best):
            best, fstype = mnt, parts[2]
    return fstype not in VOLATILE_FS, fstype


def default_data_dir(user_unit: bool) -> Path:
    if user_unit:
        base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local/share")
        return Path(base) / "aerolearn"
    return Path("/var/lib/aerolearn")


def default_unit_dir(user_unit: bool) -> Path:
    if user_unit:
        base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
        return Path(base) / "systemd/user"
    return Path("/etc/systemd/system")


def spec_for_here(config: str, data_dir: str | None, *, user_unit: bool, user: str | None,
                  command: str, watchdog_s: float, log_level: str) -> UnitSpec:
    """A spec for this interpreter (the current venv) and this checkout."""
    cfg = Path(config).resolve()
    if not cfg.is_file():
        raise AerolearnError(f"--config: {config} is not a file")
    data = Path(data_dir).resolve() if data_dir else default_data_dir(user_unit)
    project = Path(__file__).resolve().parents[2]  # the folder holding the aerolearn package
    return UnitSpec(python=sys.executable, project_dir=str(project), config=str(cfg),
                    data_dir=str(data), command=command, watchdog_s=watchdog_s,
                    log_level=log_level, user=user, user_unit=user_unit)


def install(spec: UnitSpec, unit_dir: Path, mounts_text: str | None = None) -> Path:
    """Check the data dir is persistent, create it, write the unit; return its path."""
    data = Path(spec.data_dir)
    probe = data
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    ok, fstype = is_persistent(probe, mounts_text)
    if not ok:
        raise AerolearnError(f"--data-dir {data} is on {fstype} (lost at reboot); "
                             "choose a folder on persistent storage, e.g. /var/lib/aerolearn")
    try:
        data.mkdir(parents=True, exist_ok=True)
        unit_dir.mkdir(parents=True, exist_ok=True)
        target = unit_dir / UNIT_NAME
        tmp = target.with_suffix(".tmp")
        tmp.write_text(render_unit(spec))
        tmp.replace(target)
    except OSError as exc:
        raise AerolearnError(f"service install: cannot write {unit_dir}: {exc.strerror} "
                             "(run as root, or use --user / --unit-dir)") from None
    return target


def next_steps(spec: UnitSpec) -> str:
    ctl = "systemctl --user" if spec.user_unit else "sudo systemctl"
    return (f"{ctl} daemon-reload && {ctl} enable --now aerolearn\n"
            f"journalctl {'--user ' if spec.user_unit else ''}-u aerolearn -f   "
            f"# or: tail -f {spec.data_dir}/aerolearn.log")
