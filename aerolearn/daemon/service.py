"""The aerolearn daemon: one event loop, a handful of supervised tasks, one replay buffer.

Tasks (one ``asyncio.TaskGroup``; a failing task stops the daemon loudly, never silently):

* ``telemetry`` — the link's own ``run()``: telemetry intake and setpoint streaming
  (in lockstep SITL it also steps the simulator once per tick);
* ``arbiter`` — the 50 Hz tick: telemetry snapshot → gamepad → policy/baseline →
  arbitration → safety envelope → ``link.send`` → record → cue;
* ``inference`` — Monte Carlo Dropout on the newest state, answering the tick within a
  deadline in real time (a miss reuses the last action for one tick, then holds); in
  lockstep the tick always waits for the answer, so a loaded machine changes nothing;
* ``cues`` — shows the newest cue on the operator's LEDs/buzzer/terminal;
* ``trainer`` — fine-tunes the policy off the loop (worker process) when asked, validates
  and swaps the new weights in between two ticks;
* ``session`` — the episode manager driving the whole thing (:mod:`aerolearn.experiments.session`).
* ``view`` — with ``[view] enabled``: the ground-station web page and its WebSocket
  (:mod:`aerolearn.daemon.view`); the tick only fills its latest-value slot.

Every episode ends with a recorded outcome whose ``reason`` says how: the link's own end
(touchdown, crash, the SITL's time limit), ``timeout`` (``[run] max_episode_wall_s`` on
the daemon's clock: wall time in real time, simulated time in lockstep), ``failsafe``
(data that was fresh in this episode, now older than ``land_s``: the flight stack is
asked to hold, which ends the daemon's control of that flight; data not there yet at
the start is only held on), ``link lost`` or ``setup failed`` (a refused arm, a start pose
not reached). Then the link's ``end_episode`` lands as it is configured to, and the
session goes on. The failsafe hold runs inside the episode that asked for it, never later.

Nothing on the tick path blocks: disk writes go through the recorder's writer thread,
training through the trainer's worker process, and cue output through its own task.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import signal
import time
from collections.abc import Awaitable, Callable
from typing import TypeVar

import numpy as np

from aerolearn.control import LandingController
from aerolearn.core.clock import Clock
from aerolearn.core.errors import LinkError
from aerolearn.core.realtime import (
    freeze_heap,
    restore_normal_scheduling,
    set_cpus,
    set_priority,
    thaw_heap,
)
from aerolearn.core.types import (
    HOLD,
    CueState,
    EpisodeKind,
    GamepadState,
    Sample,
    VelocityCommand,
)
from aerolearn.cues import CueSink
from aerolearn.cues.levels import (
    CueMemory,
    CueThresholds,
    calibrate,
    recalibrate_to_rate,
    step_cue,
)
from aerolearn.daemon.arbiter import ArbiterInputs, ArbiterState, Decision, arbitrate
from aerolearn.daemon.envelope import apply_envelope
from aerolearn.daemon.episode import (
    EpisodeSpec,
    EpisodeStats,
    TargetRangeCheck,
    TickCounters,
    TickWhy,
    control_input,
    estimate_outcome,
    in_command_frame,
    make_sample,
    state_of,
    tick_why,
)
from aerolearn.daemon.flight import EpisodeFlow
from aerolearn.daemon.sdnotify import Notifier
from aerolearn.daemon.settings import AppConfig
from aerolearn.daemon.telemetry import Intake, Snapshot
from aerolearn.daemon.view_state import ViewFrame, ViewHook
from aerolearn.data.recorder import Recorder
from aerolearn.gamepads import Gamepad
from aerolearn.learning.policy_runtime import PolicyRuntime, TrainingReport
from aerolearn.learning.uncertainty import Estimate
from aerolearn.links.base import Link
from aerolearn.links.mavlink_target import envelope_range_m

__all__ = ["Daemon", "EpisodeSpec", "EpisodeStats", "estimate_outcome"]

log = logging.getLogger("aerolearn.service")
T = TypeVar("T")
CALIBRATION_CHUNK = 64  # states per thread call of a cue calibration (a stop waits ≤ 1 chunk)


class Daemon(EpisodeFlow):
    """Owns the tasks and the shared state; the session drives it episode by episode."""

    def __init__(
        self,
        cfg: AppConfig,
        *,
        clock: Clock,
        link: Link,
        gamepad: Gamepad,
        cues: CueSink,
        recorder: Recorder,
        policy: PolicyRuntime,
        baselines: dict[str, LandingController] | None = None,
    ) -> None:
        self.cfg = cfg
        self.clock = clock
        self.link = link
        self.gamepad = gamepad
        self.cues = cues
        self.recorder = recorder
        self.policy = policy
        self.baselines = baselines or {}
        self.dt_s = 1.0 / cfg.run.tick_hz
        self.counters = TickCounters()
        self.intake = Intake(cfg.telemetry)
        self.thresholds: CueThresholds = cfg.cue_levels.initial_thresholds()
        self.cue: CueState = CueState(n_leds=self.thresholds.n_leds)
        self._cue_memory = CueMemory(shown=self.cue)
        self._cue_changed = asyncio.Event()
        self._arbiter = ArbiterState()
        self._active = asyncio.Event()
        self._episode_done = asyncio.Event()
        self._episode: EpisodeStats | None = None
        self._end_reason = ""  # why the daemon ended the episode ("" = the link's own end)
        self._data_seen = False  # fresh data this episode (a loss needs something to lose)
        self._link_error = ""  # the link task's last LinkError (real time: restarted)
        self.link_errors = 0
        self.failsafe_requests_s: list[float] = []  # daemon-clock times of hold/land requests
        self._nan_state = (math.nan,) * cfg.features.n_inputs
        env = cfg.envelope
        self.target_check = TargetRangeCheck(envelope_range_m(env.geofence_half_m, env.ceiling_m))
        self._last_snapshot: Snapshot | None = None
        self._episode_t0_s = 0.0
        self._infer_q: asyncio.Queue[tuple[tuple[float, ...], asyncio.Future[Estimate]]] = (
            asyncio.Queue(maxsize=1)
        )
        self._stop = asyncio.Event()
        self.stopped = False
        self.on_tick: Callable[[Daemon, Sample], None] | None = None
        self.on_pad: Callable[[GamepadState], None] | None = None  # field mode's buttons
        self.last_decision: Decision | None = None  # the arbiter's, for on_tick observers
        self.timing: list[tuple[float, float, float]] | None = None  # per tick, s
        self.notifier = Notifier.from_env()  # systemd READY/WATCHDOG (no-op off systemd)
        self.view: ViewHook | None = None  # the ground-station view ([view], app.py)

    # -- lifecycle ------------------------------------------------------------------------
    async def run(self, session: Callable[[Daemon], Awaitable[T]]) -> T | None:
        """Run every task and ``session(self)``; return the session's result, or None if a
        signal (SIGINT/SIGTERM, :meth:`request_stop`) stopped it first.

        Cleanup (hold, cues off, gamepad closed, open episode saved as interrupted, journal
        flushed) runs in ``finally`` whatever happened. A task that fails stops the daemon
        and its exception is raised here (not wrapped in an ExceptionGroup).
        """
        loop = asyncio.get_running_loop()
        self._install_signals(loop)
        self.gamepad.start()
        self._enter_realtime()
        try:
            async with asyncio.TaskGroup() as tg:
                workers = [
                    tg.create_task(self._link_loop(), name="telemetry"),
                    tg.create_task(self._tick_loop(), name="arbiter"),
                    tg.create_task(self._inference_loop(), name="inference"),
                    tg.create_task(self._cue_loop(), name="cues"),
                    tg.create_task(self.policy.run(), name="trainer"),
                ]
                if self.view is not None:
                    workers.append(tg.create_task(self.view.run(self), name="view"))
                main = tg.create_task(self._session_until_stop(session), name="session")
                self.notifier.ready(f"link {self.cfg.link_type} up")
                try:
                    result = await main
                finally:
                    for w in workers:
                        w.cancel()
            return result
        except BaseExceptionGroup as group:
            raise _first_error(group) from None
        finally:
            await self._cleanup()
            self._remove_signals(loop)
            if self.cfg.run.realtime_priority:
                restore_normal_scheduling()
            if self.cfg.run.gc_freeze:
                thaw_heap()

    async def _session_until_stop(self, session: Callable[[Daemon], Awaitable[T]]) -> T | None:
        sess = asyncio.ensure_future(session(self))
        stop = asyncio.ensure_future(self._stop.wait())
        try:
            done, _ = await asyncio.wait({sess, stop}, return_when=asyncio.FIRST_COMPLETED)
            if self._stop.is_set():  # also when the session saw the stop and returned first
                log.warning("stop requested: ending the session")
                self.stopped = True
            return sess.result() if sess in done else None
        finally:
            for f in (sess, stop):
                if not f.done():
                    f.cancel()
                    with contextlib.suppress(asyncio.CancelledError):
                        await f

    def _enter_realtime(self) -> None:
        """Priority and CPU placement of the loop, then a frozen heap (aerolearn.core.realtime)."""
        r = self.cfg.run
        if r.realtime_priority or r.cpus:
            log.info("real time: %s, %s", set_priority(r.realtime_priority), set_cpus(r.cpus))
        if r.gc_freeze:
            freeze_heap()

    @property
    def last_snapshot(self) -> Snapshot | None:
        """What the last tick saw (telemetry, pad estimate, ages); None before one."""
        return self._last_snapshot

    @property
    def episode_stats(self) -> EpisodeStats | None:
        """The running figures of the episode in flight (None between episodes)."""
        return self._episode

    @property
    def episode_t0_s(self) -> float:
        """Daemon-clock start of the current (or last) episode."""
        return self._episode_t0_s

    @property
    def phase(self) -> str:
        """Phase name of the episode in flight ('' between episodes)."""
        return self._episode.spec.phase if self._episode is not None else ""

    def end_episode_now(self, reason: str) -> bool:
        """End the episode in flight after this tick (field mode's ABORT); ``reason`` goes
        into its outcome (``flight.ABORT_HOLD`` first: hold instead of the link's
        landing). False if no episode is flying."""
        if self._episode is None or self._episode_done.is_set():
            return False
        self._end(reason)
        return True

    def request_stop(self) -> None:
        """Ask the daemon to finish (signal handler, tests)."""
        self._stop.set()

    def _install_signals(self, loop: asyncio.AbstractEventLoop) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                loop.add_signal_handler(sig, self.request_stop)

    @staticmethod
    def _remove_signals(loop: asyncio.AbstractEventLoop) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                loop.remove_signal_handler(sig)

    async def _cleanup(self) -> None:
        self._active.clear()
        self.notifier.stopping()
        self.notifier.close()
        with contextlib.suppress(Exception):
            self.link.send(HOLD)
        # A link that knows how to leave the vehicle at exit (MAVSDK: land or hold, as
        # configured) does so; any other link holds.
        leave = getattr(self.link, "on_shutdown", None) or self.link.hold
        for step in (leave, self.link.close):
            try:
                async with asyncio.timeout(3.0):
                    await step()
            except Exception as exc:  # cleanup must go on
                log.warning("link cleanup step failed: %s", exc)
        with contextlib.suppress(Exception):
            self.cues.close()
        with contextlib.suppress(Exception):
            self.gamepad.close()
        await self.recorder.aclose()
        await self.policy.aclose()

    # -- training and cue calibration ----------------------------------------------------
    async def train(self, epochs: int) -> TrainingReport:
        """Fine-tune on every human sample so far (trainer task, off the loop); when the new
        weights go live and ``[cue_levels] recalibrate = "every"``, re-place the cue
        thresholds so the buzzer keeps its target rate on recent autonomous flight."""
        report = await self.policy.train_now(self.recorder.buffer, epochs)
        if report.accepted and self.cfg.cue_levels.recalibrate == "every":
            await self.recalibrate_cues()
        return report

    async def recalibrate_cues(self) -> CueThresholds | None:
        """Thresholds at the target buzzer rate over the current policy's uncertainty on the
        most recent autonomous states (interventions shrink the uncertainty, so thresholds
        fixed on the first policy would otherwise fall silent)."""
        x = self.recorder.buffer.recent_states(EpisodeKind.AUTONOMOUS, 3000)
        u = await self._uncertainties(x)
        if len(u) < 2:
            return None
        lv = self.cfg.cue_levels
        self.thresholds = recalibrate_to_rate(u, lv.target_buzzer_rate, self.thresholds.n_leds)
        log.info("cue thresholds recalibrated: %s", self.thresholds)
        return self.thresholds

    async def calibrate_cues(self) -> CueThresholds | None:
        """Cue thresholds from the policy's uncertainty on the demonstration states."""
        x, _ = self.recorder.buffer.training_arrays(kinds=[EpisodeKind.DEMONSTRATION])
        u = await self._uncertainties(x)
        if len(u) < 2:
            return None
        lv = self.cfg.cue_levels
        self.thresholds = calibrate(u, lv.calibrate_quantiles, lv.calibrate_buzzer_quantile)
        log.info("cue thresholds calibrated: %s", self.thresholds)
        return self.thresholds

    async def _uncertainties(self, states: np.ndarray, max_states: int = 1500) -> np.ndarray:
        """The policy's uncertainty on (a subsample of) ``states``, off the loop in chunks of
        :data:`CALIBRATION_CHUNK`: a stop abandons the rest after at most one chunk (the
        process does not wait for a whole batch at exit). Same rows, same values as one
        ``PolicyRuntime.uncertainties`` call."""
        x = states[:: max(1, len(states) // max_states)]
        parts: list[np.ndarray] = []
        for i in range(0, len(x), CALIBRATION_CHUNK):
            if self._stop.is_set():
                return np.empty(0)
            chunk = x[i:i + CALIBRATION_CHUNK]
            parts.append(await asyncio.to_thread(self.policy.uncertainties, chunk, len(chunk)))
        return np.concatenate(parts) if parts else np.empty(0)

    # -- the tick -------------------------------------------------------------------------
    async def _tick_loop(self) -> None:
        self._next_tick_s = self.clock.now()
        while True:
            self.notifier.ping()  # systemd's watchdog: fed only while this loop turns
            if not self._active.is_set():
                with contextlib.suppress(TimeoutError):  # idle: still wake to feed it
                    async with asyncio.timeout(self.notifier.until_next_ping_s()):
                        await self._active.wait()
                continue
            await self.clock.sleep_until(self._next_tick_s)
            if not self._active.is_set() or self._episode is None or self._episode_done.is_set():
                await asyncio.sleep(0)
                continue
            if self.timing is None:
                await self._tick(self._next_tick_s)
            else:  # benchmarks: lateness, wall latency, CPU time of this thread
                wake, cpu = time.perf_counter(), time.thread_time()
                late_s = self.clock.now() - self._next_tick_s
                await self._tick(self._next_tick_s)
                self.timing.append((late_s, time.perf_counter() - wake, time.thread_time() - cpu))
            self._next_tick_s += self.dt_s
            behind = self.clock.now() - self._next_tick_s
            if behind > self.dt_s:  # real time only: skip what cannot be caught up, count it
                skipped = int(behind / self.dt_s)
                self.counters.missed_ticks += skipped
                self._next_tick_s += skipped * self.dt_s

    async def _tick(self, now_s: float) -> None:
        ep = self._episode
        assert ep is not None
        if self._link_error:
            self._end(f"link lost: {self._link_error}")
            return
        self.intake.update_vehicle(self.link.latest_vehicle())
        self.intake.update_target(self.target_check(self.link.latest_target()))
        snap = self.intake.snapshot(now_s)
        self._last_snapshot = snap
        x = state_of(snap, self.cfg.features)
        # The policy's view is recorded on demonstrations too (once a policy exists).
        wanted = ep.spec.controller == "policy" or ep.spec.kind == EpisodeKind.DEMONSTRATION
        est = None
        misses = self.counters.inference_misses
        if x is not None and wanted and self.policy.ready:
            est = await self._estimate(x)
            if est is not None:
                est = in_command_frame(est, self.cfg.features, snap)
        missed = self.counters.inference_misses != misses
        if ep is not self._episode or self._episode_done.is_set():
            return  # the episode ended while inference ran: this tick belongs to nobody
        auto_cmd = self._autonomous_command(ep.spec, snap, est)
        pad = self.gamepad.read(now_s)
        if self.on_pad is not None:
            self.on_pad(pad)
        self._arbiter, decision = arbitrate(
            self._arbiter,
            ArbiterInputs(
                now_s=now_s,
                kind=ep.spec.kind,
                pad=pad,
                auto_cmd=auto_cmd,
                telemetry_stale=snap.stale,
                telemetry_land=snap.land,
                stale_reason=snap.stale_reason,
                deadline_missed=missed,
            ),
            self.cfg.arbiter,
        )
        self.last_decision = decision
        cmd, report = apply_envelope(decision.command, snap.vehicle, self.cfg.envelope)
        self.counters.envelope = self.counters.envelope.add(report)
        self.link.send(cmd)
        self._update_cue(now_s, est, decision.alert)
        why = tick_why(now_s, snap, pad, decision, report, missed)
        sample = self._sample(now_s, ep, x, cmd, decision, est, why)
        self.recorder.record(sample)
        self._account(ep, sample, est, why)
        if self.view is not None:  # a latest-value slot: never blocks the tick
            self.view.offer(ViewFrame(sample, snap, decision.reason, self.cue,
                                      self.thresholds, ep.spec, self._episode_t0_s))
        if self.on_tick is not None:
            self.on_tick(self, sample)
        self._data_seen = self._data_seen or not snap.land
        if decision.request_land and self._data_seen:  # data lost: the flight stack takes over
            self.failsafe_requests_s.append(now_s)
            self._end(f"failsafe: {decision.reason}")
        elif self._finished(snap, now_s, ep):
            self._end("")

    def _autonomous_command(
        self, spec: EpisodeSpec, snap: Snapshot, est: Estimate | None
    ) -> VelocityCommand | None:
        ctrl = self.baselines.get(spec.controller)
        if ctrl is not None:
            if snap.vehicle is None or snap.target is None:
                return None
            return ctrl.act(control_input(snap), self.dt_s)
        if est is None:
            return None
        return VelocityCommand.from_seq(est.mean)

    async def _estimate(self, x: tuple[float, ...]) -> Estimate | None:
        """Ask the inference task; None if it misses the deadline (the arbiter then reuses
        the last action for at most one tick, then holds). In lockstep there is no deadline:
        the answer is always waited for (the inference task computes it on this loop, so it
        always comes), and the wall clock never changes what is flown."""
        fut: asyncio.Future[Estimate] = asyncio.get_running_loop().create_future()
        if self._infer_q.full():
            self._infer_q.get_nowait()
        self._infer_q.put_nowait((x, fut))
        try:
            deadline = None if self.clock.lockstep else self.cfg.run.inference_deadline_s
            async with asyncio.timeout(deadline):
                return await asyncio.shield(fut)
        except (TimeoutError, asyncio.CancelledError):
            if not fut.cancelled() and not fut.done():
                fut.cancel()
            if asyncio.current_task() is not None and asyncio.current_task().cancelling():  # type: ignore[union-attr]
                raise
            self.counters.inference_misses += 1
            return None

    async def _link_loop(self) -> None:
        """The link's own task. In real time a LinkError there (a board gone silent) ends
        the episode in flight as "link lost" and the task is restarted a second later; the
        daemon goes on. In lockstep it is a bug and stops the daemon."""
        while True:
            try:
                await self.link.run()
                return
            except LinkError as exc:
                if self.clock.lockstep:
                    raise
                self.link_errors += 1
                self._link_error = str(exc)
                log.error("link task failed (%s); restarting it in 1 s", exc)
            await asyncio.sleep(1.0)

    async def _inference_loop(self) -> None:
        while True:
            x, fut = await self._infer_q.get()
            if fut.done():
                continue
            try:
                est = self.policy.estimate(x)
            except Exception as exc:  # a bad estimate must not kill the daemon: hold
                log.error("inference failed: %s", exc)
                fut.cancel()
                continue
            fut.set_result(est)
            await asyncio.sleep(0)

    def _update_cue(self, now_s: float, est: Estimate | None, alert: bool) -> None:
        u = est.uncertainty if est is not None else 0.0
        if est is None and self.policy.ready and self._episode is not None:
            alert = alert or self._episode.spec.controller == "policy"
        self._cue_memory, cue = step_cue(
            self._cue_memory, u, self.thresholds, now_s, self.cfg.cue_levels.debounce, alert
        )
        if cue != self.cue:
            self.cue = cue
            self._cue_changed.set()

    def _reset_cue(self) -> None:
        self._cue_memory = CueMemory(shown=CueState(n_leds=self.thresholds.n_leds))
        self.cue = self._cue_memory.shown
        self._cue_changed.set()

    async def _cue_loop(self) -> None:
        while True:
            await self._cue_changed.wait()
            self._cue_changed.clear()
            self.cues.show(self.cue)

    def _sample(self, now_s: float, ep: EpisodeStats, x: tuple[float, ...] | None,
                cmd: VelocityCommand, decision: Decision, est: Estimate | None,
                why: TickWhy) -> Sample:
        truth = getattr(self.link, "truth_positions", None)
        return make_sample(now_s, ep, x if x is not None else self._nan_state, cmd, decision,
                           est, self.cue, self.policy.version, truth() if truth else None, why)

    def _account(self, ep: EpisodeStats, sample: Sample, est: Estimate | None,
                 why: TickWhy) -> None:
        self.counters.ticks += 1
        self.counters.count(sample)
        ep.account(sample.source, est, self.dt_s, self.cue.buzzer, why)

    def _finished(self, snap: Snapshot, now_s: float, ep: EpisodeStats) -> bool:
        done = getattr(self.link, "episode_done", None)
        if done is not None:
            return bool(done)
        return bool(snap.vehicle is not None and snap.vehicle.landed and ep.ticks > 10)


def _first_error(group: BaseExceptionGroup) -> BaseException:
    """The first real failure inside a (nested) exception group."""
    for exc in group.exceptions:
        if isinstance(exc, BaseExceptionGroup):
            return _first_error(exc)
        if not isinstance(exc, asyncio.CancelledError):
            return exc
    return group
