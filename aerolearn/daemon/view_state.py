"""The ground-station view's data: its ``[view]`` settings, the per-tick slot, the messages.

Pure data and pure functions (no sockets), so the tick path's part is one assignment: the
tick hands :meth:`ViewSlot.offer` a :class:`ViewFrame` of values it has already computed
(all immutable), and the view's own task (:mod:`aerolearn.daemon.view`) turns the newest
one into a compact JSON message about 10 times a wall second. Authority changes are kept
per tick (the only per-tick work besides the assignment), so the timeline is exact even
when the daemon ticks far faster than the view sends (lockstep).

Messages (JSON objects, ``type`` first): ``hello`` on connect (settings, recent history,
outcomes so far), ``tick`` (the newest tick), ``outcome`` (an episode ended).
"""

from __future__ import annotations

import json
import math
from collections import deque
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

from aerolearn.core.config import check_range
from aerolearn.core.errors import ConfigError
from aerolearn.core.types import CueState, Sample, Source
from aerolearn.cues.levels import CueThresholds
from aerolearn.daemon.episode import EpisodeSpec, vehicle_from_pad_ned_m
from aerolearn.daemon.telemetry import Snapshot
from aerolearn.data.dataset import EpisodeRecord
from aerolearn.links.mavlink_target import LOOPBACK_HOSTS

SOURCE_NAMES = {Source.HUMAN: "human", Source.POLICY: "policy",
                Source.BASELINE: "baseline", Source.FAILSAFE: "hold"}
"""Authority as the page names it (``hold``: the failsafe zero-velocity command)."""


@dataclass(frozen=True)
class ViewConfig:
    """``[view]``: the live web page the daemon serves (off unless enabled)."""

    enabled: bool = False
    host: str = "127.0.0.1"
    port: int = 8765  # 0: any free port (tests)
    allow_remote: bool = False  # a non-loopback host shows the flight to the network
    rate_hz: float = 10.0  # messages per wall second
    history_s: float = 60.0  # of ticks sent to a page that connects late (its window)
    max_clients: int = 8
    max_buffer_kib: int = 256  # a client this far behind is dropped

    def __post_init__(self) -> None:
        check_range("port", self.port, 0, 65535)
        if not self.allow_remote and self.host not in LOOPBACK_HOSTS:
            raise ConfigError("host", f"{self.host!r} is not loopback; set "
                              "view.allow_remote = true to serve the view to the network",
                              value=self.host)
        check_range("rate_hz", self.rate_hz, 0.5, 50.0, "messages/s; a page redraws at ~10")
        check_range("history_s", self.history_s, 0.0, 3600.0, "s of ticks for a late page")
        check_range("max_clients", self.max_clients, 1, 64)
        check_range("max_buffer_kib", self.max_buffer_kib, 16, 65536)


class ViewFrame(NamedTuple):
    """What one tick computed, as the view needs it (every field immutable)."""

    sample: Sample
    snap: Snapshot
    reason: str  # the arbiter's (why HOLD, why human)
    cue: CueState
    thresholds: CueThresholds
    spec: EpisodeSpec
    episode_t0_s: float


class ViewHook(Protocol):
    """What the daemon sees of the view: a non-blocking hand-over and a task to run."""

    url: str  # where the page is served

    def offer(self, frame: ViewFrame) -> None: ...

    async def run(self, daemon: Any) -> None: ...


class ViewSlot:
    """Latest-value slot between the tick (:meth:`offer`) and the view's task (:meth:`take`).

    ``offer`` never blocks and never allocates more than one bounded deque entry (on an
    authority change)."""

    def __init__(self, max_changes: int = 4096) -> None:
        self.latest: ViewFrame | None = None
        self._changes: deque[tuple[float, int, int]] = deque(maxlen=max_changes)
        self._last: tuple[int, int] = (-1, -1)  # (episode, source) of the last offer
        self._taken: ViewFrame | None = None

    def offer(self, frame: ViewFrame) -> None:
        """Tick path: keep ``frame`` as the newest; note an authority change."""
        s = frame.sample
        key = (s.episode_index, int(s.source))
        if key != self._last:
            self._last = key
            self._changes.append((s.t_s, key[1], s.episode_index))
        self.latest = frame

    @property
    def pending(self) -> bool:
        """A frame offered and not taken yet."""
        return self.latest is not None and self.latest is not self._taken

    def take(self) -> tuple[ViewFrame, list[tuple[float, int, int]]] | None:
        """The newest frame and the authority changes since the last take (None: nothing new)."""
        frame = self.latest
        if frame is None or frame is self._taken:
            return None
        self._taken = frame
        changes = list(self._changes)
        self._changes.clear()
        return frame, changes


