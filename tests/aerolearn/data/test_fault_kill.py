"""kill -9 of a lockstep daemon while the previous episode's metadata is being written.

The fault hook (aerolearn.data.faults) stops the dataset-file thread inside the write of
``.info.json.tmp`` for 0.3 s of wall time, records how many ticks the recorder had taken
by then, and SIGKILLs the process. Lockstep flies many times faster than the wall clock,
so those 0.3 s are seconds of flight: the next episode's ticks must not wait behind the
metadata write, and at most 1 s of episode time (50 ticks at 50 Hz) may be lost.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

from aerolearn.data.dataset import episode_files, read_episode
from aerolearn.data.recorder import Recorder

CONFIG = """
[run]
inference_deadline_s = 0.5
[link]
type = "sim"
pacing = "lockstep"
[session]
demos = 3
rollouts = 0
intervention_episodes = 0
final_rollouts = false
live_status = false
"""
TICK_HZ = 50.0


def test_kill9_at_the_metadata_write_loses_at_most_one_second_of_flight(
        tmp_path: Path) -> None:
    cfg, run, report = tmp_path / "ls.toml", tmp_path / "run", tmp_path / "fault.json"
    cfg.write_text(CONFIG)
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "AEROLEARN_FAULT_KILL_AT": "meta-write",
           "AEROLEARN_FAULT_DELAY_S": "0.3", "AEROLEARN_FAULT_REPORT": str(report)}
    proc = subprocess.run(
        [sys.executable, "-m", "aerolearn.cli", "run", "--config", str(cfg),
         "--data-dir", str(run)], env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == -signal.SIGKILL, proc.stdout + proc.stderr
    at_kill = json.loads(report.read_text())["recorder"]
    open_ep, recorded = at_kill["episode"], at_kill["recorded"]
    assert open_ep is not None and open_ep >= 1, at_kill  # killed while flying the next one
    first = episode_files(run / "dataset")[0]
    n_first = len(read_episode(first))  # the episode whose metadata was being written

    with Recorder.open(run / "dataset", 3) as rec:
        assert not rec.recovery.errors, rec.recovery
        spans = {e.episode_index: e.length for e in rec.buffer.episodes()}
        assert set(spans) >= set(range(open_ep)), spans  # every ended episode is there
        assert spans[0] == n_first > 100
        lost = recorded - len(rec.buffer)
    files = episode_files(run / "dataset")
    assert all(len(read_episode(p)) for p in files.values())  # no 0-row episode files
    print(f"kill at meta-write: episode {open_ep} open, {recorded} ticks recorded, {lost} lost "
          f"({lost / TICK_HZ:.2f} s of episode time)")
    # (lost < 0: the loop took a few more ticks between the probe and the kill's arrival)
    assert lost <= TICK_HZ * 1.0
