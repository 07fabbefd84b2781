"""kill -9 of a lockstep ``aerolearn run`` at chosen points of the data path.

The fault hook (aerolearn.data.faults) stops the thread that reached the point for 0.3 s of
wall time (the rest of the daemon flies on), records how many ticks the recorder had taken,
and SIGKILLs the process once an episode is open again (``AEROLEARN_FAULT_UNTIL``: at a
fast machine the next episode may already have ended within the 0.3 s). Lockstep flies many
times faster than the wall clock, so those 0.3 s are seconds of flight: the next episode's
ticks must not wait behind the previous episode's files, and at most 1 s of episode time
(50 ticks at 50 Hz) may be lost.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from aerolearn.data.dataset import episode_files, read_episode, read_episodes_jsonl
from aerolearn.data.recorder import Recorder

pytestmark = pytest.mark.faults  # the fault-injection suite (tests/faults/README.md)

CONFIG = """
[run]
inference_deadline_s = 0.5
[link]
type = "sim"
pacing = "lockstep"
[session]
demos = {demos}
rollouts = {rollouts}
intervention_episodes = 0
final_rollouts = false
live_status = false
[trainer]
initial_epochs = 2
[policy]
mc_samples = 100
"""
TICK_HZ = 50.0


def _run(tmp_path: Path, point: str | None, demos: int = 3, rollouts: int = 0,
         until: str = "") -> tuple[subprocess.CompletedProcess[str], dict[str, object]]:
    cfg, report = tmp_path / "ls.toml", tmp_path / "fault.json"
    cfg.write_text(CONFIG.format(demos=demos, rollouts=rollouts))
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    if point is not None:
        env |= {"AEROLEARN_FAULT_KILL_AT": point, "AEROLEARN_FAULT_DELAY_S": "0.3",
                "AEROLEARN_FAULT_REPORT": str(report)}
        if until:
            env["AEROLEARN_FAULT_UNTIL"] = until
    proc = subprocess.run(
        [sys.executable, "-m", "aerolearn.cli", "run", "--config", str(cfg),
         "--data-dir", str(tmp_path / "run")], env=env, capture_output=True, text=True,
        timeout=240)
    return proc, (json.loads(report.read_text()) if point is not None else {})


@pytest.mark.parametrize("point", ["meta-write", "parquet-write"])
def test_kill9_while_an_episode_is_stored_loses_at_most_one_second_of_flight(
        tmp_path: Path, point: str) -> None:
    proc, report = _run(tmp_path, point, until="recorder.episode")
    assert proc.returncode == -signal.SIGKILL, proc.stdout + proc.stderr
    at_kill = report["recorder"]
    assert isinstance(at_kill, dict)
    open_ep, recorded = at_kill["episode"], at_kill["recorded"]
    assert open_ep is not None and open_ep >= 1, at_kill  # killed while flying the next one

    data = tmp_path / "run" / "dataset"
    with Recorder.open(data, 3) as rec:
        assert not rec.recovery.errors, rec.recovery
        spans = {e.episode_index: e.length for e in rec.buffer.episodes()}
        assert set(spans) >= set(range(open_ep)), spans  # every ended episode is there
        assert spans[0] > 100  # the episode being stored at the kill: whole
        lost = recorded - len(rec.buffer)
    first = read_episodes_jsonl(data / "meta" / "episodes.jsonl")[0][0]
    assert first.episode_index == 0 and not first.interrupted and first.outcome is not None
    assert all(len(read_episode(p)) for p in episode_files(data).values())  # no 0-row files
    assert not list(data.rglob(".*.tmp"))
    print(f"kill at {point}: episode {open_ep} open, {recorded} ticks recorded, {lost} lost "
          f"({lost / TICK_HZ:.2f} s of episode time)")
    # (lost < 0: the loop took a few more ticks between the probe and the kill's arrival)
    assert lost <= TICK_HZ * 1.0


def test_kill9_mid_training_then_a_restart_resumes_and_trains_again(tmp_path: Path) -> None:
    proc, _ = _run(tmp_path, "checkpoint-write", demos=2, rollouts=1)  # the first training
    assert proc.returncode == -signal.SIGKILL, proc.stdout + proc.stderr
    policies = tmp_path / "run" / "policies"
    assert not list(policies.glob("v*"))  # the version never appeared

    again, _ = _run(tmp_path, None, demos=2, rollouts=1)
    assert again.returncode == 0, again.stdout + again.stderr
    assert "resuming: 2 of 3 planned episodes" in again.stdout, again.stdout
    assert [p.name for p in policies.iterdir()] == ["v000001"]  # trained again; temp gone
    records, _ = read_episodes_jsonl(tmp_path / "run" / "dataset" / "meta" / "episodes.jsonl")
    phases = [re.search(r"phase=(\S+)", r.meta.note).group(1)  # type: ignore[union-attr]
              for r in records]
    assert phases == ["demo", "demo", "rollout"]  # the demonstrations not flown twice
    assert records[-1].meta.policy_version == 1
