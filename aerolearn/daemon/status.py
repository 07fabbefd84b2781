"""The session's live status line: the operator's one view of what the daemon does and why.

One line, e.g.::

    rollout 3/6 ep 12 t=  4.2s HOLD:stale_pad | unc 1.2e-03 [####|##..|....] LED **. BUZZ
    | pad 1.23m alt 1.50m link 20ms padobs 340ms | v3 live | P 120 H 3 HOLD 10 miss 0 clamp 5

- phase n/N (from the session's plan), the episode, the *episode* time;
- authority (HUMAN / POLICY / BASE / HOLD) and, on a hold, why (:class:`HoldReason`);
- the uncertainty bar on a **fixed, calibrated scale**: full scale is the buzzer threshold
  of the cue levels in force (configured, then re-placed by each calibration), each ``|``
  is an LED threshold, ``>`` after the bar means past the buzzer threshold; so the same
  bar means the same cue in every episode (the old bar was relative to the worst seen);
- LEDs and buzzer as shown to the operator; distance to the pad (horizontal) and the
  altitude estimate; link (vehicle telemetry) and pad-estimate age; trainer state;
  this episode's tick counters (policy, human, hold, deadline misses, envelope clamps).

The fields are in order of importance: the console cuts the line at the terminal's width
(it must never wrap), so a narrow terminal loses the counters first.

On a TTY it is the ``status`` slot of the console's live line (:mod:`aerolearn.core.console`,
the terminal's one writer: log records are printed above it, never through it), redrawn at
most ``rate_hz`` times a wall second; while it is shown the terminal cue sink leaves its
own slot empty (one bar, not two). Not on a TTY: the same text as a plain line at most
every ``plain_period_s`` wall seconds (none in the first period), so CI logs and the
systemd journal get a heartbeat, not one line per tick.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, TextIO

from aerolearn.core.console import console_for
from aerolearn.core.types import Authority, CueState, HoldReason, Sample, Source
from aerolearn.cues.levels import CueThresholds
from aerolearn.cues.terminal_cues import CUE_SLOT

if TYPE_CHECKING:
    from aerolearn.daemon.service import Daemon

_SOURCE = {Source.HUMAN: "HUMAN", Source.POLICY: "POLICY", Source.BASELINE: "BASE",
           Source.FAILSAFE: "HOLD"}
BAR_WIDTH = 16


@dataclass(frozen=True, slots=True)
class StatusView:
    """Everything the status line shows (built per tick, rendered by :func:`render_status`)."""

    sample: Sample
    cue: CueState
    phase: str = ""
    phase_n: int = 0  # 1-based position in the phase (0: unknown)
    phase_total: int = 0
    episode_time_s: float = math.nan
    thresholds: CueThresholds | None = None
    pad_distance_m: float = math.nan
    altitude_m: float = math.nan
    trainer: str = ""
    ticks_policy: int = 0
    ticks_human: int = 0
    ticks_hold: int = 0
    misses: int = 0
    clamps: int = 0


def uncertainty_bar(u: float, th: CueThresholds | None, width: int = BAR_WIDTH) -> str:
    """``[####|##..|....]`` with full scale = the buzzer threshold, ``|`` at each LED
    threshold and ``>`` past full scale; NaN (no estimate) → ``[ no estimate ]`` (pure)."""
    if th is None or th.buzzer_threshold <= 0.0:
        return "[" + "?" * width + "] "
    if not math.isfinite(u):
        return "[" + "no estimate".center(width) + "] "
    full = th.buzzer_threshold
    filled = max(0, min(width, round(width * u / full)))
    cells = ["#" if i < filled else "." for i in range(width)]
    for t in th.led_thresholds:
        k = round(width * t / full)
        if 0 < k < width:
            cells[k] = "|"
    return "[" + "".join(cells) + "]" + (">" if u > full else " ")


def _who(s: Sample) -> str:
    who = _SOURCE.get(Source(s.source), "?")
    if s.source == Source.FAILSAFE or s.hold_reason != HoldReason.NONE:
        try:
            why = HoldReason(s.hold_reason).label
        except ValueError:
            why = "?"
        return f"{who}:{why}"
    if s.authority == Authority.LOCKOUT:
        return f"{who}:lockout"
    return who


def _m(x: float) -> str:
    return f"{x:.2f}m" if math.isfinite(x) else "--"


def _ms(x: float) -> str:
    if math.isinf(x):
        return "none"
    return f"{round(1000 * x) + 0:d}ms" if math.isfinite(x) else "--"


def render_status(v: StatusView) -> str:
    """The status text (pure; ASCII, no control characters)."""
    s, c = v.sample, v.cue
    n = f" {v.phase_n}/{v.phase_total}" if v.phase_n and v.phase_total else ""
    t = f"{v.episode_time_s:6.1f}s" if math.isfinite(v.episode_time_s) else "    --"
    leds = "*" * c.leds + "." * max(0, c.n_leds - c.leds)
    u_est = s.uncertainty  # this tick's estimate (NaN: none), not the cue's 0 stand-in
    u = f"{u_est:.1e}" if math.isfinite(u_est) else "   --  "
    buzz = "BUZZ" if c.buzzer else "    "
    alert = " !!" if c.alert else ""
    gp = ""
    if s.authority >= 0:  # recorded: the gamepad's state
        gp = " gamepad " + (("TRIG" if s.gamepad_trigger else "ok") if s.gamepad_connected
                            else "LOST")
    return (f"{v.phase or '-'}{n} ep {s.episode_index} t={t} {_who(s)} | "
            f"unc {u} {uncertainty_bar(u_est, v.thresholds)} LED {leds} {buzz}{alert} | "
            f"pad {_m(v.pad_distance_m)} alt {_m(v.altitude_m)} link {_ms(s.telemetry_age_s)} "
            f"padobs {_ms(s.pad_obs_age_s)}{gp} | {v.trainer or '-'} | "
            f"P {v.ticks_policy} H {v.ticks_human} HOLD {v.ticks_hold} miss {v.misses} "
            f"clamp {v.clamps}")


def trainer_state(d: Daemon) -> str:
    """``training (v3 live)``, ``v3 live`` or ``no policy``."""
    live = f"v{d.policy.version} live" if d.policy.ready else "no policy"
    return f"training ({live})" if getattr(d.policy, "training", False) else live


def daemon_view(d: Daemon, sample: Sample, phase_n: int = 0, phase_total: int = 0) -> StatusView:
    """The status of daemon ``d`` after recording ``sample`` (reads, changes nothing)."""
    snap, ep = d.last_snapshot, d.episode_stats
    dist = alt = math.nan
    if snap is not None:
        alt = snap.altitude_est_m
        if snap.target is not None:
            dist = math.hypot(*snap.target.pad_rel_heading_m[:2])
    src = ep.source_ticks if ep is not None else {}
    return StatusView(
        sample=sample, cue=d.cue, phase=d.phase, phase_n=phase_n, phase_total=phase_total,
        episode_time_s=sample.t_s - d.episode_t0_s, thresholds=d.thresholds,
        pad_distance_m=dist, altitude_m=alt, trainer=trainer_state(d),
        ticks_policy=src.get(Source.POLICY, 0) + src.get(Source.BASELINE, 0),
        ticks_human=src.get(Source.HUMAN, 0), ticks_hold=src.get(Source.FAILSAFE, 0),
        misses=ep.deadline_missed_ticks if ep is not None else 0,
        clamps=ep.clamped_ticks if ep is not None else 0,
    )


class LiveStatus:
    """Rate-limited status line (see module docstring)."""

    def __init__(self, stream: TextIO | None = None, rate_hz: float = 10.0,
                 plain_period_s: float = 10.0) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.console = console_for(self.stream)  # the terminal's one writer
        self.tty = self.console.tty
        self._gap_s = 1.0 / rate_hz
        self._plain_s = plain_period_s
        self._last = -math.inf
        self._phase = ("", 0, 0)

    def set_phase(self, name: str, n: int, total: int) -> None:
        """The session is about to fly episode ``n`` (1-based) of ``total`` of ``name``."""
        self._phase = (name, n, total)

    def on_tick(self, d: Daemon, sample: Sample) -> None:
        """``Daemon.on_tick`` observer: show the daemon's state (rate limited)."""
        if self._due():
            name, n, total = self._phase
            if name != d.phase:
                n = total = 0
            self._show(render_status(daemon_view(d, sample, n, total)))

    def tick(self, sample: Sample, cue: CueState, phase: str = "") -> None:
        """A line from one sample alone (no daemon at hand: tools, tests)."""
        if self._due():
            self._show(render_status(StatusView(sample=sample, cue=cue, phase=phase)))

    def _due(self) -> bool:
        now = time.monotonic()
        if self._last == -math.inf and not self.tty:
            self._last = now  # plain lines: the first one after a whole period
            return False
        gap = self._gap_s if self.tty else self._plain_s
        if self._plain_s <= 0 and not self.tty or now - self._last < gap:
            return False
        self._last = now
        return True

    def _show(self, text: str) -> None:
        if self.tty:
            self.console.clear_live(CUE_SLOT)  # one bar on screen: the terminal sink's goes
            self.console.set_live("status", text)
        else:
            self.console.line(text)

    def clear(self) -> None:
        """Erase the live line before a normal line is printed."""
        self.console.clear_live("status")
