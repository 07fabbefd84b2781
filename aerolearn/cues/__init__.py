"""Operator cues: the `CueSink` interface, its config, and the backend registry.

A backend is picked by ``CueConfig.type``; :data:`CUE_SINKS` maps each name to an import
string ``"module:Class"`` that is imported only when that backend is chosen, so gpiozero is
never imported on a laptop that uses the terminal sink. Every backend class is built as
``Class(cfg, **deps)`` (``deps``: e.g. ``stream=`` / ``time_fn=`` for the terminal sink,
``pin_factory=`` for gpiozero).

What the LEDs and buzzer *mean* is decided by the pure :mod:`aerolearn.cues.levels`; a sink
only shows a :class:`~aerolearn.core.types.CueState`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from aerolearn.core.config import check_choice, check_positive, check_range, load_backend
from aerolearn.core.errors import ConfigError
from aerolearn.core.types import CueState

CUE_SINKS: dict[str, str] = {
    "gpiozero": "aerolearn.cues.gpiozero_cues:GpioCueSink",
    "terminal": "aerolearn.cues.terminal_cues:TerminalCueSink",
    "null": "aerolearn.cues.null_cues:NullCueSink",
}


class CueSink(Protocol):
    """Shows the cue to the operator."""

    def show(self, cue: CueState) -> None:
        """Display ``cue``; never blocks (called at up to 50 Hz on the tick path)."""
        ...

    def close(self) -> None:
        """All LEDs and the buzzer off, resources released; safe to call twice."""
        ...


@dataclass(frozen=True, slots=True)
class CueConfig:
    """Which cue backend and how it is wired.

    ``led_pins`` are BCM GPIO numbers, lowest level first; ``active_high`` = the pin drives
    the LED on when high (False for LEDs wired to 3V3 and sinking into the pin); same for
    the buzzer. The terminal sink rewrites its line at most ``terminal_rate_hz`` times a
    second on a TTY and prints a plain line every ``terminal_line_period_s`` (or on a level
    change) otherwise. (Thresholds and debouncing are levels' business, not the sink's.)
    """

    type: str = "null"
    led_pins: tuple[int, ...] = (17, 27, 22)
    buzzer_pin: int = 23
    active_high: bool = True
    buzzer_active_high: bool = True
    terminal_rate_hz: float = 10.0
    terminal_line_period_s: float = 1.0
    terminal_bar_width: int = 20

    def __post_init__(self) -> None:
        check_choice("type", self.type, CUE_SINKS)
        if not self.led_pins:
            raise ConfigError("led_pins", "needs at least one pin", value=self.led_pins)
        pins = (*self.led_pins, self.buzzer_pin)
        for i, p in enumerate(pins):
            check_range(f"led_pins[{i}]" if i < len(self.led_pins) else "buzzer_pin", p, 0, 53)
        if len(set(pins)) != len(pins):
            raise ConfigError("led_pins", f"pins must be distinct, got {list(pins)}", value=pins)
        check_positive("terminal_rate_hz", self.terminal_rate_hz)
        check_range("terminal_rate_hz", self.terminal_rate_hz, None, 100.0,
                    "Hz; a terminal redraw faster than this only flickers")
        check_positive("terminal_line_period_s", self.terminal_line_period_s)
        check_range("terminal_line_period_s", self.terminal_line_period_s, None, 60.0, "s")
        check_range("terminal_bar_width", self.terminal_bar_width, 1, 200)



def make_cue_sink(cfg: CueConfig, **deps: Any) -> CueSink:
    """Build the backend ``cfg.type`` names (its hardware package is imported only now)."""
    cls = load_backend(CUE_SINKS[cfg.type])
    sink: CueSink = cls(cfg, **deps)
    return sink
