"""Fault-injection hook: kill the process at a named point of the data path (tests only).

``AEROLEARN_FAULT_KILL_AT=<point>`` makes the first arrival at ``<point>`` sleep
``AEROLEARN_FAULT_DELAY_S`` seconds (the rest of the process keeps running meanwhile), write
what the registered probes report to the JSON file ``AEROLEARN_FAULT_REPORT`` (if set), and
SIGKILL the process. Points: ``parquet-write`` (an episode's Parquet temp file written, not
yet renamed), ``meta-write`` (``episodes.jsonl`` replaced, ``.info.json.tmp`` written, not
yet renamed), ``checkpoint-write`` (a policy version's temp directory complete, not yet
renamed: the end of a training). ``AEROLEARN_FAULT_UNTIL=<probe>.<key>`` then also waits
(up to 60 s) until that probe reports a value for ``key`` (e.g. ``recorder.episode``: an
episode is open), so a test kills at a state of the flight, not at a guess of wall time.
Unset, as always outside tests, a point costs one environment lookup per episode.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from collections.abc import Callable
from typing import Any

_probes: dict[str, Callable[[], Any]] = {}
_fired = threading.Event()


def register_probe(name: str, probe: Callable[[], Any]) -> None:
    """``probe()`` goes into the report written just before the kill."""
    _probes[name] = probe


def _wait_until(probe: str, key: str, timeout_s: float = 60.0) -> None:
    """Poll ``_probes[probe]()[key]`` until it is not None (bounded: a test helper)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if probe in _probes and _probes[probe]().get(key) is not None:
            return
        time.sleep(0.002)


def fault_point(point: str) -> None:
    """Kill the process here if the environment asks for this point (once)."""
    if os.environ.get("AEROLEARN_FAULT_KILL_AT") != point or _fired.is_set():
        return
    _fired.set()
    time.sleep(float(os.environ.get("AEROLEARN_FAULT_DELAY_S", "0")))
    until = os.environ.get("AEROLEARN_FAULT_UNTIL")
    if until:
        probe, _, key = until.partition(".")
        _wait_until(probe, key)
    report = os.environ.get("AEROLEARN_FAULT_REPORT")
    if report:
        data = {"point": point, **{k: p() for k, p in list(_probes.items())}}
        with open(report, "w") as fh:  # the page cache survives the kill: no fsync needed
            json.dump(data, fh)
    os.kill(os.getpid(), signal.SIGKILL)
