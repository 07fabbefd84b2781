"""The session's live status line: episode, authority, uncertainty bar, LEDs, buzzer.

On a TTY one line is rewritten in place (at most ``rate_hz`` times per wall second); the
per-episode log lines and the closing table are printed above it. On a pipe or a log file
only the per-episode lines appear, so CI logs stay short.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

from aerolearn.core.console import console_for
from aerolearn.core.types import CueState, Sample, Source
from aerolearn.cues.terminal_cues import render_line

_SOURCE = {Source.HUMAN: "HUMAN ", Source.POLICY: "policy", Source.BASELINE: "base. ",
           Source.FAILSAFE: "HOLD  "}


class LiveStatus:
    """Rate-limited status line (see module docstring)."""

    def __init__(self, stream: TextIO | None = None, rate_hz: float = 10.0) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.console = console_for(self.stream)  # the terminal's one writer
        self.tty = self.console.tty
        self._gap_s = 1.0 / rate_hz
        self._last = -1.0
        self._scale = 0.0

    def tick(self, sample: Sample, cue: CueState, phase: str = "") -> None:
        """Called by the daemon every tick; draws at most ``rate_hz`` times a second."""
        if not self.tty:
            return
        now = time.monotonic()
        if now - self._last < self._gap_s:
            return
        self._last = now
        if cue.uncertainty == cue.uncertainty:  # not NaN
            self._scale = max(self._scale, cue.uncertainty)
        who = _SOURCE.get(Source(sample.source), "?")
        line = (f"ep {sample.episode_index:3d} {phase:>9s} t={sample.t_s:7.1f}s {who} "
                f"{render_line(cue, 16, self._scale)}")
        self.console.set_live("status", line)

    def clear(self) -> None:
        """Erase the live line before a normal line is printed."""
        self.console.clear_live("status")
