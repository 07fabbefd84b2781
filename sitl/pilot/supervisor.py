"""The simulated pilot as a supervisor: when to take over from the policy, when to hand back.

Pure decisions over :class:`SupervisorState`, kept apart from :mod:`sitl.pilot` (perception,
landing strategy, hands), whose :class:`~sitl.pilot.SimulatedPilot` calls :func:`supervise`
once per tick in ``mode="supervise"`` and holds the trigger only while intervening.

The pilot decides to take over when the buzzer sounds, when ≥ ``takeover_leds`` LEDs stay
lit for ``takeover_leds_hold_s``, on an alert, or when the vehicle heads off (distance to
the pad growing, too far, or low off the pad); the takeover happens ``reaction_delay_s``
later. It releases once the error has been small for ``release_hold_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from aerolearn.core.types import CueState
from sitl.pilot.config import PilotConfig, PilotView

INF = math.inf


@dataclass(frozen=True, slots=True)
class SupervisorState:
    """The supervisor's memory; times in seconds, ``INF`` meaning "not (yet)"."""

    intervening: bool = False
    started_s: float = -INF  # start of the current intervention
    released_s: float = -INF  # end of the last intervention
    pending_s: float = INF  # when an already decided takeover happens
    reason: str = ""  # why the current / pending takeover
    leds_since_s: float = INF  # since when >= takeover_leds LEDs are lit
    off_since_s: float = INF  # since when the distance to the pad keeps growing
    small_since_s: float = INF  # since when the error is small (while intervening)


def _since(cond: bool, since_s: float, t_s: float) -> float:
    return min(since_s, t_s) if cond else INF


def takeover_reason(t_s: float, cue: CueState, view: PilotView, st: SupervisorState,
                    cfg: PilotConfig) -> str:
    """Why the pilot decides to take over now, or "" if it does not."""
    if cfg.takeover_on_buzzer and cue.buzzer:
        return "buzzer"
    if cfg.takeover_on_alert and cue.alert:
        return "alert"
    if t_s - st.leds_since_s >= cfg.takeover_leds_hold_s:
        return "leds"
    if t_s - st.off_since_s >= cfg.heads_off_hold_s:
        return "heads_off"
    if view.distance_m > cfg.too_far_m:
        return "too_far"
    if view.altitude_m < cfg.too_low_altitude_m and view.distance_m > cfg.too_low_radius_m:
        return "too_low"
    return ""


def supervise(st: SupervisorState, t_s: float, cue: CueState, view: PilotView,
              cfg: PilotConfig) -> SupervisorState:
    """One supervision step: decide, take over after the reaction delay, release."""
    lit = cfg.takeover_leds > 0 and cue.leds >= cfg.takeover_leds
    off = view.closing_mps > cfg.heads_off_growth_mps \
        and view.distance_m > cfg.heads_off_min_distance_m
    st = replace(st, leds_since_s=_since(lit, st.leds_since_s, t_s),
                 off_since_s=_since(off, st.off_since_s, t_s))
    if st.intervening:
        rel_speed = math.hypot(view.rel_vel_fwd_mps, view.rel_vel_right_mps)
        small = view.distance_m < cfg.release_radius_m and rel_speed < cfg.release_speed_mps
        st = replace(st, small_since_s=_since(small, st.small_since_s, t_s))
        if (t_s - st.small_since_s >= cfg.release_hold_s
                and t_s - st.started_s >= cfg.min_intervention_s):
            return replace(st, intervening=False, released_s=t_s, small_since_s=INF,
                           leds_since_s=INF, off_since_s=INF)
        return st
    if st.pending_s <= t_s:
        return replace(st, intervening=True, started_s=t_s, pending_s=INF, small_since_s=INF)
    if st.pending_s == INF and t_s - st.released_s >= cfg.retake_cooldown_s:
        reason = takeover_reason(t_s, cue, view, st, cfg)
        if reason:
            return replace(st, pending_s=t_s + cfg.reaction_delay_s, reason=reason)
    return st
