"""Who flies this tick, and what is executed: a pure state machine over three authorities.

``arbitrate(state, inputs, cfg) -> (state, decision)`` is called once per control tick. The
authority is one of

- ``HUMAN`` — the operator's sticks are executed (and, in demonstration and autonomous
  episodes, recorded as human samples for the dataset D);
- ``AUTO`` — the policy (autonomous episodes) or the baseline controller (baseline
  episodes) flies; in a demonstration episode there is nothing automatic, so AUTO holds;
- ``LOCKOUT`` — the gamepad was lost: HOLD and cue loudly.

Transitions (a *live* pad is connected and its reading no older than ``pad_stale_s``):

- trigger held on a live pad → HUMAN, from any authority (an intervention when from AUTO);
- trigger released on a live pad while HUMAN → AUTO (the hand-back), except in
  demonstration episodes where, unless ``demo_requires_trigger``, the human keeps flying;
- pad not live while HUMAN → LOCKOUT; while AUTO → LOCKOUT too if ``require_supervisor``
  (the policy never flies unsupervised), else AUTO continues;
- LOCKOUT is left only by pressing the trigger on a live pad (→ HUMAN).

Re-arm rule: authority reaches the policy only through an observed held → released edge of
the trigger on a live pad (or at the start of an autonomous/baseline episode). A pad that
comes back after a loss with the trigger released — or a driver that reports "released"
by default — therefore keeps the vehicle in HOLD: the operator takes authority back by
pulling the trigger, and hands it over by letting go.

Under AUTO authority:
- telemetry or pad estimate stale → HOLD + alert; past ``land_s`` also ``request_land``
  (the caller asks the flight stack to hold/land). The human under HUMAN authority keeps
  flying on stale telemetry (they fly by sight), with the alert on and nothing recorded;
- no policy/baseline command this tick (inference missed its deadline) → the last
  command again for at most ``max_reused_ticks`` ticks, then HOLD + alert; counted.

Every HOLD names its :class:`~aerolearn.core.types.HoldReason` in ``Decision.hold_reason``
(gamepad lost / awaiting the trigger, demonstration trigger released, stale telemetry or
stale pad estimate, deadline miss, no command), chosen here where the hold is chosen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from aerolearn.core.config import check_range
from aerolearn.core.types import (
    HOLD,
    Authority,
    EpisodeKind,
    GamepadState,
    HoldReason,
    Source,
    VelocityCommand,
)
from aerolearn.gamepads.mapping import StickShape, sticks_to_command

__all__ = ["ArbiterConfig", "ArbiterInputs", "ArbiterState", "Authority", "Decision",
           "HoldReason", "arbitrate", "pad_live"]


@dataclass(frozen=True, slots=True)
class ArbiterConfig:
    """Arbiter settings. ``shape`` must be the gamepad's (``GamepadConfig.shape``)."""

    shape: StickShape = field(default_factory=StickShape)
    pad_stale_s: float = 0.3
    require_supervisor: bool = True
    demo_requires_trigger: bool = False
    learn_from_baseline: bool = False
    max_reused_ticks: int = 1

    def __post_init__(self) -> None:
        check_range("pad_stale_s", self.pad_stale_s, 0.01, 5.0,
                    "s; 0 would make every pad estimate stale, so the policy never flies")
        check_range("max_reused_ticks", self.max_reused_ticks, 0, 10)


@dataclass(frozen=True, slots=True)
class ArbiterInputs:
    """Everything the arbiter looks at in one tick.

    ``pad`` None = no gamepad reading. ``auto_cmd`` None = the policy/baseline produced no
    command in time. ``telemetry_stale`` / ``telemetry_land`` are
    ``Snapshot.stale`` / ``Snapshot.land`` of :mod:`aerolearn.daemon.telemetry`;
    ``stale_reason`` says which data is stale (``Snapshot.stale_reason``).
    ``deadline_missed``: ``auto_cmd`` is None because inference missed its deadline (else
    there was nothing to ask, e.g. no policy yet).
    """

    now_s: float
    kind: EpisodeKind
    pad: GamepadState | None
    auto_cmd: VelocityCommand | None
    telemetry_stale: bool = False
    telemetry_land: bool = False
    stale_reason: HoldReason = HoldReason.STALE_TELEMETRY
    deadline_missed: bool = False


@dataclass(frozen=True, slots=True)
class ArbiterCounters:
    """Tick and event counts of one episode."""

    ticks: int = 0
    human_ticks: int = 0
    auto_ticks: int = 0
    hold_ticks: int = 0
    interventions: int = 0  # AUTO → HUMAN
    handbacks: int = 0  # HUMAN → AUTO
    pad_losses: int = 0  # → LOCKOUT
    deadline_misses: int = 0
    stale_ticks: int = 0


@dataclass(frozen=True, slots=True)
class ArbiterState:
    """What the arbiter carries between ticks; a fresh ``ArbiterState()`` per episode."""

    authority: Authority | None = None  # None: first tick of the episode
    last_auto_cmd: VelocityCommand | None = None
    reused_ticks: int = 0
    counters: ArbiterCounters = field(default_factory=ArbiterCounters)


@dataclass(frozen=True, slots=True)
class Decision:
    """The arbiter's verdict for one tick.

    ``human_action`` is the operator's command when the human flies, else None.
    ``record_as_human``: add this tick to the training data as a human sample.
    ``alert``: cue loudly. ``request_land``: ask the flight stack to hold/land.
    ``hold_reason``: why this tick holds (NONE unless ``source`` is FAILSAFE).
    """

    source: Source
    command: VelocityCommand
    human_action: VelocityCommand | None
    record_as_human: bool
    alert: bool
    reason: str
    request_land: bool = False
    authority: Authority = Authority.AUTO
    hold_reason: HoldReason = HoldReason.NONE


