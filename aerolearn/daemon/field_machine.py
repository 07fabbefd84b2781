"""Field mode's brain: operator events and episode outcomes in, the next actions out.

``step(state, event, cfg) -> (state, actions)`` is pure (no I/O, no clock); the async shell
(:mod:`aerolearn.experiments.field_session`) feeds it button presses, gamepad
connects/losses, episode ends and training verdicts, and carries out what it returns.

Rules (the README's "Field mode" section shows them to the operator):

- DEMO / AUTONOMOUS between episodes start that episode — not without a connected pad
  when ``require_gamepad``, and AUTONOMOUS not before a policy exists. While an episode
  flies they are ignored (one episode at a time; ABORT first).
- ABORT while flying ends the episode now (``abort = "hold"``: the vehicle holds where it
  is; ``"land"``: the link's normal landing). Between episodes it does nothing.
- An ended episode is *pending*: KEEP confirms it, DISCARD takes it out of the training
  data (deleted from the dataset's ``data/``, see Recorder.discard_episode). Starting the
  next episode keeps a pending one when ``auto_keep``. DISCARD also works on the last
  episode after it was kept; if a training already used it, the next training (asked for
  at once) leaves it out.
- Training: once ``retrain_every`` kept episodes with at least ``min_human_ticks`` human
  ticks are waiting, one training runs in the background (``initial_epochs`` for the first
  policy, ``intervention_epochs`` after); episodes kept meanwhile wait for the next one.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, replace

from aerolearn.core.config import check_choice, check_range
from aerolearn.core.types import EpisodeKind


class Op(enum.Enum):
    """An operator button (names as in the gamepad mapping's ``buttons`` table)."""

    DEMO = "demo"
    AUTONOMOUS = "autonomous"
    ABORT = "abort"
    DISCARD = "discard"
    KEEP = "keep"


@dataclass(frozen=True, slots=True)
class FieldConfig:
    """``[fly]``: how `aerolearn fly` (field mode) reacts to the operator."""

    abort: str = "hold"  # hold | land
    require_gamepad: bool = True  # no episode starts (no arming) without a connected pad
    auto_keep: bool = True  # starting the next episode keeps the pending one
    retrain_every: int = 1  # kept human episodes per training
    min_human_ticks: int = 25  # fewer human ticks: nothing to learn, no training asked
    poll_hz: float = 50.0  # gamepad polling between episodes (wall clock)
    wait_message_s: float = 10.0  # repeat "waiting for a gamepad" this often

    def __post_init__(self) -> None:
        check_choice("abort", self.abort, ("hold", "land"))
        check_range("retrain_every", self.retrain_every, 1, 1000)
        check_range("min_human_ticks", self.min_human_ticks, 0, 1_000_000)
        check_range("poll_hz", self.poll_hz, 1.0, 500.0)
        check_range("wait_message_s", self.wait_message_s, 0.5, 3600.0)


# -- events -------------------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class Pressed:
    op: Op


@dataclass(frozen=True, slots=True)
class PadChanged:
    connected: bool


@dataclass(frozen=True, slots=True)
class EpisodeEnded:
    index: int
    kind: EpisodeKind
    human_ticks: int
    summary: str


@dataclass(frozen=True, slots=True)
class TrainingDone:
    accepted: bool
    version: int
    summary: str


Event = Pressed | PadChanged | EpisodeEnded | TrainingDone


# -- actions ------------------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class Fly:
    kind: EpisodeKind


@dataclass(frozen=True, slots=True)
class Abort:
    mode: str  # hold | land


@dataclass(frozen=True, slots=True)
class Keep:
    index: int


@dataclass(frozen=True, slots=True)
class Discard:
    index: int


@dataclass(frozen=True, slots=True)
class Train:
    epochs: int
    episodes: tuple[int, ...]  # the kept episodes this training is the first to see


@dataclass(frozen=True, slots=True)
class Say:
    text: str


Action = Fly | Abort | Keep | Discard | Train | Say


# -- state --------------------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class LastEpisode:
    index: int
    kind: EpisodeKind
    human_ticks: int
    status: str = "pending"  # pending | kept | discarded
    trained: bool = False  # a training has used it


@dataclass(frozen=True, slots=True)
class FieldState:
    """What the machine remembers between events."""

    pad_connected: bool = False
    has_policy: bool = False
    flying: EpisodeKind | None = None
    aborting: bool = False
    last: LastEpisode | None = None
    waiting: tuple[int, ...] = ()  # kept human episodes no training has seen yet
    training: tuple[int, ...] | None = None  # episodes of the training in flight
    retrain: bool = False  # a discarded episode was trained on: train again
    episodes: int = 0  # flown since start


@dataclass(frozen=True, slots=True)
class Epochs:
    """Epochs of the first training and of each later one ([trainer])."""

    initial: int
    update: int


KIND_NAME = {EpisodeKind.DEMONSTRATION: "demonstration", EpisodeKind.AUTONOMOUS: "autonomous"}


def step(state: FieldState, event: Event, cfg: FieldConfig,
         epochs: Epochs) -> tuple[FieldState, tuple[Action, ...]]:
    """One event in, the new state and what to do (see the module doc)."""
    if isinstance(event, PadChanged):
        s = replace(state, pad_connected=event.connected)
        if event.connected:
            return s, (Say("gamepad connected"),)
        if not state.pad_connected:  # never had one: the wait message says it
            return s, ()
        flying = " (the vehicle holds until the trigger is pulled)" \
            if state.flying is not None else ""
        return s, (Say(f"gamepad lost{flying}"),)
    if isinstance(event, EpisodeEnded):
        last = LastEpisode(event.index, event.kind, event.human_ticks)
        s = replace(state, flying=None, aborting=False, last=last, episodes=state.episodes + 1)
        return s, (Say(f"{event.summary}; KEEP or DISCARD"),)
    if isinstance(event, TrainingDone):
        s = replace(state, training=None, has_policy=state.has_policy or event.accepted)
        s, more = _maybe_train(s, cfg, epochs)
        return s, (Say(event.summary), *more)
    return _pressed(state, event.op, cfg, epochs)


def _pressed(state: FieldState, op: Op, cfg: FieldConfig,
             epochs: Epochs) -> tuple[FieldState, tuple[Action, ...]]:
    if op == Op.ABORT:
        if state.flying is None:
            return state, (Say("abort: no episode in flight"),)
        if state.aborting:
            return state, ()
        return replace(state, aborting=True), (Abort(cfg.abort),)
    if state.flying is not None:
        what = KIND_NAME[state.flying]
        return state, (Say(f"{op.value}: ignored, a {what} episode is flying (ABORT first)"),)
    if op in (Op.DEMO, Op.AUTONOMOUS):
        return _start(state, op, cfg, epochs)
    if op == Op.KEEP:
        if state.last is None or state.last.status != "pending":
            return state, (Say("keep: no pending episode"),)
        return _keep(state, cfg, epochs)
    return _discard(state, epochs, cfg)


def _start(state: FieldState, op: Op, cfg: FieldConfig,
           epochs: Epochs) -> tuple[FieldState, tuple[Action, ...]]:
    if cfg.require_gamepad and not state.pad_connected:
        return state, (Say("not arming: no gamepad connected"),)
    if op == Op.AUTONOMOUS and not state.has_policy:
        if state.training is not None:
            why = "the first training is running"
        elif state.last is not None and state.last.status == "pending":
            why = "KEEP the last episode to train on it"
        else:
            why = "fly a demonstration and KEEP it"
        return state, (Say(f"autonomous: no policy yet ({why})"),)
    actions: tuple[Action, ...] = ()
    if cfg.auto_keep and state.last is not None and state.last.status == "pending":
        state, actions = _keep(state, cfg, epochs)
    kind = EpisodeKind.DEMONSTRATION if op == Op.DEMO else EpisodeKind.AUTONOMOUS
    return replace(state, flying=kind), (*actions, Fly(kind))


def _keep(state: FieldState, cfg: FieldConfig,
          epochs: Epochs) -> tuple[FieldState, tuple[Action, ...]]:
    last = state.last
    assert last is not None
    s = replace(state, last=replace(last, status="kept"))
    if last.human_ticks >= max(1, cfg.min_human_ticks):
        s = replace(s, waiting=(*s.waiting, last.index))
    s, more = _maybe_train(s, cfg, epochs)
    return s, (Keep(last.index), *more)


def _discard(state: FieldState, epochs: Epochs,
             cfg: FieldConfig) -> tuple[FieldState, tuple[Action, ...]]:
    last = state.last
    if last is None or last.status == "discarded":
        return state, (Say("discard: no episode to discard"),)
    used = last.trained or (state.training is not None and last.index in state.training)
    s = replace(state, last=replace(last, status="discarded"), retrain=state.retrain or used,
                waiting=tuple(i for i in state.waiting if i != last.index))
    actions: tuple[Action, ...] = (Discard(last.index),)
    if used:
        actions += (Say(f"episode {last.index} was trained on: retraining without it"),)
    s, more = _maybe_train(s, cfg, epochs)
    return s, (*actions, *more)


def _maybe_train(state: FieldState, cfg: FieldConfig,
                 epochs: Epochs) -> tuple[FieldState, tuple[Action, ...]]:
    if state.training is not None:
        return state, ()
    due = len(state.waiting) >= cfg.retrain_every or (state.retrain and state.has_policy)
    if not due:
        return state, ()
    n = epochs.update if state.has_policy else epochs.initial
    batch = state.waiting
    last = state.last
    if last is not None and last.index in batch:
        last = replace(last, trained=True)
    return replace(state, waiting=(), training=batch, retrain=False, last=last), (
        Train(n, batch),)


@dataclass(frozen=True, slots=True)
class PadEdges:
    """What the edge detector remembers of the last gamepad reading."""

    connected: bool | None = None  # None: nothing read yet
    held: frozenset[str] = frozenset()


def pad_events(prev: PadEdges, connected: bool,
               buttons: frozenset[str]) -> tuple[PadEdges, tuple[Event, ...]]:
    """Button presses (released → held edges) and connect/loss changes of one reading;
    a lost pad holds no buttons, so a button held across a reconnect presses again."""
    held = buttons if connected else frozenset()
    events: list[Event] = []
    if connected != prev.connected:
        events.append(PadChanged(connected))
    valid = {op.value for op in Op}
    events += [Pressed(Op(name)) for name in sorted(held - prev.held) if name in valid]
    return PadEdges(connected, held), tuple(events)
