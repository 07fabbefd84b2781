"""Uncertainty → operator cue (lit LED count, buzzer): thresholds, calibration, debouncing.

Pure functions, no hardware. The paper lights "an accumulative number of lights ...
commensurate to the model uncertainty" and sounds a buzzer "beyond a maximum threshold";
its thresholds were "set heuristically based on the estimated uncertainties obtained from
the demonstration flights". :func:`calibrate` makes that heuristic explicit and repeatable:
after the first training, the policy's MC-dropout uncertainty is evaluated on the
demonstration states (the states a human showed it — by construction "familiar"), and the
thresholds are placed at quantiles of that distribution. With the defaults the first LED is
lit on half of the familiar ticks, the second on 20 %, the third on 5 %, and the buzzer on
1 %: anything the buzzer flags is rarer than the rarest familiar state.

Chatter: an uncertainty hovering on a threshold would flicker a LED and stutter the buzzer
at the tick rate. :func:`step_cue` adds release hysteresis (a level, once reached, drops
only when the uncertainty falls ``hysteresis_frac`` below its threshold) and a minimum
buzzer on-time, so a buzz is always long enough to be heard as one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from aerolearn.core.config import check_increasing, check_positive, check_range
from aerolearn.core.errors import ConfigError
from aerolearn.core.types import CueState


@dataclass(frozen=True, slots=True)
class CueThresholds:
    """Uncertainty thresholds: one per LED (strictly increasing) and the buzzer's."""

    led_thresholds: tuple[float, ...]
    buzzer_threshold: float

    def __post_init__(self) -> None:
        if not self.led_thresholds:
            raise ConfigError("led_thresholds", "needs at least one threshold", value=())
        for i, t in enumerate(self.led_thresholds):
            if not math.isfinite(t) or t < 0.0:
                raise ConfigError(f"led_thresholds[{i}]", f"got {t!r}; must be finite, >= 0")
        check_increasing("led_thresholds", self.led_thresholds)
        if not math.isfinite(self.buzzer_threshold):
            raise ConfigError("buzzer_threshold", f"got {self.buzzer_threshold!r}; must be finite")
        check_range("buzzer_threshold", self.buzzer_threshold, self.led_thresholds[-1], None)

    @property
    def n_leds(self) -> int:
        return len(self.led_thresholds)


def _count_above(u: float, levels: Sequence[float], prev: int, hysteresis_frac: float) -> int:
    """How many of ``levels`` ``u`` exceeds; the ``prev`` lowest release only below t·(1-h)."""
    n = 0
    for k, t in enumerate(levels):
        limit = t * (1.0 - hysteresis_frac) if k < prev else t
        if u > limit:
            n = k + 1
        else:
            break
    return n


def cue_for(
    uncertainty: float,
    thresholds: CueThresholds,
    alert: bool = False,
    prev: CueState | None = None,
    hysteresis_frac: float = 0.0,
) -> CueState:
    """The cue for one uncertainty value: one more LED per exceeded threshold, buzzer above
    the buzzer threshold. NaN/inf uncertainty or ``alert`` → every LED and the buzzer.

    With ``prev`` and ``hysteresis_frac`` > 0, levels already shown in ``prev`` release
    only once the uncertainty falls that fraction below their threshold.
    """
    n = thresholds.n_leds
    if alert or not math.isfinite(uncertainty):
        return CueState(leds=n, buzzer=True, n_leds=n, uncertainty=uncertainty, alert=True)
    h = hysteresis_frac if prev is not None else 0.0
    prev_leds = prev.leds if prev is not None and not prev.alert else 0
    prev_buzz = 1 if prev is not None and prev.buzzer and not prev.alert else 0
    leds = _count_above(uncertainty, thresholds.led_thresholds, prev_leds, h)
    buzzer = _count_above(uncertainty, (thresholds.buzzer_threshold,), prev_buzz, h) == 1
    return CueState(leds=leds, buzzer=buzzer, n_leds=n, uncertainty=uncertainty, alert=False)


@dataclass(frozen=True, slots=True)
class CueDebounce:
    """Anti-chatter settings for :func:`step_cue` (0 disables each)."""

    hysteresis_frac: float = 0.1
    min_buzzer_on_s: float = 0.5

    def __post_init__(self) -> None:
        check_range("hysteresis_frac", self.hysteresis_frac, 0.0, 0.9)
        check_range("min_buzzer_on_s", self.min_buzzer_on_s, 0.0, 10.0)