def num(x: float, digits: int | None = None) -> float | None:
    """A JSON-safe number: None for NaN/inf (JSON has neither), optionally rounded."""
    if not math.isfinite(x):
        return None
    return round(x, digits) if digits is not None else float(x)


def tick_message(frame: ViewFrame, changes: list[tuple[float, int, int]]) -> dict[str, Any]:
    """The ``tick`` message of ``frame``; ``changes``: authority changes since the last one,
    as ``[t_s, source, episode]`` (one per first tick of a new authority)."""
    s, snap, cue, thr = frame.sample, frame.snap, frame.cue, frame.thresholds
    return {
        "type": "tick", "t_s": s.t_s, "ep_t_s": num(s.t_s - frame.episode_t0_s, 3),
        "episode": s.episode_index, "frame": s.frame_index, "kind": s.kind.name.lower(),
        "phase": frame.spec.phase, "controller": frame.spec.controller,
        "source": SOURCE_NAMES[Source(s.source)], "reason": frame.reason,
        "u": num(s.uncertainty), "leds": cue.leds, "n_leds": cue.n_leds,
        "buzzer": cue.buzzer, "alert": cue.alert, "version": s.policy_version,
        "thr": {"leds": list(thr.led_thresholds), "buzzer": thr.buzzer_threshold},
        "veh": vehicle_view(snap), "truth": truth_view(s),
        "age": {"veh": num(snap.vehicle_age_s, 3), "pad": num(snap.target_age_s, 3)},
        "auth": [[t, SOURCE_NAMES[Source(src)], ep] for t, src, ep in changes],
    }


def vehicle_view(snap: Snapshot) -> dict[str, Any] | None:
    """The daemon's own estimate: vehicle from the pad centre (NED, m), altitude, heading."""
    v = snap.vehicle
    if v is None:
        return None
    rel = vehicle_from_pad_ned_m(v, snap.target) if snap.target is not None else None
    return {"n": num(rel[0], 3) if rel else None, "e": num(rel[1], 3) if rel else None,
            "alt": num(snap.altitude_est_m, 3), "yaw": num(v.yaw_rad, 3),
            "vz": num(snap.vz_up_est_mps, 3), "landed": v.landed}


def truth_view(s: Sample) -> dict[str, Any] | None:
    """The simulator's truth (vehicle from pad, NED), when the link has one."""
    (vn, ve, vd), (pn, pe, _) = s.truth_vehicle_pos_ned_m, s.truth_pad_pos_ned_m
    if not all(math.isfinite(c) for c in (vn, ve, vd, pn, pe)):
        return None
    return {"n": round(vn - pn, 3), "e": round(ve - pe, 3), "alt": round(-vd, 3)}


def outcome_message(rec: EpisodeRecord) -> dict[str, Any]:
    """The ``outcome`` message of one stored episode (its record in episodes.jsonl)."""
    o = rec.outcome
    base = {"type": "outcome", "episode": rec.episode_index, "kind": rec.kind.name.lower(),
            "note": rec.meta.note, "ticks": rec.length, "interrupted": rec.interrupted,
            "human_ticks": rec.source_counts[Source.HUMAN],
            "hold_ticks": rec.source_counts[Source.FAILSAFE]}
    if o is None:
        return {**base, "landed": False, "on_pad": False, "r_m": None, "reason": "interrupted"}
    return {**base, "landed": o.landed, "on_pad": o.on_pad, "in_base": o.in_base_square,
            "x_m": num(o.x_m, 3), "y_m": num(o.y_m, 3), "r_m": num(o.r_m, 3),
            "speed_mps": num(o.touchdown_speed_mps, 3), "duration_s": num(o.duration_s, 2),
            "reason": o.reason}


def hello_text(pad_size_m: float, base_square_m: float, tick_hz: float,
               history: list[str], outcomes: list[dict[str, Any]]) -> str:
    """What a page gets on connect: the pad's geometry, recent ticks (already encoded: a
    late page costs the loop a string join, not a re-encoding), every outcome so far."""
    head = json.dumps({"type": "hello", "pad_size_m": pad_size_m,
                       "base_square_m": base_square_m, "tick_hz": tick_hz,
                       "outcomes": outcomes})
    return f'{head[:-1]}, "history": [{", ".join(history)}]}}'
