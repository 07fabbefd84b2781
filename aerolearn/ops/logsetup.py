"""Standard logging for the daemon commands: ``--log-level`` and a rotating ``--log-file``.

stderr keeps its short format for the operator; the file gets one line per record with
wall-clock time, level and logger, rotated at ``max_bytes`` with ``backups`` old files, so
a daemon running for weeks on an SD card never fills it. MAVSDK's own C++ log joins the
same handlers as logger ``mavsdk`` (:mod:`aerolearn.links.mavsdk_log`).
"""

from __future__ import annotations

import argparse
import logging
import logging.handlers
from pathlib import Path

from aerolearn.core.errors import AerolearnError

LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")
FILE_FORMAT = "%(asctime)s.%(msecs)03d %(levelname)s %(name)s [%(threadName)s]: %(message)s"
STDERR_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"
MAX_BYTES = 10 * 1024 * 1024
BACKUPS = 5


def add_log_flags(parser: argparse.ArgumentParser) -> None:
    """``--log-file`` / ``--log-level`` on a daemon command's parser."""
    parser.add_argument("--log-file", default=None, metavar="PATH",
                        help="also log to PATH, rotated at 10 MiB, 5 old files kept "
                        "(default: stderr only)")
    parser.add_argument("--log-level", default=None, type=str.upper, choices=LEVELS,
                        metavar="LEVEL",
                        help=f"one of {', '.join(LEVELS)} (default: WARNING, INFO with -v)")


def configure_logging(level: str, log_file: str | None = None, *,
                      max_bytes: int = MAX_BYTES, backups: int = BACKUPS) -> None:
    """Root logger at ``level`` to stderr, plus a rotating file when ``log_file`` is given.

    Replaces handlers a previous call installed (tests, re-configuration)."""
    if level not in LEVELS:
        raise AerolearnError(f"--log-level got {level!r}; must be one of {', '.join(LEVELS)}")
    handlers: list[logging.Handler] = [logging.StreamHandler()]
    handlers[0].setFormatter(logging.Formatter(STDERR_FORMAT))
    if log_file is not None:
        path = Path(log_file)
        if path.is_dir():
            raise AerolearnError(f"--log-file {log_file} is a folder; give a file path")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fh = logging.handlers.RotatingFileHandler(
                path, maxBytes=max_bytes, backupCount=backups, encoding="utf-8")
        except OSError as exc:
            raise AerolearnError(f"--log-file {log_file}: {exc.strerror}") from None
        fh.setFormatter(logging.Formatter(FILE_FORMAT, datefmt="%Y-%m-%dT%H:%M:%S"))
        handlers.append(fh)
    root = logging.getLogger()
    for h in list(root.handlers):
        if getattr(h, "_aerolearn", False):
            root.removeHandler(h)
            h.close()
    for h in handlers:
        h._aerolearn = True  # type: ignore[attr-defined]
        root.addHandler(h)
    root.setLevel(level)


def level_from_args(args: argparse.Namespace) -> str:
    chosen = getattr(args, "log_level", None)
    if chosen:
        return str(chosen)
    return "INFO" if getattr(args, "verbose", False) else "WARNING"
