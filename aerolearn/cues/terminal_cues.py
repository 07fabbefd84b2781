"""Terminal cue sink: one live status line (uncertainty bar, LED glyphs, buzzer mark).

On a TTY it is the ``cues`` slot of the console's live line (:mod:`aerolearn.core.console`,
the terminal's one writer: log lines go above it), redrawn at most ``terminal_rate_hz``
times a second; on anything else (a log file, a pipe) a plain line is printed every
``terminal_line_period_s`` and whenever the shown level changes (but never faster than the
TTY rate), so logs stay readable. ASCII only, so any console encoding works.

The bar's full scale is the largest finite uncertainty seen so far (the sink is not told
the thresholds), so the bar reads "relative to the worst yet". While the session's status
line (:mod:`aerolearn.daemon.status`) is on the console it shows the cue itself, on the
calibrated scale, and this sink leaves its slot empty: one bar on screen, not two.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import TextIO

from aerolearn.core.console import console_for
from aerolearn.core.types import CueState
from aerolearn.cues import CueConfig

CUE_SLOT = "cues"  # this sink's slot of the console's live line


def render_line(cue: CueState, bar_width: int, full_scale: float) -> str:
    """The status text for ``cue`` (pure; no control characters)."""
    u = cue.uncertainty
    if not math.isfinite(u):
        filled = bar_width
    elif full_scale > 0.0:
        filled = max(0, min(bar_width, round(bar_width * u / full_scale)))
    else:
        filled = 0
    u_txt = f"{u:9.4g}"
    bar = "#" * filled + "." * (bar_width - filled)
    leds = "*" * cue.leds + "." * max(0, cue.n_leds - cue.leds)
    buzz = "BUZZ" if cue.buzzer else "    "
    alert = " !! ALERT" if cue.alert else ""
    return f"unc {u_txt} [{bar}] LED [{leds}] {buzz}{alert}"


class TerminalCueSink:
    """Writes the cue to ``stream`` (default: stderr)."""

    def __init__(
        self,
        cfg: CueConfig,
        *,
        stream: TextIO | None = None,
        time_fn: Callable[[], float] = time.monotonic,
    ) -> None:
        self._cfg = cfg
        self._stream = stream if stream is not None else sys.stderr
        self._time = time_fn
        isatty = getattr(self._stream, "isatty", None)
        self._tty = bool(isatty()) if callable(isatty) else False
        self._min_gap_s = 1.0 / cfg.terminal_rate_hz
        self._last_write_s = -math.inf
        self._last_level: tuple[int, bool, bool] | None = None
        self._full_scale = 0.0
        self._n_leds = 3
        self._closed = False

    def _due(self, now: float, level: tuple[int, bool, bool]) -> bool:
        since = now - self._last_write_s
        if since < self._min_gap_s * 0.999:  # tolerance: ticks land on the gap up to rounding
            return False
        if self._tty:
            return True
        return level != self._last_level or since >= self._cfg.terminal_line_period_s

    def _emit(self, text: str) -> None:
        if self._tty:  # the live line belongs to the console: one writer, logs above it
            con = console_for(self._stream)
            if con.has_live("status"):  # the status line shows the cue already
                con.clear_live(CUE_SLOT)
            else:
                con.set_live(CUE_SLOT, text)
            return
        self._stream.write(text + "\n")
        self._stream.flush()

    def show(self, cue: CueState) -> None:
        if self._closed:
            return
        self._n_leds = cue.n_leds
        if math.isfinite(cue.uncertainty):
            self._full_scale = max(self._full_scale, cue.uncertainty)
        now = self._time()
        level = (cue.leds, cue.buzzer, cue.alert)
        if not self._due(now, level):
            return
        self._emit(render_line(cue, self._cfg.terminal_bar_width, self._full_scale))
        self._last_write_s = now
        self._last_level = level

    def close(self) -> None:
        """Show the all-off state and end the line."""
        if self._closed:
            return
        self._closed = True
        try:
            off = CueState(n_leds=self._n_leds)
            text = render_line(off, self._cfg.terminal_bar_width, 0.0) + " (cues off)"
            if self._tty:
                console_for(self._stream).clear_live(CUE_SLOT)
                console_for(self._stream).line(text)
            else:
                self._emit(text)
        except (OSError, ValueError):  # stream already closed: nothing left to switch off
            pass
