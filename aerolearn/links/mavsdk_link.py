"""The PX4 / ArduPilot link through MAVSDK 4.x (the native in-process binding).

``mavsdk`` is imported here and in :mod:`aerolearn.links.mavsdk_calls` (bounded calls,
re-sends on a MAVSDK TIMEOUT, the failsafe-parameter check), nowhere else. MAVSDK 4 runs
in-process (no mavsdk_server); its subscriptions arrive through ``call_soon_threadsafe``,
so nothing here blocks the event loop.

Lifecycle (the daemon's order): :meth:`connect` (retries, then waits for health) →
:meth:`run` as a long-lived task (telemetry subscriptions + setpoint streaming) →
:meth:`start_episode` → :meth:`send` every tick → :meth:`end_episode` → :meth:`close`.

* **connect**: heartbeat, health, then PX4's failsafe parameters (COM_OF_LOSS_T,
  COM_OBL_RC_ACT, NAV_RCL_ACT, COM_OBC_LOSS_T, COM_DISARM_LAND) read, checked against
  ``failsafe_params``, optionally set, and reported in one log line
  (:mod:`aerolearn.links.px4_failsafe`).
* **start**: ``start = "auto"`` attaches to a vehicle that is armed and in the air, else
  takes off (MIS_TAKEOFF_ALT set to the start altitude, HOLD, arm, TAKEOFF, wait for it).
  HOLD first: PX4 refuses ARM in OFFBOARD without a setpoint stream, the mode it returns
  to after a landing that ended offboard. A refused arm is logged with PX4's reason (its
  events / STATUSTEXT and arming-check report), then HOLD and one retry, then a LinkError
  carrying the reason. Offboard is entered with a zero setpoint sent first; with
  ``fly_to_start`` the vehicle flies to the start pose by offboard position setpoints.
* **streaming**: the newest :meth:`send` value is sent as VelocityBodyYawspeed at
  ``setpoint_rate_hz`` (MAVSDK also re-sends the last one at 20 Hz by itself, so the
  vehicle keeps its > 2 Hz stream even if this loop stalls; if this *process* dies, the
  stream stops and PX4's COM_OF_LOSS_T failsafe takes over). A :meth:`send` older than
  ``setpoint_timeout_s`` is replaced by HOLD (zero velocity): a stalled tick never leaves
  the vehicle flying its last command. Failed sends are counted, not fatal.
* **telemetry → VehicleState**: LOCAL_POSITION_NED (position, velocity), attitude Euler
  (yaw), altitude from the downward DISTANCE_SENSOR when fresh (``altitude_source``), else
  −down; armed; landed = landed state ON_GROUND; ``accel_up_mps2`` from the IMU's specific
  force rotated by roll and pitch. Timestamps are the link clock at reception.
* **pad**: LANDING_TARGET read through MAVSDK's MavlinkDirect plugin (present in 4.x; no
  second port needed), converted to the heading frame with the latest attitude/position
  (:func:`aerolearn.links.mavlink_target.landing_target_to_heading`).
* **end**: :attr:`episode_done` turns true on the ground or once below ``land_below_m``
  (PX4's land detector never fires under offboard velocity setpoints near the ground);
  :meth:`end_episode` then switches to LAND, waits for PX4's landed state
  (``land_timeout_s``; on a timeout ``on_land_timeout`` and a LinkError) and for PX4's own
  disarm (``disarm_timeout_s``, then a disarm command).
* **faults**: :meth:`hold` stops offboard (PX4 then holds), falling back to Action.hold;
  :meth:`on_shutdown` (daemon exit, e.g. SIGINT) lands or holds as ``on_shutdown`` says.
"""

from __future__ import annotations

import asyncio
import functools
import logging
import math
import threading
import time
from collections.abc import AsyncIterator, Callable
from typing import Any

