"""kill -9 of the running daemon: earlier episodes intact, the open one recovered to ≤ 1 s.

The daemon runs in real-time pacing here so that its clock is the wall clock, which is
what the journal's guarantee is about (batches every 0.1 s, fsync at least every 1 s).
"""

from __future__ import annotations

import hashlib
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

from aerolearn.data.recorder import Recorder

CONFIG = """
[run]
inference_deadline_s = 0.02
[link]
type = "sim"
pacing = "realtime"
[session]
demos = 3
rollouts = 0
intervention_episodes = 0
final_rollouts = false
live_status = false
"""


def _wait_for(path: Path, proc: subprocess.Popen[str], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        assert proc.poll() is None, (
            f"daemon exited early: {proc.stdout.read() if proc.stdout else ''}"
        )
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.05)


def _start_daemon(tmp_path: Path, run: Path) -> subprocess.Popen[str]:
    """``aerolearn run`` in real-time pacing (CONFIG) in a child process, output piped."""
    cfg = tmp_path / "rt.toml"
    cfg.write_text(CONFIG)
    return subprocess.Popen(
        [sys.executable, "-m", "aerolearn.cli", "run", "--config", str(cfg),
         "--data-dir", str(run)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def test_kill9_mid_episode_loses_at_most_one_second(tmp_path: Path) -> None:
    run = tmp_path / "run"
    proc = _start_daemon(tmp_path, run)
    try:
        assert proc.stdout is not None
        origin = None
        for line in proc.stdout:
            m = re.search(r"daemon clock t=0 at unix ([0-9.]+)", line)
            if m:
                origin = float(m.group(1))
                break
        assert origin is not None, "daemon did not report its clock origin"
        first = run / "dataset" / "data" / "episode_000000.parquet"
        _wait_for(first, proc, timeout_s=60.0)
        time.sleep(2.5)  # well into the second demonstration
        digest = hashlib.sha256(first.read_bytes()).hexdigest()
        os.kill(proc.pid, signal.SIGKILL)
        killed_unix = time.time()
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if proc.stdout is not None:
            proc.stdout.close()

    assert hashlib.sha256(first.read_bytes()).hexdigest() == digest
    with Recorder.open(run / "dataset", 3) as rec:
        spans = {e.episode_index: e for e in rec.buffer.episodes()}
        assert set(spans) == {0, 1}
        assert spans[0].length > 100  # a whole landing at 50 Hz
        recovered = rec.buffer.episode_arrays(1)
        assert len(recovered) > 50
        assert (recovered.frame_index == range(len(recovered))).all()
        last_unix = origin + float(recovered.t_s[-1])
    assert killed_unix - last_unix <= 1.0, f"lost {killed_unix - last_unix:.2f} s"


def test_sigterm_saves_the_open_episode_and_exits(tmp_path: Path) -> None:
    run = tmp_path / "run"
    with _start_daemon(tmp_path, run) as proc:
        first = run / "dataset" / "data" / "episode_000000.parquet"
        _wait_for(first, proc, timeout_s=60.0)
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 130, out
    assert "Traceback" not in out
    second = run / "dataset" / "data" / "episode_000001.parquet"
    assert second.exists(), "the interrupted episode was not written on shutdown"
    assert not list((run / "dataset" / "journal").glob("*.journal"))
    with Recorder.open(run / "dataset", 3) as rec:
        assert {e.episode_index for e in rec.buffer.episodes()} == {0, 1}
