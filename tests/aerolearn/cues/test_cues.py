"""Cue levels (pure), calibration, and every CueSink backend (gpiozero on MockFactory)."""

from __future__ import annotations

import io
import math
import subprocess
import sys

import numpy as np
import pytest
from gpiozero import Device
from gpiozero.pins.mock import MockFactory

from aerolearn.core.errors import ConfigError
from aerolearn.core.types import CueState
from aerolearn.cues import CUE_SINKS, CueConfig, make_cue_sink
from aerolearn.cues.gpiozero_cues import GpioCueSink
from aerolearn.cues.levels import (
    CueDebounce,
    CueMemory,
    CueThresholds,
    calibrate,
    cue_for,
    recalibrate_to_rate,
    step_cue,
)
from aerolearn.cues.terminal_cues import TerminalCueSink, render_line

TH = CueThresholds(led_thresholds=(1.0, 2.0, 3.0), buzzer_threshold=4.0)
PINS = (17, 27, 22)
BUZZ = 23


@pytest.fixture
def mock_factory():
    old = Device.pin_factory
    factory = MockFactory()
    Device.pin_factory = factory
    try:
        yield factory
    finally:
        factory.reset()
        Device.pin_factory = old


# ---- levels ------------------------------------------------------------------------------

@pytest.mark.parametrize(
    "u, leds, buzz",
    [(0.0, 0, False), (1.0, 0, False), (1.01, 1, False), (2.5, 2, False), (3.9, 3, False),
     (4.0, 3, False), (4.01, 3, True), (1e9, 3, True)],
)
def test_each_exceeded_threshold_lights_one_more_led(u, leds, buzz):
    cue = cue_for(u, TH)
    assert (cue.leds, cue.buzzer, cue.alert, cue.n_leds) == (leds, buzz, False, 3)
    assert cue.uncertainty == u


@pytest.mark.parametrize("u", [math.nan, math.inf, -math.inf])
def test_non_finite_uncertainty_is_a_loud_alert(u):
    cue = cue_for(u, TH)
    assert (cue.leds, cue.buzzer, cue.alert) == (3, True, True)


def test_alert_flag_lights_everything():
    cue = cue_for(0.0, TH, alert=True)
    assert (cue.leds, cue.buzzer, cue.alert) == (3, True, True)


def test_hysteresis_holds_a_level_until_clearly_below():
    prev = cue_for(2.5, TH)
    assert prev.leds == 2
    assert cue_for(1.9, TH, prev=prev, hysteresis_frac=0.1).leds == 2  # 1.9 > 2.0*0.9
    assert cue_for(1.79, TH, prev=prev, hysteresis_frac=0.1).leds == 1
    assert cue_for(1.9, TH).leds == 1  # no prev: plain thresholds
    assert cue_for(1.9, TH, prev=CueState(leds=1, n_leds=3), hysteresis_frac=0.1).leds == 1


def test_step_cue_keeps_the_buzzer_on_for_its_minimum_time():
    deb = CueDebounce(hysteresis_frac=0.0, min_buzzer_on_s=0.5)
    mem = CueMemory()
    mem, cue = step_cue(mem, 5.0, TH, 0.0, deb)
    assert cue.buzzer
    mem, cue = step_cue(mem, 0.5, TH, 0.2, deb)
    assert cue.buzzer and cue.leds == 0  # LEDs follow at once, the buzzer is held
    mem, cue = step_cue(mem, 0.5, TH, 0.6, deb)
    assert not cue.buzzer
    mem, cue = step_cue(mem, 5.0, TH, 0.7, deb)
    assert cue.buzzer and mem.buzzer_on_since_s == 0.7


@pytest.mark.parametrize(
    "leds, buzzer",
    [((), 1.0), ((1.0, 1.0), 2.0), ((2.0, 1.0), 3.0), ((1.0, 2.0), 1.5), ((-1.0,), 1.0),
     ((1.0,), math.nan), ((math.inf,), math.inf)],
)
def test_bad_thresholds_are_refused(leds, buzzer):
    with pytest.raises(ConfigError):
        CueThresholds(led_thresholds=leds, buzzer_threshold=buzzer)


