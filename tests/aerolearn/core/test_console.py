"""The terminal's one writer, on a real pseudo-terminal: the session status and the cue
sink share one live line, log records (also from another thread) are printed whole above
it, nothing of the live line is left behind on screen, and a pipe gets plain lines only.

The child process writes to the pty's slave end; the test reads the master end and
replays the bytes through a minimal terminal model (carriage return, erase-line, newline,
autowrap at the window width) to get the screen a person would see."""

from __future__ import annotations

import fcntl
import io
import logging
import os
import pty
import struct
import subprocess
import sys
import termios
from collections.abc import Callable
from pathlib import Path

from aerolearn.core.console import Console, ConsoleHandler

ROOT = Path(__file__).resolve().parents[3]
COLS = 80

CHILD = r"""
import logging, sys, threading
from aerolearn.core.types import CueState, Sample, Source, EpisodeKind
from aerolearn.cues import CueConfig
from aerolearn.cues.terminal_cues import TerminalCueSink
from aerolearn.daemon.status import LiveStatus

h = logging.StreamHandler(sys.stderr)
h.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
logging.getLogger().addHandler(h)
log = logging.getLogger("aerolearn.link")
live = LiveStatus(sys.stderr, rate_hz=1e9)
sink = TerminalCueSink(CueConfig(type="terminal", terminal_rate_hz=100.0), stream=sys.stderr)
for i in range(200):
    cue = CueState(leds=i % 4, n_leds=3, buzzer=i % 7 == 0, uncertainty=0.001 * i)
    s = Sample(t_s=0.02 * i, episode_index=3, frame_index=i, kind=EpisodeKind.AUTONOMOUS,
               source=Source.POLICY if i % 3 else Source.HUMAN, state=(1.0, 2.0, 3.0),
               action=(0.0, 0.0, 0.0, 0.0))
    live.tick(s, cue, "rollout")
    sink.show(cue)
    if i % 50 == 25:
        log.warning("warning %d from the link", i)
    if i == 120:
        t = threading.Thread(target=lambda: log.error("error from another thread"))
        t.start(); t.join()
live.clear()
sink.close()
print("DONE", file=sys.stderr)
"""

WARNINGS = [f"WARNING aerolearn.link: warning {i} from the link" for i in (25, 75, 125, 175)]


def _env() -> dict[str, str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("COLUMNS", None)
    return env


def test_one_writer_on_a_pty(screen: Callable[..., list[str]]) -> None:
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, COLS, 0, 0))
    proc = subprocess.Popen([sys.executable, "-c", CHILD], stdin=slave, stdout=slave,
                            stderr=slave, env=_env(), cwd=ROOT, close_fds=True)
    os.close(slave)
    chunks = []
    try:
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: the child closed its end
                break
            if not data:
                break
            chunks.append(data)
    finally:
        os.close(master)
        rc = proc.wait(timeout=60)
    raw = b"".join(chunks).decode()
    assert rc == 0, raw[-2000:]
    assert raw.count("\x1b[K") > 200  # the live line really was drawn and redrawn
    shown = [ln for ln in screen(raw, COLS) if ln]
    assert [ln for ln in shown if "warning" in ln] == WARNINGS  # each whole, on its own line
    assert "ERROR aerolearn.link: error from another thread" in shown
    assert shown[-2].endswith("(cues off)") and shown[-1] == "DONE"
    # nothing of the live line stayed on screen: no status text, no cue fragments
    assert not [ln for ln in shown if "rollout" in ln or "LED [" in ln and "cues off" not in ln]


def test_a_pipe_gets_plain_lines_only() -> None:
    res = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True,
                         env=_env(), cwd=ROOT, timeout=60)
    assert res.returncode == 0, res.stderr
    assert "\r" not in res.stderr and "\x1b" not in res.stderr
    lines = res.stderr.splitlines()
    assert [ln for ln in lines if "warning" in ln] == WARNINGS
    assert "rollout" not in res.stderr  # the session status line is for terminals only
    assert lines[-1] == "DONE"


class TTY(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_logging_is_adopted_while_live_and_given_back(
        screen: Callable[..., list[str]]) -> None:
    stream = TTY()
    root = logging.getLogger()
    h = logging.StreamHandler(stream)
    h.setLevel(logging.WARNING)
    root.addHandler(h)
    con = Console(stream)
    try:
        con.set_live("a", "LIVE-A")
        con.set_live("b", "LIVE-B")
        assert h not in root.handlers
        adopted = [x for x in root.handlers if isinstance(x, ConsoleHandler)]
        assert len(adopted) == 1 and adopted[0].level == logging.WARNING
        logging.getLogger("t").warning("above")
        assert screen(stream.getvalue()) == ["above", "LIVE-A | LIVE-B"]
        con.close()
        assert h in root.handlers and not [x for x in root.handlers
                                           if isinstance(x, ConsoleHandler)]
        assert screen(stream.getvalue()) == ["above", ""]
    finally:
        root.removeHandler(h)
        con.close()
