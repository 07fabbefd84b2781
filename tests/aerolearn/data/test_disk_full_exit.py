"""A full disk through a whole lockstep ``aerolearn run``: the loss is reported, exit 1."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.faults  # the fault-injection suite (tests/faults/README.md)

CONFIG = """
[link]
type = "sim"
pacing = "lockstep"
[journal]
close_timeout_s = 0.5
[session]
demos = 1
rollouts = 0
intervention_episodes = 0
final_rollouts = false
live_status = false
[trainer]
initial_epochs = 1
"""


def test_flight_data_lost_to_a_full_disk_exits_non_zero(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text(CONFIG)
    env = {**os.environ, "AEROLEARN_FAULT_DISK_FULL": "1"}  # every data write: ENOSPC
    full = subprocess.run(
        [sys.executable, "-m", "aerolearn.cli", "run", "--config", str(cfg), "--data-dir",
         str(tmp_path / "run")], env=env, capture_output=True, text=True, timeout=240)
    assert full.returncode == 1, full.stdout + full.stderr
    assert "aerolearn: flight data lost:" in full.stderr and "Traceback" not in full.stderr
    assert "No space left" in full.stderr  # the journal's own error report
    print(full.stderr)
