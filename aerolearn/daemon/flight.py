"""How the daemon flies one episode: link setup, the wait, and an outcome for every end.

A mixin of :class:`aerolearn.daemon.service.Daemon` (its state lives there; see that
module's docstring for the reasons an episode can end). Kept apart so the service module
holds the tasks and the tick, this one the episode's life cycle.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Coroutine
from typing import Any

from aerolearn.control import LandingController
from aerolearn.core.clock import Clock
from aerolearn.core.errors import LinkError
from aerolearn.core.realtime import freeze_heap
from aerolearn.core.types import HOLD, LandingOutcome
from aerolearn.daemon.arbiter import ArbiterState
from aerolearn.daemon.episode import (
    EpisodeSpec,
    EpisodeStats,
    episode_meta,
    estimate_outcome,
    unflown_outcome,
    with_end_reason,
)
from aerolearn.daemon.settings import AppConfig
from aerolearn.daemon.telemetry import Intake, Snapshot
from aerolearn.data.recorder import Recorder
from aerolearn.gamepads import Gamepad
from aerolearn.learning.policy_runtime import PolicyRuntime
from aerolearn.links.base import Link

log = logging.getLogger("aerolearn.service")
ABORT_HOLD = "abort (hold)"
"""An end reason starting so: the vehicle holds where it is instead of the link's
landing (field mode's ABORT with ``[field] abort = "hold"``)."""


class EpisodeFlow:
    """fly_episode and its steps (mixed into the Daemon)."""

    cfg: AppConfig
    clock: Clock
    link: Link
    gamepad: Gamepad
    recorder: Recorder
    policy: PolicyRuntime
    baselines: dict[str, LandingController]
    intake: Intake
    _arbiter: ArbiterState
    _active: asyncio.Event
    _episode_done: asyncio.Event
    _episode: EpisodeStats | None
    _end_reason: str
    _data_seen: bool
    _link_error: str
    _last_snapshot: Snapshot | None
    _episode_t0_s: float
    _next_tick_s: float

    def _reset_cue(self) -> None:
        raise NotImplementedError

    async def fly_episode(self, spec: EpisodeSpec) -> EpisodeStats:
        """Fly one episode to its end and record it, with the reason it ended (see
        :mod:`aerolearn.daemon.service`).

        Only a stop (signal, :meth:`request_stop`) or a failing task leaves the episode
        without an outcome: it is then saved as interrupted and the exception goes on."""
        try:
            await self._start_link(spec)
        except (LinkError, TimeoutError) as exc:
            return await self._setup_failed(spec, exc)
        stats = await self._begin(spec)
        try:
            reason = await self._wait_episode_end()
        except BaseException:  # stopped (signal, error): keep what was flown
            self._active.clear()
            self.link.send(HOLD)
            self.recorder.end_episode(None, interrupted=True)
            self._episode = None
            raise
        await self._finish(stats, reason)
        return stats

    async def _start_link(self, spec: EpisodeSpec) -> None:
        configure = getattr(self.link, "configure_episode", None)
        if configure is not None:
            configure(seed=spec.seed, pad=spec.pad)
        limit = self.cfg.run.episode_setup_timeout_s
        try:
            async with asyncio.timeout(limit):
                await self.link.start_episode(spec.start)
        except TimeoutError:
            raise TimeoutError(f"not ready within episode_setup_timeout_s = {limit} s") from None

    async def _setup_failed(self, spec: EpisodeSpec, exc: BaseException) -> EpisodeStats:
        """The link refused the episode (arm refused, start pose not reached, timeout):
        land whatever flies (the link's end), record the attempt with the reason, go on."""
        reason = f"setup failed: {exc}"
        log.warning("episode not flown: %s", reason)
        t0_s = self.clock.now()
        notes = [reason]
        err = await self._bounded(self.link.end_episode(), "end_episode")
        if err:
            notes.append(err)
        index = self.recorder.begin_episode(spec.kind, episode_meta(spec, self.policy.version))
        stats = EpisodeStats(spec=spec, index=index, policy_version=self.policy.version)
        stats.outcome = unflown_outcome("; ".join(notes), self.clock.now() - t0_s)
        self.recorder.end_episode(stats.outcome)
        return stats

    async def _begin(self, spec: EpisodeSpec) -> EpisodeStats:
        set_mode = getattr(self.gamepad, "set_mode", None)
        if set_mode is not None:
            set_mode(spec.pilot_mode, spec.seed)
        ctrl = self.baselines.get(spec.controller)
        if ctrl is not None:
            ctrl.reset()
        await self.policy.refresh_masks()
        index = self.recorder.begin_episode(spec.kind, episode_meta(spec, self.policy.version))
        self.intake = Intake(self.cfg.telemetry)
        self._arbiter = ArbiterState()
        self._reset_cue()  # a buzzer held over from the last flight must not cue this one
        self._episode = EpisodeStats(spec=spec, index=index, policy_version=self.policy.version)
        self._episode_done.clear()
        self._end_reason = self._link_error = ""
        self._data_seen = False
        self._last_snapshot = None
        self._episode_t0_s = self.clock.now()
        if self.cfg.run.gc_freeze:  # between flights: no full collection during this one
            freeze_heap()
        self._next_tick_s = self.clock.now()
        self._active.set()
        return self._episode

    async def _wait_episode_end(self) -> str:
        """Wait for the tick to end the episode, or for ``max_episode_wall_s`` on the daemon's
        clock; the reason the daemon ended it ("" when the link/vehicle ended it)."""
        limit = self.cfg.run.max_episode_wall_s
        done = asyncio.ensure_future(self._episode_done.wait())
        bound = asyncio.ensure_future(self.clock.sleep_until(self._episode_t0_s + limit))
        try:
            await asyncio.wait({done, bound}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for f in (done, bound):
                f.cancel()
        if self._episode_done.is_set():
            return self._end_reason
        return f"timeout: longer than max_episode_wall_s = {limit} s"

    def _end(self, reason: str) -> None:
        """The tick ends the episode (``reason`` "" = the link's own end)."""
        if not self._episode_done.is_set():
            self._end_reason = reason
            self._episode_done.set()

    async def _finish(self, stats: EpisodeStats, reason: str) -> None:
        """Stop the tick, hold, (failsafe: ask the flight stack to hold), let the link end
        the flight, record the outcome with every reason that applies."""
        self._active.clear()
        self.link.send(HOLD)
        notes = [reason] if reason else []
        if reason:
            log.warning("episode %d ended by the daemon: %s", stats.index, reason)
        if reason.startswith("failsafe"):
            notes.append(await self._bounded(self.link.hold(), "failsafe hold", 5.0))
        if reason.startswith(ABORT_HOLD):  # the operator decides what comes next
            notes.append(await self._bounded(self.link.hold(), "abort hold", 5.0))
            self._record_outcome(stats, None, notes)
            return
        link_outcome = None
        try:
            async with asyncio.timeout(self.cfg.run.episode_setup_timeout_s):
                link_outcome = await self.link.end_episode()
        except (LinkError, TimeoutError) as exc:
            notes.append(f"end_episode failed: {exc or 'timeout'}")
            notes.append(await self._bounded(self.link.hold(), "hold", 5.0))
        except asyncio.CancelledError:  # stopped while landing: still record the flight
            notes.append("stopped during end_episode")
            raise
        finally:
            self._record_outcome(stats, link_outcome, notes)

    def _record_outcome(self, stats: EpisodeStats, link_outcome: LandingOutcome | None,
                        notes: list[str]) -> None:
        if link_outcome is None:  # a real flight stack cannot tell: estimate it ourselves
            link_outcome = estimate_outcome(self._touchdown_snapshot(), self._episode_t0_s,
                                            self.cfg.run.pad_size_m, self.cfg.run.base_square_m)
        if link_outcome is None:
            link_outcome = unflown_outcome("no telemetry", self.clock.now() - self._episode_t0_s)
        stats.outcome = with_end_reason(link_outcome, [n for n in notes if n])
        self.recorder.end_episode(stats.outcome)
        self._episode = None

    def _touchdown_snapshot(self) -> Snapshot | None:
        """The link's newest state after ``end_episode`` (on the ground: a link may end the
        episode low over the pad and land after it, as MAVSDK's ``land_below_m`` does)."""
        vehicle, target = self.link.latest_vehicle(), self.link.latest_target()
        if vehicle is None or target is None:
            return self._last_snapshot
        self.intake.update_vehicle(vehicle)
        self.intake.update_target(target)
        snap = self.intake.snapshot(self.clock.now())
        return snap if snap.vehicle is not None and snap.target is not None else (
            self._last_snapshot)

    async def _bounded(self, step: Coroutine[Any, Any, Any], what: str,
                       timeout_s: float | None = None) -> str:
        """Run one link step under a timeout; "" if it worked, else what went wrong."""
        try:
            async with asyncio.timeout(timeout_s or self.cfg.run.episode_setup_timeout_s):
                await step
            return ""
        except (LinkError, TimeoutError) as exc:
            log.error("%s failed: %s", what, exc or "timeout")
            return f"{what} failed: {exc or 'timeout'}"