def test_calibrate_places_thresholds_at_demo_quantiles():
    rng = np.random.default_rng(0)
    u = rng.lognormal(mean=-3.0, sigma=0.6, size=20_000)
    th = calibrate(np.append(u, [np.nan, np.inf]))
    lit = np.array([cue_for(x, th).leds for x in u])
    buzz = np.array([cue_for(x, th).buzzer for x in u])
    assert th.n_leds == 3
    assert np.mean(lit >= 1) == pytest.approx(0.5, abs=0.01)
    assert np.mean(lit >= 2) == pytest.approx(0.2, abs=0.01)
    assert np.mean(lit >= 3) == pytest.approx(0.05, abs=0.005)
    assert np.mean(buzz) == pytest.approx(0.01, abs=0.003)


def test_calibrate_on_flat_data_still_gives_valid_thresholds():
    th = calibrate([0.2] * 50)
    assert all(b > a for a, b in zip(th.led_thresholds[:-1], th.led_thresholds[1:], strict=True))
    assert th.buzzer_threshold >= th.led_thresholds[-1]
    assert cue_for(0.2, th).leds == 0  # the familiar value lights nothing


def test_calibrate_rejects_bad_input():
    with pytest.raises(ValueError):
        calibrate([np.nan, 1.0])
    with pytest.raises(ConfigError):
        calibrate([1.0, 2.0, 3.0], quantiles=(0.8, 0.5))
    with pytest.raises(ConfigError):
        calibrate([1.0, 2.0, 3.0], quantiles=(0.5, 0.9), buzzer_quantile=0.8)


@pytest.mark.parametrize("rate", [0.01, 0.05, 0.2, 0.6])
def test_recalibrate_keeps_the_buzzer_at_the_target_rate(rate):
    rng = np.random.default_rng(1)
    u = rng.gamma(2.0, 0.01, size=20_000)  # a policy after updates: smaller uncertainties
    th = recalibrate_to_rate(u, rate, n_leds=4)
    buzz = np.mean([cue_for(x, th).buzzer for x in u])
    assert th.n_leds == 4
    assert buzz == pytest.approx(rate, abs=0.01 * max(1.0, rate * 10))
    lit = [np.mean([cue_for(x, th).leds >= k for x in u]) for k in (1, 2, 3, 4)]
    assert lit == sorted(lit, reverse=True) and lit[0] > lit[-1]


# ---- gpiozero --------------------------------------------------------------------------

def _pins(factory, pins=PINS, buzz=BUZZ):
    return [factory.pin(p).state for p in pins], factory.pin(buzz).state


def test_gpio_pins_follow_the_thresholds_over_a_sweep(mock_factory):
    sink = GpioCueSink(CueConfig(type="gpiozero"))
    for u in np.linspace(0.0, 5.0, 51):
        cue = cue_for(float(u), TH)
        sink.show(cue)
        leds, buzz = _pins(mock_factory)
        assert leds == [i < cue.leds for i in range(3)], u
        assert buzz == cue.buzzer
    sink.close()
    assert _pins(mock_factory) == ([False, False, False], False)


def test_gpio_active_low_wiring_and_close_turns_all_off():
    factory = MockFactory()
    cfg = CueConfig(type="gpiozero", active_high=False, buzzer_active_high=False)
    sink = GpioCueSink(cfg, pin_factory=factory)
    assert _pins(factory) == ([True, True, True], True)  # high = off
    sink.show(cue_for(math.nan, TH))
    assert _pins(factory) == ([False, False, False], False)
    sink.close()
    sink.close()
    assert _pins(factory) == ([True, True, True], True)
    factory.reset()


def test_gpio_writes_only_on_change_and_rescales_to_its_led_count(mock_factory):
    sink = GpioCueSink(CueConfig(type="gpiozero", led_pins=(5, 6)))
    writes = []
    real = sink._write
    sink._write = lambda lit, buzz: (writes.append((lit, buzz)), real(lit, buzz))
    for _ in range(10):
        sink.show(CueState(leds=3, n_leds=3, buzzer=False))
    sink.show(CueState(leds=3, n_leds=4))  # 3/4 of 2 LEDs → 2: already shown
    sink.show(CueState(leds=1, n_leds=4))  # any non-zero level lights at least one LED
    sink.show(CueState(leds=2, n_leds=4))  # → 1: already shown
    assert writes == [(2, False), (1, False)]
    assert _pins(mock_factory, (5, 6)) == ([True, False], False)
    sink.close()


