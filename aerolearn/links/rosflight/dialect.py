"""The ROSflight MAVLink dialects as Python modules, generated from the XML beside this file.

Two firmware generations are supported: **2.x** (``rosflight.xml``, the default; the
firmware of ``../shared/rosflight-sil``) and **1.x** (``rosflight_v1.xml``). They share
HEARTBEAT, ATTITUDE_QUATERNION, SMALL_IMU/BARO/RANGE, ROSFLIGHT_CMD(_ACK), PARAM_*,
ROSFLIGHT_VERSION, TIMESYNC and STATUSTEXT, and differ in OFFBOARD_CONTROL (1.x: x, y, z, F;
2.x: ``u[10]``) and ROSFLIGHT_STATUS (``rc_override`` uint8 vs uint16): so a board's
ROSFLIGHT_STATUS passes the CRC of exactly one of them (:func:`detect_version`).

pymavlink does not ship ROSflight's dialect, and generated code does not belong in the
repository, so :func:`load_dialect` builds it on first use and caches it:

* **how**: ``python -m pymavlink.tools.mavgen --lang=Python3 --wire-protocol=1.0 -o OUT.py
  rosflight.xml`` (mavgen validates the XML against its schema first), run with this
  interpreter into a temporary file that is then renamed into place — so concurrent first
  uses (parallel tests, two processes) never see a half-written module;
* **where**: ``$XDG_CACHE_HOME/aerolearn/`` if set, else ``<tempdir>/aerolearn-cache-<uid>/``,
  as ``rosflight_<sha256 of the XML, 16 hex>.py`` — editing the XML gives a new file, so a
  stale module is never imported;
* **when**: at the first :func:`load_dialect` call of a process (about a second when the
  cache is cold, a plain import afterwards); the module is then kept for the process.

The module is imported under the name ``aerolearn_rosflight_<hash>`` and returned; use its
``MAVLink`` class (wire protocol 1.0: 0xFE frames, no MAVLink 2 extensions).
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from types import ModuleType

from aerolearn.core.errors import LinkError

XML_PATHS = {"2": Path(__file__).with_name("rosflight.xml"),
             "1": Path(__file__).with_name("rosflight_v1.xml")}
XML_PATH = XML_PATHS["2"]
VERSIONS = tuple(XML_PATHS)
#: companion and board identities on a ROSflight link (the firmware's component id is 250)
FIRMWARE_COMPONENT_ID = 250


def cache_dir() -> Path:
    """Where generated dialect modules are kept (see the module docstring)."""
    xdg = os.environ.get("XDG_CACHE_HOME")
    if xdg:
        return Path(xdg) / "aerolearn"
    uid = os.getuid() if hasattr(os, "getuid") else 0
    return Path(tempfile.gettempdir()) / f"aerolearn-cache-{uid}"


def xml_digest(xml_path: Path = XML_PATH) -> str:
    return hashlib.sha256(xml_path.read_bytes()).hexdigest()[:16]


def generate(xml_path: Path, out_py: Path, *, timeout_s: float = 120.0) -> None:
    """Run mavgen on ``xml_path``; the module appears at ``out_py`` atomically."""
    out_py.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out_py.parent) as tmp:
        tmp_py = Path(tmp) / out_py.name
        cmd = [sys.executable, "-m", "pymavlink.tools.mavgen", "--lang=Python3",
               "--wire-protocol=1.0", "-o", str(tmp_py), str(xml_path)]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s,
                              check=False)
        if proc.returncode != 0 or not tmp_py.exists():
            detail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
            raise LinkError("rosflight", f"mavgen failed on {xml_path}: {' | '.join(detail)}")
        os.replace(tmp_py, out_py)


def load_dialect(version: str = "2") -> ModuleType:
    """The generated dialect module of firmware ``version`` ("1" or "2")."""
    if version not in XML_PATHS:
        raise LinkError("rosflight", f"unknown ROSflight dialect {version!r} "
                        f"(known: {', '.join(VERSIONS)})")
    return load_dialect_file(XML_PATHS[version])


def detect_version(data: bytes) -> str | None:
    """The dialect whose CRC accepts a ROSFLIGHT_STATUS in ``data``, else None.

    Messages common to both dialects decode under either, so only the status (sent at
    10 Hz by every ROSflight firmware) tells the generations apart.
    """
    for version in VERSIONS:
        mav = load_dialect(version).MAVLink(None, 255, 0)
        mav.robust_parsing = True
        msgs = mav.parse_buffer(data) or []
        if any(m.get_type() == "ROSFLIGHT_STATUS" for m in msgs):
            return version
    return None


@functools.lru_cache(maxsize=4)
def load_dialect_file(xml_path: Path) -> ModuleType:
    """The generated dialect module for ``xml_path`` (generating it on a cold cache)."""
    digest = xml_digest(xml_path)
    out_py = cache_dir() / f"rosflight_{digest}.py"
    if not out_py.exists():
        generate(xml_path, out_py)
    name = f"aerolearn_rosflight_{digest}"
    spec = importlib.util.spec_from_file_location(name, out_py)
    if spec is None or spec.loader is None:
        raise LinkError("rosflight", f"cannot import generated dialect {out_py}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
