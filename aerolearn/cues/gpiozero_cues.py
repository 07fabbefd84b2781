"""GPIO cue sink: an LED bar graph and a buzzer through gpiozero (Raspberry Pi class boards).

Writes the pins only when the shown level changes, so calling ``show`` at the tick rate
costs a comparison. A GPIO write error never propagates into the control tick: it is
counted and logged once. ``close`` switches everything off before releasing the pins.
"""

from __future__ import annotations

import logging
import math
import warnings
from typing import Any

from gpiozero import Buzzer, LEDBarGraph
from gpiozero.exc import BadPinFactory, GPIOZeroError, PinFactoryFallback

from aerolearn.core.errors import ConfigError
from aerolearn.core.types import CueState
from aerolearn.cues import CueConfig

log = logging.getLogger(__name__)


class GpioCueSink:
    """LEDs on ``cfg.led_pins`` (lowest level first) and a buzzer on ``cfg.buzzer_pin``."""

    def __init__(self, cfg: CueConfig, *, pin_factory: Any = None) -> None:
        try:
            with warnings.catch_warnings():  # the fallback chain warns once per library
                warnings.simplefilter("ignore", PinFactoryFallback)
                self._bar = LEDBarGraph(
                    *cfg.led_pins, active_high=cfg.active_high, pin_factory=pin_factory
                )
        except BadPinFactory:
            raise ConfigError("cues.type", "'gpiozero' found no pin library: install lgpio "
                              "(pip install 'aerolearn[pi]') on the Pi, or set "
                              "GPIOZERO_PIN_FACTORY=mock to run without pins") from None
        except GPIOZeroError as exc:
            raise ConfigError("cues.led_pins", f"gpiozero refused the pins: {exc}") from None
        try:
            self._buzzer = Buzzer(
                cfg.buzzer_pin, active_high=cfg.buzzer_active_high, pin_factory=pin_factory
            )
        except GPIOZeroError as exc:
            self._bar.close()
            raise ConfigError("cues.buzzer_pin", f"gpiozero refused the pin: {exc}") from None
        except BaseException:
            self._bar.close()
            raise
        self._n_hw = len(cfg.led_pins)
        self._shown: tuple[int, bool] | None = None
        self._closed = False
        self.write_errors = 0
        self._write(0, False)

    def _lit_for(self, cue: CueState) -> int:
        """Cue level → number of physical LEDs (rescaled upwards if the counts differ)."""
        if cue.alert:
            return self._n_hw
        if cue.n_leds <= 0:
            return 0
        lit = math.ceil(cue.leds * self._n_hw / cue.n_leds)  # any level lights >= 1 LED
        return max(0, min(self._n_hw, lit))

    def _write(self, lit: int, buzz: bool) -> None:
        self._bar.lit_count = lit
        if buzz:
            self._buzzer.on()
        else:
            self._buzzer.off()
        self._shown = (lit, buzz)

    def show(self, cue: CueState) -> None:
        if self._closed:
            return
        want = (self._lit_for(cue), bool(cue.buzzer or cue.alert))
        if want == self._shown:
            return
        try:
            self._write(*want)
        except Exception:  # a cue fault must not stop the control tick
            self.write_errors += 1
            self._shown = None
            if self.write_errors == 1:
                log.exception("GPIO cue write failed; will keep retrying")

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._write(0, False)
        finally:
            try:
                self._bar.close()
            finally:
                self._buzzer.close()