def pad_live(pad: GamepadState | None, now_s: float, stale_s: float) -> bool:
    """A connected pad whose reading is recent enough to act on."""
    if pad is None or not pad.connected or not math.isfinite(pad.t_s):
        return False
    return now_s - pad.t_s <= stale_s


def _initial(kind: EpisodeKind, cfg: ArbiterConfig) -> Authority:
    demo_free = kind == EpisodeKind.DEMONSTRATION and not cfg.demo_requires_trigger
    return Authority.HUMAN if demo_free else Authority.AUTO


def _next_authority(prev: Authority, live: bool, trigger: bool, kind: EpisodeKind,
                    cfg: ArbiterConfig) -> Authority:
    if not live:
        if prev == Authority.AUTO and not cfg.require_supervisor:
            return Authority.AUTO
        return Authority.LOCKOUT
    if trigger:
        return Authority.HUMAN
    if prev == Authority.HUMAN:
        demo_free = kind == EpisodeKind.DEMONSTRATION and not cfg.demo_requires_trigger
        return Authority.HUMAN if demo_free else Authority.AUTO
    return prev


def _human(pad: GamepadState, inputs: ArbiterInputs, cfg: ArbiterConfig) -> Decision:
    cmd = sticks_to_command(pad, cfg.shape)
    learnable = inputs.kind != EpisodeKind.BASELINE or cfg.learn_from_baseline
    stale = inputs.telemetry_stale
    reason = "human authority" + (": telemetry stale, not recorded" if stale else "")
    return Decision(Source.HUMAN, cmd, cmd, learnable and not stale, stale, reason,
                    authority=Authority.HUMAN)


def _hold(reason: str, alert: bool, land: bool, authority: Authority,
          why: HoldReason) -> Decision:
    return Decision(Source.FAILSAFE, HOLD, None, False, alert, reason, land, authority, why)


def _auto(state: ArbiterState, inputs: ArbiterInputs,
          cfg: ArbiterConfig) -> tuple[ArbiterState, Decision]:
    land = inputs.telemetry_land
    if inputs.kind == EpisodeKind.DEMONSTRATION:
        return state, _hold("demonstration: trigger released", False, land, Authority.AUTO,
                            HoldReason.DEMO_TRIGGER_RELEASED)
    if inputs.telemetry_stale:
        why = "telemetry stale: land/hold requested" if land else "telemetry stale: hold"
        return replace(state, last_auto_cmd=None), _hold(why, True, land, Authority.AUTO,
                                                         inputs.stale_reason)
    src = Source.BASELINE if inputs.kind == EpisodeKind.BASELINE else Source.POLICY
    cmd = inputs.auto_cmd
    if cmd is not None:
        new = replace(state, last_auto_cmd=cmd if cmd.is_finite() else None, reused_ticks=0)
        return new, Decision(src, cmd, None, False, False, "automatic", False, Authority.AUTO)
    misses = replace(state.counters, deadline_misses=state.counters.deadline_misses + 1)
    state = replace(state, counters=misses)
    last = state.last_auto_cmd
    if last is not None and state.reused_ticks < cfg.max_reused_ticks:
        state = replace(state, reused_ticks=state.reused_ticks + 1)
        return state, Decision(src, last, None, False, False, "deadline missed: last action",
                               False, Authority.AUTO)
    if inputs.deadline_missed:
        return state, _hold("deadline missed: hold", True, False, Authority.AUTO,
                            HoldReason.DEADLINE_MISS)
    return state, _hold("no automatic command: hold", True, False, Authority.AUTO,
                        HoldReason.NO_COMMAND)


def _count(c: ArbiterCounters, prev: Authority, new: Authority, d: Decision,
           stale: bool) -> ArbiterCounters:
    return replace(
        c,
        ticks=c.ticks + 1,
        human_ticks=c.human_ticks + (d.source == Source.HUMAN),
        auto_ticks=c.auto_ticks + (d.source in (Source.POLICY, Source.BASELINE)),
        hold_ticks=c.hold_ticks + (d.source == Source.FAILSAFE),
        interventions=c.interventions + (prev == Authority.AUTO and new == Authority.HUMAN),
        handbacks=c.handbacks + (prev == Authority.HUMAN and new == Authority.AUTO),
        pad_losses=c.pad_losses + (prev != Authority.LOCKOUT and new == Authority.LOCKOUT),
        stale_ticks=c.stale_ticks + stale,
    )


def arbitrate(state: ArbiterState, inputs: ArbiterInputs,
              cfg: ArbiterConfig) -> tuple[ArbiterState, Decision]:
    """One tick of the arbiter (see the module doc for the rules)."""
    live = pad_live(inputs.pad, inputs.now_s, cfg.pad_stale_s)
    trigger = live and inputs.pad is not None and inputs.pad.trigger
    prev = state.authority if state.authority is not None else _initial(inputs.kind, cfg)
    new = _next_authority(prev, live, trigger, inputs.kind, cfg)
    if new == Authority.HUMAN and inputs.pad is not None:
        decision = _human(inputs.pad, inputs, cfg)
    elif new == Authority.LOCKOUT:
        why = HoldReason.AWAIT_TRIGGER if live else HoldReason.GAMEPAD_LOST
        decision = _hold("gamepad lost: hold until the trigger is pulled", True,
                         inputs.telemetry_land, Authority.LOCKOUT, why)
    else:
        state, decision = _auto(state, inputs, cfg)
    if new != Authority.AUTO:  # "last action" only ever means the previous tick's policy output
        state = replace(state, last_auto_cmd=None, reused_ticks=0)
    counters = _count(state.counters, prev, new, decision, inputs.telemetry_stale)
    return replace(state, authority=new, counters=counters), decision
