"""MAVSDK's own log (the C++ core's messages) through Python :mod:`logging`.

The 4.x native binding offers ``mavsdk.log_subscribe(callback)``: the callback gets
(level, message, file, line) on MAVSDK's thread and returns True to suppress MAVSDK's
default print to stdout. Here every message goes to logger ``mavsdk`` at the matching
level, so ``--log-level`` filters it and ``--log-file`` keeps it with the daemon's own
lines. ``mavsdk`` is imported only here and in the link backend.
"""

from __future__ import annotations

import logging

log = logging.getLogger("mavsdk")
_LEVELS = {0: logging.DEBUG, 1: logging.INFO, 2: logging.WARNING, 3: logging.ERROR}
_routed = False


def forward(level: int, message: str, file: str | None, line: int) -> bool:
    """The callback: one MAVSDK message as one log record; True = MAVSDK prints nothing."""
    py_level = _LEVELS.get(int(level), logging.INFO)
    if log.isEnabledFor(py_level):
        where = f" ({file}:{line})" if file and py_level >= logging.WARNING else ""
        log.log(py_level, "%s%s", message, where)
    return True


def route_mavsdk_log() -> bool:
    """Subscribe once per process; False if this binding has no log hook."""
    global _routed
    if _routed:
        return True
    try:
        from mavsdk import log_subscribe
    except ImportError:
        return False
    log_subscribe(forward)
    _routed = True
    return True