def test_gpio_write_error_is_counted_not_raised_and_close_still_turns_off(mock_factory):
    sink = GpioCueSink(CueConfig(type="gpiozero"))
    sink.show(cue_for(5.0, TH))
    boom = {"n": 0}
    real = sink._write

    def failing(lit, buzz):
        boom["n"] += 1
        raise OSError("gpio gone")

    sink._write = failing
    sink.show(cue_for(0.0, TH))  # must not raise into the tick
    assert sink.write_errors == 1
    sink._write = real
    sink.close()
    assert _pins(mock_factory) == ([False, False, False], False)


# ---- terminal ----------------------------------------------------------------------------

class FakeTime:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class TTYBuffer(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_render_line_shows_bar_leds_buzzer_and_alert():
    line = render_line(CueState(leds=2, n_leds=3, buzzer=True, uncertainty=0.5), 10, 1.0)
    assert "[#####.....]" in line and "[**.]" in line and "BUZZ" in line
    assert "ALERT" not in line
    alarm = render_line(cue_for(math.nan, TH), 10, 1.0)
    assert "[##########]" in alarm and "ALERT" in alarm and "nan" in alarm


def test_terminal_plain_stream_prints_on_change_and_periodically():
    out, clock = io.StringIO(), FakeTime()
    cfg = CueConfig(type="terminal", terminal_rate_hz=10.0, terminal_line_period_s=1.0)
    sink = TerminalCueSink(cfg, stream=out, time_fn=clock)
    for i in range(100):  # 2 s at 50 Hz, level constant
        clock.t = i * 0.02
        sink.show(cue_for(0.5, TH))
    assert out.getvalue().count("\n") == 2  # t=0 and t=1 s
    clock.t = 2.0
    sink.show(cue_for(3.5, TH))  # level change: printed at once
    clock.t = 2.02
    sink.show(cue_for(0.5, TH))  # too soon after the last line
    lines = out.getvalue().splitlines()
    assert len(lines) == 3 and "[***]" in lines[-1]
    assert "\r" not in out.getvalue()
    sink.close()
    assert "cues off" in out.getvalue().splitlines()[-1]


def test_terminal_tty_rewrites_one_line_rate_limited():
    out, clock = TTYBuffer(), FakeTime()
    sink = TerminalCueSink(CueConfig(type="terminal", terminal_rate_hz=10.0), stream=out,
                           time_fn=clock)
    for i in range(50):  # 1 s at 50 Hz
        clock.t = i * 0.02
        sink.show(cue_for(0.1 * i, TH))
    text = out.getvalue()
    assert text.count("\r") == 10 and "\n" not in text
    sink.close()
    assert out.getvalue().endswith("\n")


# ---- registry and conformance ----------------------------------------------------------

def test_cue_config_checks_its_keys():
    with pytest.raises(ConfigError, match="type"):
        CueConfig(type="lasers")
    with pytest.raises(ConfigError, match="distinct"):
        CueConfig(led_pins=(17, 17))
    with pytest.raises(ConfigError, match="buzzer_pin"):
        CueConfig(buzzer_pin=99)


@pytest.mark.parametrize("kind", sorted(CUE_SINKS))
def test_every_backend_shows_a_sweep_and_closes_twice(kind, mock_factory):
    deps = {"stream": io.StringIO()} if kind == "terminal" else {}
    sink = make_cue_sink(CueConfig(type=kind), **deps)
    for u in (0.0, 1.5, 2.5, 3.5, 4.5, math.nan, 0.0):
        sink.show(cue_for(u, TH))
    sink.close()
    sink.close()
    sink.show(cue_for(5.0, TH))  # after close: ignored, no error
    if kind == "gpiozero":
        assert _pins(mock_factory) == ([False, False, False], False)


def test_choosing_a_backend_imports_only_its_hardware_package():
    code = (
        "import sys, io\n"
        "from aerolearn.cues import CueConfig, make_cue_sink\n"
        "make_cue_sink(CueConfig(type='terminal'), stream=io.StringIO()).close()\n"
        "assert 'gpiozero' not in sys.modules, 'gpiozero imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_cue_config_loads_from_a_toml_table_with_errors_naming_the_key():
    from aerolearn.core.config import from_mapping

    cfg = from_mapping(CueConfig, {"type": "gpiozero", "led_pins": [5, 6, 13]})
    assert cfg.led_pins == (5, 6, 13) and cfg.type == "gpiozero"
    with pytest.raises(ConfigError, match=r"cues\.led_pins\[1\]"):
        from_mapping(CueConfig, {"led_pins": [5, 77]}, prefix="cues")
    with pytest.raises(ConfigError, match=r"cues\.type"):
        from_mapping(CueConfig, {"type": "viewer"}, prefix="cues")
