"""Field mode's thin async shell: the operator's gamepad drives the daemon, no plan.

:class:`FieldSession` is a session for :meth:`Daemon.run` (like the scripted plan of
:mod:`aerolearn.experiments.session`). It reads the gamepad — on the tick while an
episode flies (``Daemon.on_pad``), by polling between episodes — turns readings into
events (:func:`~aerolearn.daemon.field_machine.pad_events`), and carries out what the pure
:func:`~aerolearn.daemon.field_machine.step` returns: an episode flown with the daemon's
own ``fly_episode`` (in a task, so ABORT is heard meanwhile), a training with
``Daemon.train`` in the background, an abort, a keep, a discard
(``Recorder.discard_episode``), a line for the operator. Every handler is synchronous, so
an event is handled where it arises, in order.

State survives restarts because it lives in the data dir: the dataset (continued, the
discarded episodes gone from it) and the newest good policy; :meth:`FieldSession.run`
says so in one line.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections.abc import Callable, Coroutine
from dataclasses import dataclass, field, replace
from typing import Any

from aerolearn.core.types import EpisodeKind, GamepadState, StartPose
from aerolearn.daemon.field_machine import (
    KIND_NAME,
    Abort,
    Action,
    Discard,
    EpisodeEnded,
    Epochs,
    Event,
    FieldState,
    Fly,
    Keep,
    PadEdges,
    Say,
    Train,
    TrainingDone,
    pad_events,
    step,
)
from aerolearn.daemon.flight import ABORT_HOLD
from aerolearn.daemon.service import Daemon, EpisodeSpec, EpisodeStats
from aerolearn.daemon.settings import AppConfig
from aerolearn.learning.policy_runtime import TrainingReport
from sitl.world.pad import PadConfig
from sitl.world.starts import paper_starts

log = logging.getLogger("aerolearn.field")
PHASE = {EpisodeKind.DEMONSTRATION: "field-demo", EpisodeKind.AUTONOMOUS: "field-auto"}


@dataclass
class FieldRecord:
    """What the session did (tests, the closing summary)."""

    episodes: list[EpisodeStats] = field(default_factory=list)
    trainings: list[TrainingReport] = field(default_factory=list)
    kept: list[int] = field(default_factory=list)
    discarded: list[int] = field(default_factory=list)
    lines: list[str] = field(default_factory=list)


class FieldSession:
    """The operator's session (module doc); ``await d.run(FieldSession(d, cfg).run)``."""

    def __init__(self, d: Daemon, cfg: AppConfig,
                 out: Callable[[str], None] | None = None) -> None:
        self.d, self.cfg, self.fcfg = d, cfg, cfg.fly
        self.out = out or (lambda line: print(line, flush=True))
        self.epochs = Epochs(cfg.trainer.initial_epochs, cfg.trainer.intervention_epochs)
        self.state = FieldState(has_policy=d.policy.ready)
        self.edges = PadEdges()
        self.record = FieldRecord()
        self._flight: asyncio.Task[None] | None = None
        self._training: asyncio.Task[None] | None = None
        self._abort = ""  # an abort heard before the episode's first tick
        self._failure: BaseException | None = None  # of a flight/training task: stops it all
        starts = paper_starts(seed=cfg.session.starts_seed)
        self._starts = {EpisodeKind.DEMONSTRATION: starts.demos,
                        EpisodeKind.AUTONOMOUS: starts.rollouts}
        self._seed0 = cfg.run.seed * 100_003 + 50_000 + len(d.recorder.episode_records())

    # -- the session ----------------------------------------------------------------------
    async def run(self, d: Daemon | None = None) -> FieldRecord:
        """Until the daemon stops: poll the pad between episodes, handle every event."""
        self.say(self.resume_line())
        if self.state.has_policy:
            await self.d.calibrate_cues()
        self.d.on_pad = self._on_tick_pad
        waited_s = math.inf
        period_s = 1.0 / self.fcfg.poll_hz
        try:
            if not self.state.has_policy and self._trainable():  # e.g. killed mid-training
                self.state = replace(self.state, training=())  # the machine knows it runs
                self._train(Train(self.epochs.initial, ()))
            while True:
                if self._failure is not None:
                    raise self._failure
                if not self._ticking():
                    self._feed(self.d.gamepad.read(self.d.clock.now()))
                    waited_s = self._nag(waited_s, period_s)
                await asyncio.sleep(period_s)  # a person's pace: the wall clock
        finally:
            self.d.on_pad = None
            for task in (self._flight, self._training):
                if task is not None and not task.done():
                    task.cancel()
                    with contextlib.suppress(asyncio.CancelledError, Exception):
                        await task

    def resume_line(self) -> str:
        """One line: what the data dir holds and what flies."""
        records = self.d.recorder.episode_records()
        buf = self.d.recorder.buffer
        policy = (f"flying stored policy v{self.d.policy.version}" if self.d.policy.ready
                  else "no policy yet: fly demonstrations")
        root = self.d.recorder.root
        if not records:
            return f"aerolearn fly: new dataset in {root}; {policy}"
        return (f"aerolearn fly: continuing {root}: {len(records)} episodes, "
                f"{buf.human_count} human samples; {policy}")

    def _ticking(self) -> bool:
        return bool(self.d.phase)  # an episode's tick reads the pad (on_pad)

    def _nag(self, waited_s: float, period_s: float) -> float:
        """Say every ``wait_message_s`` that nothing arms without a gamepad."""
        if self.state.pad_connected or not self.fcfg.require_gamepad:
            return math.inf
        if waited_s >= self.fcfg.wait_message_s:
            self.say("waiting for a gamepad: nothing arms until one is connected "
                     f"([gamepad] {self._wanted()})")
            return 0.0
        return waited_s + period_s

    def _wanted(self) -> str:
        g = self.cfg.gamepad
        if g.device_name:
            return f"device_name {g.device_name!r}"
        return f"device_index {g.device_index}"

    # -- events in ------------------------------------------------------------------------
    def _on_tick_pad(self, pad: GamepadState) -> None:
        self._feed(pad)
        if self._abort and self.d.end_episode_now(self._abort):
            self._abort = ""

    def _feed(self, pad: GamepadState) -> None:
        self.edges, events = pad_events(self.edges, pad.connected, pad.buttons)
        for ev in events:
            self.handle(ev)

    def handle(self, event: Event) -> None:
        """One event through the state machine; its actions carried out at once."""
        self.state, actions = step(self.state, event, self.fcfg, self.epochs)
        for a in actions:
            self._act(a)

    # -- actions out ----------------------------------------------------------------------
    def _act(self, a: Action) -> None:
        if isinstance(a, Say):
            self.say(a.text)
        elif isinstance(a, Fly):
            self._flight = self._spawn(self._fly(a.kind), "field-episode")
        elif isinstance(a, Abort):
            reason = f"{ABORT_HOLD}: operator" if a.mode == "hold" else "abort (land): operator"
            self.say(f"ABORT: {'holding' if a.mode == 'hold' else 'landing'}")
            if not self.d.end_episode_now(reason):
                self._abort = reason  # still setting up: ends at its first tick
        elif isinstance(a, Keep):
            self.record.kept.append(a.index)
            self.say(f"episode {a.index} kept")
        elif isinstance(a, Discard):
            human = self.d.recorder.discard_episode(a.index, "operator: discard button")
            self.record.discarded.append(a.index)
            self.say(f"episode {a.index} discarded ({human} human samples out of the "
                     "training data)")
        elif isinstance(a, Train):
            self._train(a)

    def _spec(self, kind: EpisodeKind) -> EpisodeSpec:
        n = self.state.episodes
        starts: tuple[StartPose, ...] = self._starts[kind]
        demo = kind == EpisodeKind.DEMONSTRATION
        return EpisodeSpec(kind=kind, start=starts[n % len(starts)], seed=self._seed0 + n,
                           phase=PHASE[kind], pad=PadConfig(motion="static"), pilot_mode="off",
                           controller="human" if demo else "policy")

    async def _fly(self, kind: EpisodeKind) -> None:
        self.say(f"starting an episode: {KIND_NAME[kind]}")
        stats = await self.d.fly_episode(self._spec(kind))
        self._abort = ""
        self.record.episodes.append(stats)
        self.handle(EpisodeEnded(stats.index, kind, stats.human_ticks, episode_summary(stats)))

    def _train(self, a: Train) -> None:
        self.say(f"training {a.epochs} epochs in the background on "
                 f"{self.d.recorder.buffer.human_count} human samples")
        self._training = self._spawn(self._run_training(a.epochs), "field-train")

    def _spawn(self, coro: Coroutine[Any, Any, None], name: str) -> asyncio.Task[None]:
        task = asyncio.create_task(coro, name=name)
        task.add_done_callback(self._task_done)
        return task

    def _task_done(self, task: asyncio.Task[None]) -> None:
        if not task.cancelled() and task.exception() is not None and self._failure is None:
            self._failure = task.exception()

    async def _run_training(self, epochs: int) -> None:
        first = not self.d.policy.ready
        report = await self.d.train(epochs)
        self.record.trainings.append(report)
        if report.accepted and first:
            await self.d.calibrate_cues()
        self.handle(TrainingDone(report.accepted, report.version, str(report)))

    def _trainable(self) -> bool:
        return self.d.recorder.buffer.human_count >= 2 * self.cfg.trainer.batch_size

    def say(self, line: str) -> None:
        self.record.lines.append(line)
        log.info("%s", line)
        self.out(line)


def episode_summary(st: EpisodeStats) -> str:
    """One line per finished field episode."""
    o = st.outcome
    kind = KIND_NAME.get(st.spec.kind, st.spec.kind.name.lower())
    if o is None:
        how = "no outcome"
    elif o.landed:
        where = "on the pad" if o.on_pad else "off the pad"
        how = f"landed {where}, r={100 * o.r_m:.1f} cm, {o.duration_s:.1f} s"
    else:
        how = f"{o.reason}, {o.duration_s:.1f} s"
    inter = f", {st.interventions} take-overs ({st.intervention_s:.1f} s)" \
        if st.interventions else ""
    policy = f"policy v{st.policy_version}" if st.policy_version >= 0 else "no policy"
    return (f"episode {st.index} ({kind}): {how}; {st.human_ticks} human ticks of "
            f"{st.ticks}{inter}; {policy}")
