"""The terminal's one writer: a live line at the bottom, every other line printed above it.

On a TTY the live line is made of named slots (the session status, the cue sink, ...)
joined with `` | `` and cut to the terminal's width, so it never wraps (a wrapped line
cannot be rewritten with ``\\r`` and leaves fragments). A log record or any other normal
line erases the live line, is printed whole, and the live line is drawn again under it.
While a live line is shown, the root logger's stream handlers on the same stream are
swapped for :class:`ConsoleHandler` (same format and level), so warnings land above the
status, never through it — also handlers added after the live line appeared (checked on
every redraw), and logging's last-resort handler (used when no handler is configured at
all, and writing to stderr); :meth:`Console.close` gives them back. On a pipe or a file
there is no live line at all: normal lines only, so logs stay plain.

One instance per stream (:func:`console_for`); a lock makes it safe from any thread
(MAVSDK's log callback runs on its own).
"""

from __future__ import annotations

import logging
import shutil
import sys
import threading
from typing import TextIO

ERASE = "\r\x1b[K"
_consoles: dict[int, Console] = {}
_registry_lock = threading.Lock()


class Console:
    """See the module docstring."""

    def __init__(self, stream: TextIO, tty: bool | None = None) -> None:
        self.stream = stream
        if tty is None:
            isatty = getattr(stream, "isatty", None)
            tty = bool(isatty()) if callable(isatty) else False
        self.tty = tty
        self._lock = threading.RLock()
        self._slots: dict[str, str] = {}
        self._drawn = False
        self._swapped: list[tuple[logging.Handler, ConsoleHandler]] = []
        self._adopted = False
        self._last_resort: logging.Handler | None = None  # logging.lastResort we replaced

    # -- the live line --------------------------------------------------------------------
    def set_live(self, slot: str, text: str) -> None:
        """Show ``text`` in ``slot`` of the live line (TTY only; ignored elsewhere)."""
        if not self.tty:
            return
        with self._lock:
            self._adopt_logging()
            self._slots[slot] = text
            self._redraw()

    def has_live(self, slot: str) -> bool:
        """Whether ``slot`` is part of the live line now."""
        with self._lock:
            return bool(self._slots.get(slot))

    def clear_live(self, slot: str | None = None) -> None:
        """Drop one slot (or all) from the live line."""
        with self._lock:
            if slot is None:
                self._slots.clear()
            elif self._slots.pop(slot, None) is None:
                return  # not shown: nothing to redraw
            if self.tty:
                self._redraw()

    def live_text(self) -> str:
        width = max(20, shutil.get_terminal_size((100, 24)).columns - 1)
        return " | ".join(t for t in self._slots.values() if t)[:width]

    # -- normal lines ---------------------------------------------------------------------
    def line(self, text: str) -> None:
        """Print ``text`` as whole line(s) above the live line."""
        with self._lock:
            try:
                if self._drawn:
                    self.stream.write(ERASE)
                    self._drawn = False
                self.stream.write(text.rstrip("\n") + "\n")
                if self.tty and self._slots:
                    self._draw()
                self.stream.flush()
            except (OSError, ValueError):  # closed stream: nothing to show on
                pass

    def close(self) -> None:
        """Erase the live line and hand the logging handlers back."""
        with self._lock:
            self._slots.clear()
            if self._drawn:
                self.stream.write(ERASE)
                self.stream.flush()
                self._drawn = False
            self._restore_logging()

    # -- internals ------------------------------------------------------------------------
    def _redraw(self) -> None:
        try:
            if self._drawn or self._slots:
                self.stream.write(ERASE)
                self._drawn = False
            if self._slots:
                self._draw()
            self.stream.flush()
        except (OSError, ValueError):
            pass

    def _draw(self) -> None:
        text = self.live_text()
        if text:
            self.stream.write(text)
            self._drawn = True

    def _adopt_logging(self) -> None:
        self._adopted = True
        root = logging.getLogger()
        last = logging.lastResort
        if self._last_resort is None and last is not None and self.stream is sys.stderr \
                and not isinstance(last, ConsoleHandler):
            ch = ConsoleHandler(self)
            ch.setLevel(last.level)
            self._last_resort, logging.lastResort = last, ch
        for h in list(root.handlers):
            if isinstance(h, logging.StreamHandler) and not isinstance(h, ConsoleHandler) \
                    and getattr(h, "stream", None) is self.stream \
                    and not isinstance(h, logging.FileHandler):
                ch = ConsoleHandler(self)
                ch.setLevel(h.level)
                ch.setFormatter(h.formatter)
                for f in h.filters:
                    ch.addFilter(f)
                root.removeHandler(h)
                root.addHandler(ch)
                self._swapped.append((h, ch))

    def _restore_logging(self) -> None:
        root = logging.getLogger()
        for old, ch in self._swapped:
            root.removeHandler(ch)
            root.addHandler(old)
        self._swapped.clear()
        if self._last_resort is not None:
            logging.lastResort, self._last_resort = self._last_resort, None
        self._adopted = False


class ConsoleHandler(logging.Handler):
    """A logging handler that prints each record above the console's live line."""

    def __init__(self, console: Console) -> None:
        super().__init__()
        self.console = console

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.console.line(self.format(record))
        except Exception:  # logging must never raise into the caller
            self.handleError(record)


def console_for(stream: TextIO | None = None) -> Console:
    """The one console of ``stream`` (default: stderr), created on first use."""
    s = stream if stream is not None else sys.stderr
    with _registry_lock:
        c = _consoles.get(id(s))
        if c is None or c.stream is not s:
            c = _consoles[id(s)] = Console(s)
        return c
