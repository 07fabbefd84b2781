"""Bounded MAVSDK calls, arming, PX4's failsafe-parameter check: the MAVSDK link's base.

:class:`MavsdkCalls` holds what every call to the vehicle goes through — a bound
(``command_timeout_s``), a thread that is abandoned if the call never returns
(:mod:`aerolearn.links.abandonable`), re-sends of idempotent commands on a MAVSDK TIMEOUT —
plus arming (HOLD first; PX4's reason on a refusal) and the connect-time read of PX4's
failsafe parameters (:mod:`aerolearn.links.px4_failsafe`).
:class:`aerolearn.links.mavsdk_link.MavsdkLink` builds on it. ``mavsdk`` is imported
inside the methods only.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
from collections.abc import Awaitable, Callable
from typing import Any, TypeVar

from aerolearn.core.errors import LinkError
from aerolearn.links.abandonable import call_abandonable
from aerolearn.links.base import wait_for
from aerolearn.links.mavsdk_config import MavsdkLinkConfig
from aerolearn.links.mavsdk_telemetry import MavsdkTelemetry
from aerolearn.links.px4_failsafe import PARAMS, mismatches, report_line

T = TypeVar("T")

log = logging.getLogger("aerolearn.links.mavsdk")
PARAM_READ_S = 1.0  # bound on one parameter read at connect (PX4 on loopback: ms)
REASON_WAIT_S = 1.0  # after a refused arm: how long to wait for PX4's event/STATUSTEXT


class MavsdkCalls:
    """Bounded calls to one MAVSDK system; counters of what the link had to do."""

    name = "mavsdk"

    def __init__(self, cfg: MavsdkLinkConfig, tel: MavsdkTelemetry) -> None:
        self.cfg = cfg
        self.tel = tel
        self.clock = tel.clock
        self._s: dict[str, Any] = {}  # blocking plugins: action, offboard, param, events
        self.retried_commands = 0
        self.refused_arms = 0  # ARMs the vehicle refused (each logged with its reason)
        self.abandoned_calls = 0  # MAVSDK calls that never returned (dead link)
        self.failsafe_values: dict[str, float | None] = {}
        self.failsafe_report = ""

    @property
    def flight_mode(self) -> str:
        return self.tel.flight_mode

    async def _arm(self) -> None:
        """HOLD, then ARM; a refusal is logged with PX4's reason, then HOLD and one retry,
        then a LinkError carrying the reason (the daemon records a failed episode)."""
        act = self._s["action"]
        for attempt in range(2):
            t0 = self.clock.now()
            # always: the mode telemetry (1 Hz HEARTBEAT) may still show the last one
            await self._command(act.hold, "hold before arming")
            try:
                await self._command(act.arm, "arm")
                return
            except LinkError as exc:
                if "no answer" in str(exc) or mavsdk_timed_out(exc):
                    raise
                self.refused_arms += 1
                reason = await self._refusal_reason(t0, str(exc))
                log.warning("%s: arm refused (attempt %d): %s", self.name, attempt + 1, reason)
                if attempt:
                    raise LinkError(self.name, f"arm refused: {reason}") from exc
                self.retried_commands += 1
                await asyncio.sleep(0.5)

    async def _refusal_reason(self, t0_s: float, fallback: str) -> str:
        """What PX4 said since ``t0_s`` (events / STATUSTEXT, waited for up to
        REASON_WAIT_S) and the current mode's problems from its arming-check report."""
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(REASON_WAIT_S):
                while not self.tel.texts_since(t0_s):
                    await asyncio.sleep(0.05)
        parts = self.tel.texts_since(t0_s)
        try:
            report = await call_abandonable(self._s["events"].get_health_and_arming_checks_report,
                                            REASON_WAIT_S, "mavsdk arming report")
            mode = report.current_mode_intention
            problems = [p.message for p in mode.problems]
            if problems:
                parts.append(f"{mode.mode_name}: {'; '.join(problems)}")
        except Exception as exc:  # no report (ArduPilot, no metadata yet): texts suffice
            log.debug("%s: no arming report: %r", self.name, exc)
        return " | ".join(dict.fromkeys(parts)) or fallback

    async def _check_failsafe(self) -> dict[str, float | None]:
        """Read PX4's failsafe parameters, set the ones ``failsafe_params`` wants when
        ``set_failsafe_params``, and log them in one line (kept in ``failsafe_report``)."""
        prm, want = self._s["param"], self.cfg.failsafe_params
        values: dict[str, float | None] = {}
        for name in PARAMS:
            values[name] = await self._get_param(prm, name)
            if values[name] is None:  # MAVSDK retries it for ~3 s, holding up its queue:
                break  # the rest stay unread ('?'), connect does not wait for each
        set_names: list[str] = []
        if self.cfg.set_failsafe_params:
            for name, value in mismatches(values, want).items():
                put = (functools.partial(prm.set_param_int, name, int(value)) if PARAMS[name]
                       else functools.partial(prm.set_param_float, name, float(value)))
                await self._command(put, f"set {name}")
                values[name] = await self._get_param(prm, name)
                set_names.append(name)
        self.failsafe_values = values
        self.failsafe_report = report_line(values, want, tuple(set_names))
        bad = mismatches(values, want) or "WARNING" in self.failsafe_report
        (log.warning if bad else log.info)("%s: %s", self.name, self.failsafe_report)
        return values

    async def _get_param(self, prm: Any, name: str) -> float | None:
        """One parameter, or None if unknown or unanswered within PARAM_READ_S."""
        from mavsdk.asyncio import MavsdkError

        get = prm.get_param_int if PARAMS[name] else prm.get_param_float
        try:
            return float(await call_abandonable(lambda: get(name), PARAM_READ_S,
                                                f"mavsdk get {name}"))
        except (TimeoutError, MavsdkError) as exc:
            log.debug("%s: get %s: %r", self.name, name, exc)
            return None

    async def _bounded(self, aw: Awaitable[T], what: str) -> T:
        from mavsdk.asyncio import MavsdkError

        try:
            async with asyncio.timeout(self.cfg.command_timeout_s):
                return await aw
        except TimeoutError:
            raise LinkError(self.name, f"{what}: no answer within "
                            f"{self.cfg.command_timeout_s} s") from None
        except MavsdkError as exc:
            raise LinkError(self.name, f"{what}: {exc}") from exc

    async def _call(self, fn: Callable[[], T], what: str) -> T:
        """One blocking MAVSDK call, bounded by ``command_timeout_s``, in a thread that is
        abandoned (counted in ``abandoned_calls``) if it never returns
        (:mod:`aerolearn.links.abandonable`: a dead link must not hang the exit)."""
        from mavsdk.asyncio import MavsdkError

        try:
            return await call_abandonable(fn, self.cfg.command_timeout_s, f"mavsdk {what}")
        except TimeoutError:
            self.abandoned_calls += 1
            raise LinkError(self.name, f"{what}: no answer within "
                            f"{self.cfg.command_timeout_s} s") from None
        except MavsdkError as exc:
            raise LinkError(self.name, f"{what}: {exc}") from exc

    async def _command(self, make: Callable[[], T], what: str) -> T:
        """An idempotent command (arm, disarm, mode, parameter), sent again up to
        ``command_retries`` times when MAVSDK timed out waiting for its ACK — on a lossy
        radio all of MAVSDK's own resends can be lost. A denial is final."""
        for _ in range(self.cfg.command_retries):
            try:
                return await self._call(make, what)
            except LinkError as exc:
                if not mavsdk_timed_out(exc):
                    raise
                self.retried_commands += 1
        return await self._call(make, what)

    async def _wait_for(self, cond: Callable[[], bool], timeout_s: float, what: str,
                        detail: Callable[[], str] | None = None) -> None:
        await wait_for(self.name, cond, timeout_s, what, detail=detail)


def mavsdk_timed_out(exc: BaseException) -> bool:
    """True if ``exc`` wraps a MAVSDK result TIMEOUT (no ACK after MAVSDK's resends)."""
    result = getattr(exc.__cause__, "result", None)
    return getattr(result, "name", "") == "TIMEOUT"
