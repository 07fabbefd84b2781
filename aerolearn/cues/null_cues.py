"""Cue sink that shows nothing (headless runs, batch evaluation)."""

from __future__ import annotations

from typing import Any

from aerolearn.core.types import CueState


class NullCueSink:
    """Accepts every cue and does nothing; counts what it was shown, for tests."""

    def __init__(self, cfg: Any = None, **_deps: Any) -> None:
        self.shown = 0
        self.closed = False

    def show(self, cue: CueState) -> None:
        self.shown += 1

    def close(self) -> None:
        self.closed = True