@dataclass(frozen=True, slots=True)
class CueMemory:
    """What :func:`step_cue` remembers between ticks."""

    shown: CueState = field(default_factory=CueState)
    buzzer_on_since_s: float = -math.inf


def step_cue(
    memory: CueMemory,
    uncertainty: float,
    thresholds: CueThresholds,
    now_s: float,
    debounce: CueDebounce,
    alert: bool = False,
) -> tuple[CueMemory, CueState]:
    """One tick of the debounced cue: :func:`cue_for` with hysteresis plus min buzzer on-time."""
    cue = cue_for(uncertainty, thresholds, alert, memory.shown, debounce.hysteresis_frac)
    since = memory.buzzer_on_since_s
    if cue.buzzer and not memory.shown.buzzer:
        since = now_s
    elif not cue.buzzer and memory.shown.buzzer and now_s - since < debounce.min_buzzer_on_s:
        cue = CueState(cue.leds, True, cue.n_leds, cue.uncertainty, cue.alert)
    return CueMemory(shown=cue, buzzer_on_since_s=since), cue


def _finite(values: Sequence[float] | np.ndarray) -> np.ndarray:
    raw: np.ndarray = np.asarray(values, dtype=float).ravel()
    arr: np.ndarray = raw[np.isfinite(raw)]
    if arr.size < 2:
        raise ValueError(f"need at least 2 finite uncertainty values, got {arr.size}")
    return arr


def _thresholds_from(arr: np.ndarray, led_q: Sequence[float], buzzer_q: float) -> CueThresholds:
    """Quantiles → thresholds, nudged up where ties (flat data) would make them equal."""
    leds: list[float] = []
    for q in led_q:
        t = max(0.0, float(np.quantile(arr, q)))
        if leds and t <= leds[-1]:
            t = float(np.nextafter(leds[-1], math.inf))
        leds.append(t)
    buzzer = max(float(np.quantile(arr, buzzer_q)), leds[-1])
    return CueThresholds(led_thresholds=tuple(leds), buzzer_threshold=buzzer)


def calibrate(
    uncertainties_from_demo_flights: Sequence[float] | np.ndarray,
    quantiles: Sequence[float] = (0.5, 0.8, 0.95),
    buzzer_quantile: float = 0.99,
) -> CueThresholds:
    """Thresholds at quantiles of the policy's uncertainty on the demonstration states.

    One LED per entry of ``quantiles`` (strictly increasing, in (0, 1)); the buzzer at
    ``buzzer_quantile`` (>= the last LED quantile). Non-finite values are ignored.
    """
    qs = tuple(float(q) for q in quantiles)
    if not qs:
        raise ConfigError("quantiles", "needs at least one quantile", value=qs)
    for q in (*qs, buzzer_quantile):
        check_range("quantiles", q, 0.0, 1.0)
    check_increasing("quantiles", qs)
    check_range("buzzer_quantile", buzzer_quantile, qs[-1], 1.0)
    return _thresholds_from(_finite(uncertainties_from_demo_flights), qs, buzzer_quantile)


def recalibrate_to_rate(
    uncertainties: Sequence[float] | np.ndarray, target_buzzer_rate: float, n_leds: int
) -> CueThresholds:
    """Thresholds that make the buzzer fire on ``target_buzzer_rate`` of the given ticks.

    Meant for after a policy update: interventions shrink the uncertainty (≈5× in the
    paper), so thresholds fixed on the first policy would fall silent and stop asking for
    help. Pass the updated policy's uncertainty on recent flown ticks. The buzzer sits at
    quantile ``q_b = 1 - rate``; the LEDs at quantiles evenly spaced from
    ``q_lo = min(0.5, q_b / 2)`` towards ``q_b`` (``q_lo + (q_b - q_lo)·k/n_leds``).
    """
    check_range("target_buzzer_rate", target_buzzer_rate, 1e-6, 0.999)
    check_positive("n_leds", n_leds)
    q_b = 1.0 - target_buzzer_rate
    q_lo = min(0.5, q_b / 2.0)
    led_q = [q_lo + (q_b - q_lo) * k / n_leds for k in range(n_leds)]
    return _thresholds_from(_finite(uncertainties), led_q, q_b)
