"""The systemd unit and ``aerolearn service install``: what the unit says, that systemd's
own checker accepts it, and that bad input (tmpfs data dir, missing config) is refused."""

from __future__ import annotations

import configparser
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from aerolearn.cli import main
from aerolearn.ops.service_unit import PACKAGED_SPEC, UnitSpec, is_persistent, render_unit

ROOT = Path(__file__).resolve().parents[3]


def _parse(text: str) -> configparser.ConfigParser:
    cp = configparser.ConfigParser(strict=False, interpolation=None)
    cp.optionxform = str  # type: ignore[assignment,method-assign]  # keys are case-sensitive
    cp.read_string(text)
    return cp


def test_packaged_unit_is_the_rendered_one() -> None:
    assert (ROOT / "packaging/aerolearn.service").read_text() == render_unit(PACKAGED_SPEC)


def test_unit_keys() -> None:
    u = _parse(render_unit(PACKAGED_SPEC))["Service"]
    assert u["Type"] == "notify" and u["NotifyAccess"] == "main"
    assert u["Restart"] == "on-failure" and float(u["WatchdogSec"]) == 10.0
    assert u["StateDirectory"] == "aerolearn" and u["User"] == "aerolearn"
    assert u["SuccessExitStatus"] == "130"  # the daemon's clean exit on SIGTERM
    assert "--data-dir /var/lib/aerolearn" in u["ExecStart"]
    assert "--log-file /var/lib/aerolearn/aerolearn.log" in u["ExecStart"]


def test_tmpfs_is_not_persistent() -> None:
    mounts = "/dev/vda / ext4 rw 0 0\ntmpfs /tmp tmpfs rw 0 0\ntmpfs /run tmpfs rw 0 0\n"
    assert is_persistent(Path("/var/lib/aerolearn"), mounts) == (True, "ext4")
    assert is_persistent(Path("/tmp/aerolearn"), mounts) == (False, "tmpfs")
    assert is_persistent(Path("/tmpx"), mounts) == (True, "ext4")  # a prefix, not a mount


def test_install_writes_a_unit_systemd_accepts(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    data = tmp_path / "data"
    if not is_persistent(tmp_path)[0]:
        pytest.skip(f"{tmp_path} is on a tmpfs here")
    rc = main(["service", "install", "--config", str(ROOT / "configs/px4.toml"),
               "--data-dir", str(data), "--unit-dir", str(tmp_path / "units")])
    assert rc == 0
    unit = tmp_path / "units/aerolearn.service"
    svc = _parse(unit.read_text())["Service"]
    assert svc["ExecStart"].startswith(f"{sys.executable} -m aerolearn.cli run --config ")
    assert data.is_dir() and "systemctl daemon-reload" in capsys.readouterr().out
    analyze = shutil.which("systemd-analyze")
    if analyze is None:
        return  # the keys were checked above; the checker is not on this machine
    res = subprocess.run([analyze, "verify", str(unit)], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0 and res.stderr.strip() == "", res.stderr


def test_print_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["service", "install", "--print", "--user", "--config",
               str(ROOT / "configs/px4.toml"), "--unit-dir", str(tmp_path / "u")])
    out = capsys.readouterr().out
    assert rc == 0 and not (tmp_path / "u").exists()
    unit = _parse(out)
    assert unit["Install"]["WantedBy"] == "default.target"
    assert "User" not in unit["Service"] and "AmbientCapabilities" not in unit["Service"]


@pytest.mark.parametrize(("argv", "needle"), [
    (["--config", "no/such.toml", "--print"], "--config"),
    (["--data-dir", "/dev/shm/aerolearn", "--unit-dir", "UNITS"], "--data-dir"),
    (["--watchdog-s", "0.1", "--print"], "--watchdog-s"),
    (["--user", "--run-as", "pi", "--print"], "--run-as"),
])
def test_bad_input_one_line_exit_2(argv: list[str], needle: str, tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    if "/dev/shm/aerolearn" in argv and is_persistent(Path("/dev/shm"))[0]:
        pytest.skip("/dev/shm is not a tmpfs here")
    argv = [str(tmp_path / "units") if a == "UNITS" else a for a in argv]
    if "--config" not in argv:
        argv += ["--config", str(ROOT / "configs/px4.toml")]
    rc = main(["service", "install", *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and needle in err[0], err
    assert not (tmp_path / "units").exists()


def test_spec_refuses_relative_paths() -> None:
    with pytest.raises(Exception, match="data_dir"):
        UnitSpec(python="/usr/bin/python3", project_dir="/opt", config="/opt/c.toml",
                 data_dir="runs/x")