from aerolearn.core.clock import Clock
from aerolearn.core.errors import LinkError
from aerolearn.core.types import (
    HOLD,
    LandingOutcome,
    StartPose,
    TargetState,
    VehicleState,
    VelocityCommand,
)
from aerolearn.links.abandonable import call_abandonable
from aerolearn.links.mavsdk_calls import MavsdkCalls
from aerolearn.links.mavsdk_config import MavsdkLinkConfig
from aerolearn.links.mavsdk_telemetry import MavsdkTelemetry

__all__ = ["MavsdkLink", "MavsdkLinkConfig"]

log = logging.getLogger("aerolearn.links.mavsdk")


CLOSE_WAIT_S = 10.0  # close(): how long abandoned MAVSDK calls may take to return
_UNFREED: list[Any] = []  # MAVSDK instances a blocked call still uses: never freed, never GC'd


def busy_mavsdk_calls() -> list[str]:
    """Names of the abandonable MAVSDK calls still running (threads named "mavsdk ...")."""
    return sorted(t.name for t in threading.enumerate()
                  if t.name.startswith("mavsdk ") and t.is_alive())
SHUTDOWN_CALL_S = 2.5  # bound on the land/hold call at exit (the daemon's cleanup allows 3 s)


class MavsdkLink(MavsdkCalls):
    """``Link`` to a PX4-like autopilot through MAVSDK 4.x (see the module docstring)."""

    name = "mavsdk"

    def __init__(self, cfg: MavsdkLinkConfig, clock: Clock, *, tick_hz: float | None = None,
                 seed: int = 0) -> None:
        """``tick_hz`` and ``seed`` come with the daemon's common link constructor; a hardware
        link needs neither (its stream rate is its own config's)."""
        del tick_hz, seed
        super().__init__(cfg, MavsdkTelemetry(
            clock, altitude_source=cfg.altitude_source,
            distance_sensor_timeout_s=cfg.distance_sensor_timeout_s))
        self._mavsdk: Any = None
        self._system: Any = None
        self._p: dict[str, Any] = {}  # plugins: telemetry, action, offboard, direct
        self._setpoint: VelocityCommand = HOLD
        self._streaming = False
        self._t_setpoint = -math.inf  # link clock of the newest send()
        self.sent_setpoints = 0
        self.failed_setpoints = 0
        self.stale_setpoints = 0
        self.holds_skipped = 0

    # -- connection ---------------------------------------------------------------------
    async def connect(self) -> None:
        """Connect (``retries`` extra attempts), then wait for a healthy autopilot."""
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkError

        from aerolearn.links.mavsdk_log import route_mavsdk_log

        route_mavsdk_log()  # MAVSDK's own log through Python logging (logger "mavsdk")
        last = ""
        for attempt in range(self.cfg.retries + 1):
            if attempt:
                await asyncio.sleep(self.cfg.retry_delay_s)
            conf = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
            self._mavsdk = Mavsdk(conf)
            last = "no autopilot heartbeat"
            try:
                async with asyncio.timeout(self.cfg.connect_timeout_s + 1.0):
                    await self._mavsdk.add_any_connection(self.cfg.url)
                    self._system = await self._mavsdk.first_autopilot(
                        timeout_s=self.cfg.connect_timeout_s)
            except (TimeoutError, MavsdkError) as exc:
                last = f"{type(exc).__name__}: {exc}"
                self._system = None
            if self._system is not None:
                break
            self._destroy()
        else:
            raise LinkError(self.name, f"no autopilot on {self.cfg.url} after "
                            f"{self.cfg.retries + 1} attempt(s) ({last})")
        self._make_plugins()
        try:
            await self._wait_healthy()
            if self.cfg.failsafe_check == "on":
                await self._check_failsafe()
        except LinkError:
            self._destroy()  # the daemon does not close() a link whose connect() failed
            raise

    def _make_plugins(self) -> None:
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.events import EventsAsync
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync
        from mavsdk.asyncio.plugins.param import ParamAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        s = self._system
        self._p = {"telemetry": TelemetryAsync(s), "action": ActionAsync(s),
                   "offboard": OffboardAsync(s), "direct": MavlinkDirectAsync(s),
                   "param": ParamAsync(s), "events": EventsAsync(s)}
        # The blocking plugins under MAVSDK 4.1's asyncio wrappers, for _call (commands).
        self._s = {k: self._p[k]._plugin for k in ("action", "offboard", "param", "events")}

    async def _wait_healthy(self) -> None:
        tel = self._p["telemetry"]
        try:
            async with asyncio.timeout(self.cfg.health_timeout_s):
                async for h in tel.subscribe_health():
                    if h.is_local_position_ok and h.is_home_position_ok and (
                            h.is_armable or await tel.armed()):
                        return
        except TimeoutError:
            raise LinkError(self.name, f"autopilot not healthy within "
                            f"{self.cfg.health_timeout_s} s") from None

    def _destroy(self) -> None:
        """Free the native MAVSDK instance — unless an abandoned blocking call is still inside
        it: freeing it under that call crashed the process (a segfault in
        ``MavlinkDirect.destroy`` while ``Action.land`` waited on a dead link). Then the
        instance is kept, unfreed, until the process exits."""
        self._p, self._s = {}, {}
        self._system = None
        if self._mavsdk is not None:
            busy = busy_mavsdk_calls()
            if busy:
                log.warning("%s: MAVSDK call(s) still blocked (%s): not freeing MAVSDK",
                            self.name, ", ".join(busy))
                _UNFREED.append(self._mavsdk)
            else:
                self._mavsdk.destroy()
            self._mavsdk = None

    async def close(self) -> None:
        """Stop streaming; give abandoned calls up to ``CLOSE_WAIT_S`` to come back (MAVSDK
        times its own commands out), then free MAVSDK (see :meth:`_destroy`)."""
        self._streaming = False
        t_end = time.monotonic() + CLOSE_WAIT_S
        while busy_mavsdk_calls() and time.monotonic() < t_end:
            await asyncio.sleep(0.05)
        self._destroy()

    # -- long-running -------------------------------------------------------------------
    async def run(self) -> None:
        """Telemetry subscriptions and setpoint streaming until cancelled."""
        if not self._p:
            raise LinkError(self.name, "run() before connect()")
        tel, st = self._p["telemetry"], self.tel
        consumers: list[tuple[Callable[[], AsyncIterator[Any]], Callable[[Any], None]]] = [
            (tel.subscribe_position_velocity_ned, st.on_position),
            (tel.subscribe_attitude_euler, st.on_attitude),
            (tel.subscribe_distance_sensor, st.on_range),
            (tel.subscribe_imu, st.on_imu),
            (tel.subscribe_armed, st.on_armed),
            (tel.subscribe_landed_state, st.on_landed_state),
            (tel.subscribe_flight_mode, st.on_flight_mode),
            (tel.subscribe_status_text, st.on_status_text),
            (self._p["events"].subscribe_events, st.on_event),
        ]
        if self.cfg.landing_target == "mavlink":
            direct = self._p["direct"]
            consumers.append((lambda: direct.subscribe_message("LANDING_TARGET"),
                              st.on_landing_target))
        async with asyncio.TaskGroup() as tg:
            for i, (gen, handler) in enumerate(consumers):
                tg.create_task(_consume(gen, handler), name=f"mavsdk-sub-{i}")
            tg.create_task(self._stream(), name="mavsdk-setpoints")

    async def _stream(self) -> None:
        """Send the newest setpoint at ``setpoint_rate_hz``; a failed send is counted and
        retried on the next period (a radio dropout must not end telemetry intake); a
        setpoint older than ``setpoint_timeout_s`` (the daemon's tick stalled) becomes HOLD."""
        from mavsdk.asyncio.plugins.offboard import VelocityBodyYawspeed

        period = 1.0 / self.cfg.setpoint_rate_hz
        t_next = self.clock.now()
        while True:
            t_next = max(t_next + period, self.clock.now())
            await self.clock.sleep_until(t_next)
            if not self._streaming:
                continue
            c = self._setpoint
            if self.clock.now() - self._t_setpoint > self.cfg.setpoint_timeout_s:
                c = HOLD
                self.stale_setpoints += 1
            sp = VelocityBodyYawspeed(c.forward_mps, c.right_mps, c.down_mps,
                                      math.degrees(c.yaw_rate_rad_s))
            try:
                await self._bounded(asyncio.get_running_loop().run_in_executor(
                    None, self._push_velocity, sp), "set_velocity_body")
                self.sent_setpoints += 1
            except LinkError:
                self.failed_setpoints += 1

    def _push_velocity(self, sp: Any) -> None:
        """In the executor thread: send ``sp`` only if still streaming *now*. A call queued
        behind other executor work (inference, checkpoints) can run after the episode ended,
        and its velocity setpoint would then replace the next fly-to's position setpoint in
        MAVSDK's re-send. (Suspected for issue 9's fly-to stall; the cause there was PX4's
        drifted height, see :meth:`_ground_down_m`, but the race is real.)"""
        off = self._s.get("offboard")
        if self._streaming and off is not None:
            off.set_velocity_body(sp)

    # -- the Link interface -------------------------------------------------------------
    def latest_vehicle(self) -> VehicleState | None:
        return self.tel.vehicle()

    def latest_target(self) -> TargetState | None:
        return self.tel.target

    def send(self, cmd: VelocityCommand) -> None:
        self._setpoint = cmd if cmd.is_finite() else HOLD
        self._t_setpoint = self.clock.now()

    @property
    def in_air(self) -> bool:
        return self.tel.in_air

    async def start_episode(self, start: StartPose | None) -> None:
        st = self.tel
        await self._wait_for(lambda: st.t_pos is not None and st.landed_state != 0
                             and st.armed_known, self.cfg.command_timeout_s,
                             "no position, landed-state and armed telemetry")
        attach = self.cfg.start == "attach" or (
            self.cfg.start == "auto" and self.in_air and st.armed)
        if attach and not (self.in_air and st.armed):
            raise LinkError(self.name, "start = 'attach' but the vehicle is not flying")
        if not attach:
            await self._takeoff(start)
        await self._enter_offboard()
        if start is not None and self.cfg.fly_to_start:
            await self._fly_to(start)
        self.send(HOLD)
        self._streaming = True

    async def _takeoff(self, start: StartPose | None) -> None:
        if self.in_air:
            raise LinkError(self.name, "start = 'takeoff' but the vehicle is already flying")
        act = self._s["action"]
        if start is not None:
            await self._command(lambda: act.set_takeoff_altitude(start.altitude_m),
                                "set_takeoff_alt")
        target_m = await self._call(act.get_takeoff_altitude, "get_takeoff_altitude")
        await self._arm()
        await self._call(act.takeoff, "takeoff")
        seen = {"TAKEOFF": False}

        def done() -> bool:
            """Altitude above ground (range sensor when fresh; PX4's local z drifts by tens
            of cm between flights), or PX4 done: TAKEOFF seen, then HOLD."""
            seen["TAKEOFF"] = seen["TAKEOFF"] or self.flight_mode == "TAKEOFF"
            v = self.tel.vehicle()
            high = v is not None and v.altitude_m >= target_m - 0.15
            return self.in_air and (high or (seen["TAKEOFF"] and self.flight_mode == "HOLD"))

        await self._wait_for(done, self.cfg.takeoff_timeout_s, "take-off did not reach altitude")

    async def _enter_offboard(self) -> None:
        from mavsdk.asyncio.plugins.offboard import VelocityBodyYawspeed

        off = self._s["offboard"]
        zero = VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0)
        for attempt in range(2):
            # PX4 refuses offboard unless setpoints are already streaming: give MAVSDK's
            # 20 Hz re-send a few periods to deliver one before asking for the mode.
            await self._call(lambda: off.set_velocity_body(zero), "initial setpoint")
            await asyncio.sleep(0.15)
            try:
                await self._command(off.start, "offboard start")
                return
            except LinkError:
                if attempt:
                    raise
                self.retried_commands += 1

    def _ground_down_m(self) -> float:
        """PX4's local z of the ground under the vehicle: its position plus the altitude the
        link flies on (the range sensor when fresh). PX4's EKF height follows GPS/baro and
        drifts by metres in SIH; a start altitude taken as PX4's z sent the vehicle to a
        height it could not reach, or kept it on the ground while PX4 thought it flew
        (issue 9). Without a fresh range this is 0: PX4's own z, as before."""
        v = self.tel.vehicle()
        return 0.0 if v is None else self.tel.pos[2] + v.altitude_m

    async def _fly_to(self, start: StartPose) -> None:
        from mavsdk.asyncio.plugins.offboard import PositionNedYaw, VelocityBodyYawspeed

        off = self._s["offboard"]

        def errors() -> tuple[float, float]:
            """Distance from the start (height above ground from the altitude source), yaw."""
            st, v = self.tel, self.tel.vehicle()
            alt = -st.pos[2] if v is None else v.altitude_m
            err = math.dist((st.pos[0], st.pos[1], alt),
                            (start.north_m, start.east_m, start.altitude_m))
            return err, abs(math.remainder(st.att[2] - start.yaw_rad, 2 * math.pi))

        def arrived() -> bool:
            err, dyaw = errors()
            return err <= self.cfg.start_tolerance_m and dyaw < 0.1 and math.hypot(
                *self.tel.vel[:2]) < 0.2

        def state() -> str:
            st = self.tel
            err, dyaw = errors()
            age = "never" if st.t_pos is None else f"{self.clock.now() - st.t_pos:.2f} s old"
            return (f"{err:.2f} m from it, yaw off {dyaw:.2f} rad, "
                    f"{math.hypot(*st.vel[:2]):.2f} m/s, mode {self.flight_mode}, "
                    f"position {age}, PX4 z of the ground {self._ground_down_m():+.2f} m")

        t_end = self.clock.now() + self.cfg.start_timeout_s
        while True:  # re-assert each second (nothing stale may replace it), ground re-read
            target = PositionNedYaw(start.north_m, start.east_m,
                                    self._ground_down_m() - start.altitude_m,
                                    math.degrees(start.yaw_rad))
            await self._call(functools.partial(off.set_position_ned, target), "set_position_ned")
            left = t_end - self.clock.now()
            try:
                await self._wait_for(arrived, max(0.0, min(1.0, left)), "")
                break
            except LinkError:
                if left <= 1.0:
                    raise LinkError(self.name, f"did not reach the start pose within "
                                    f"{self.cfg.start_timeout_s} s ({state()})") from None
        zero = VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0)
        await self._call(lambda: off.set_velocity_body(zero), "zero setpoint")

    @property
    def episode_done(self) -> bool:
        """The episode is over: on the ground, or armed and below ``land_below_m``."""
        if self.tel.on_ground:
            return True
        v = self.tel.vehicle()
        return bool(self.cfg.land_below_m > 0 and v is not None and self.tel.armed
                    and v.altitude_m <= self.cfg.land_below_m)

    async def end_episode(self) -> LandingOutcome | None:
        """LAND (if airborne), wait for PX4's landed state, then its own disarm (or
        disarm). Every wait is bounded; a landing that does not finish in
        ``land_timeout_s`` takes ``on_land_timeout`` and raises LinkError. The link cannot
        see the pad truth, so the outcome is None."""
        self._streaming = False
        act = self._s["action"]
        if self.in_air:
            await self._command(act.land, "land")
            try:
                await self._wait_for(lambda: self.tel.on_ground, self.cfg.land_timeout_s,
                                     "PX4 reported no landing")
            except LinkError as exc:
                await self._after_land_timeout(str(exc))
                raise
        if self.cfg.disarm_at_end and self.tel.armed:
            try:  # PX4 disarms COM_DISARM_LAND after it detects the landing
                await self._wait_for(lambda: not self.tel.armed, self.cfg.disarm_timeout_s,
                                     "no auto-disarm")
            except LinkError:
                await self._command(act.disarm, "disarm")
                await self._wait_for(lambda: not self.tel.armed, self.cfg.command_timeout_s,
                                     "telemetry still armed after disarm")
        return None

    async def _after_land_timeout(self, why: str) -> None:
        action = self.cfg.on_land_timeout
        log.warning("%s: %s; on_land_timeout = %r", self.name, why, action)
        if action == "land":
            return  # LAND stays engaged: PX4 lands and disarms by itself
        act = self._s["action"]
        try:
            await self._call(act.hold if action == "hold" else act.disarm, action)
        except LinkError as exc:
            log.warning("%s: %s after the land timeout failed: %s", self.name, action, exc)

    async def on_shutdown(self) -> str:
        """The daemon is exiting (SIGINT/SIGTERM or a failure) with this link open: in the
        air, ``on_shutdown`` (land or hold); armed on the ground, disarm. Logged; each call
        bounded (``SHUTDOWN_CALL_S``) so the exit never hangs. Returns what was done."""
        self._streaming = False
        self._setpoint = HOLD
        if not self._s or not self.tel.armed:
            return "nothing (disarmed)"
        t_pos = self.tel.t_pos
        if t_pos is None or self.clock.now() - t_pos > self.cfg.link_lost_s:
            log.warning("%s: exiting with the link lost; the vehicle's failsafe acts", self.name)
            return "nothing (link lost)"
        act = self._s["action"]
        what = self.cfg.on_shutdown if self.in_air else "disarm"
        log.warning("%s: exiting with the vehicle armed %s: %s", self.name,
                    "in the air" if self.in_air else "on the ground", what)
        fn = {"land": act.land, "hold": act.hold, "disarm": act.disarm}[what]
        try:
            await call_abandonable(fn, SHUTDOWN_CALL_S, f"mavsdk {what}")
        except Exception as exc:  # logged; the exit goes on
            log.error("%s: %s at exit failed: %r", self.name, what, exc)
            return f"{what} failed"
        log.warning("%s: %s accepted by the vehicle", self.name, what)
        return what

    async def hold(self) -> None:
        """Stop offboard (PX4 falls back to Hold); if that fails, command Hold directly.

        With no telemetry for ``link_lost_s`` the radio is gone: nothing is sent (the
        vehicle's own offboard-loss failsafe takes over), because MAVSDK's blocking calls
        on a dead link never return and would pin executor threads for good."""
        self._streaming = False
        self._setpoint = HOLD
        t_pos = self.tel.t_pos
        if t_pos is None or self.clock.now() - t_pos > self.cfg.link_lost_s:
            self.holds_skipped += 1
            log.warning("%s: link lost; leaving the hold to the vehicle's failsafe", self.name)
            return
        try:
            await self._call(self._s["offboard"].stop, "offboard stop")
        except LinkError as exc:
            if "no answer" in str(exc):
                raise  # timed out: the link is dead, do not start another blocking call
            await self._call(self._s["action"].hold, "hold")


async def _consume(gen: Callable[[], AsyncIterator[Any]], handler: Callable[[Any], None]) -> None:
    """Feed every item of one MAVSDK subscription to ``handler``; closes it on exit."""
    it = gen()
    try:
        async for item in it:
            handler(item)
    finally:
        await it.aclose()  # type: ignore[attr-defined]
