"""--log-file / --log-level: a rotating file next to stderr; MAVSDK's own log joins it."""

from __future__ import annotations

import logging
import logging.handlers
from collections.abc import Iterator
from pathlib import Path

import pytest

from aerolearn.cli import main
from aerolearn.ops.logsetup import configure_logging


@pytest.fixture(autouse=True)
def restore_root_logger() -> Iterator[None]:
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield
    for h in list(root.handlers):
        if h not in handlers:
            root.removeHandler(h)
            h.close()
    root.setLevel(level)


def _file_handlers() -> list[logging.handlers.RotatingFileHandler]:
    return [h for h in logging.getLogger().handlers
            if isinstance(h, logging.handlers.RotatingFileHandler)]


def test_rotating_file_gets_the_records_and_rotates(tmp_path: Path) -> None:
    log = tmp_path / "logs" / "aerolearn.log"
    configure_logging("INFO", str(log), max_bytes=2000, backups=2)
    lg = logging.getLogger("aerolearn.test")
    lg.debug("not at INFO")
    for i in range(100):
        lg.info("line %03d of the rotation test", i)
    for h in _file_handlers():
        h.flush()
    files = sorted(p.name for p in log.parent.iterdir())
    assert files == ["aerolearn.log", "aerolearn.log.1", "aerolearn.log.2"]  # 2 kept
    last = log.read_text().splitlines()[-1]
    assert last.endswith("INFO aerolearn.test [MainThread]: line 099 of the rotation test")
    assert "not at INFO" not in "".join(p.read_text() for p in log.parent.iterdir())
    assert all(p.stat().st_size <= 2000 for p in log.parent.iterdir())


def test_reconfiguring_replaces_its_own_handlers(tmp_path: Path) -> None:
    configure_logging("INFO", str(tmp_path / "a.log"))
    configure_logging("DEBUG", str(tmp_path / "b.log"))
    assert [Path(h.baseFilename).name for h in _file_handlers()] == ["b.log"]
    assert logging.getLogger().level == logging.DEBUG


def test_run_command_takes_the_flags(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "run.log"
    rc = main(["run", "--config", str(tmp_path / "missing.toml"), "--log-file", str(log),
               "--log-level", "debug"])
    assert rc == 2  # the config is refused, after logging was set up as asked
    assert [Path(h.baseFilename) for h in _file_handlers()] == [log]
    assert logging.getLogger().level == logging.DEBUG
    logging.getLogger("aerolearn.x").debug("reaches the file")
    _file_handlers()[0].flush()
    assert "reaches the file" in log.read_text()


@pytest.mark.parametrize(("argv", "needle"), [
    (["--log-level", "LOUD"], "--log-level"),
    (["--log-file", "DIR"], "--log-file"),
])
def test_bad_log_flags_exit_2(argv: list[str], needle: str, tmp_path: Path,
                              capsys: pytest.CaptureFixture[str]) -> None:
    argv = [str(tmp_path) if a == "DIR" else a for a in argv]
    try:
        rc = main(["run", "--config", "configs/sitl.toml", *argv])
    except SystemExit as exc:  # argparse's own refusal of a bad choice
        rc = int(exc.code or 0)
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if needle in ln]
    assert rc == 2 and err


def test_mavsdk_core_log_goes_through_logging(caplog: pytest.LogCaptureFixture,
                                              capfd: pytest.CaptureFixture[str]) -> None:
    """The real MAVSDK core announces its version when created: that line arrives as a
    record of logger 'mavsdk', and MAVSDK no longer prints it itself."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    from aerolearn.links.mavsdk_log import route_mavsdk_log

    assert route_mavsdk_log()
    caplog.set_level(logging.INFO, logger="mavsdk")
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
    m.destroy()
    got = [r for r in caplog.records if r.name == "mavsdk"]
    assert any("MAVSDK version" in r.getMessage() for r in got), got
    assert all(r.levelno >= logging.INFO for r in got)
    assert "MAVSDK version" not in capfd.readouterr().out
