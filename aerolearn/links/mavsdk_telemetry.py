"""MAVSDK telemetry → the daemon's state types, without importing ``mavsdk``.

:class:`MavsdkTelemetry` is what :class:`aerolearn.links.mavsdk_link.MavsdkLink` keeps of
the vehicle: one handler per MAVSDK subscription (each takes the subscription's item as
MAVSDK 4 delivers it, read by attribute only), and :meth:`vehicle` / :attr:`target` for the
tick. Timestamps are the link clock at reception. Kept apart from the link so that the
conversions (altitude source, IMU specific force → ``accel_up_mps2``, LANDING_TARGET →
heading frame) read in one place and can be checked with plain objects.
"""

from __future__ import annotations

import json
import logging
import math
from collections import deque
from typing import Any

from aerolearn.core.clock import Clock
from aerolearn.core.types import TargetState, VehicleState
from aerolearn.links.mavlink_target import VehiclePose, landing_target_to_heading

log = logging.getLogger("aerolearn.links.mavsdk")
GRAVITY_MPS2 = 9.80665
ON_GROUND = 1  # MAVSDK LandedState: 0 UNKNOWN, 1 ON_GROUND, 2 IN_AIR, 3 TAKING_OFF, 4 LANDING
# A downward range a little below the sensor's minimum is the ground closer than that
# minimum (PX4 SIH at rest: -0.035 m with minimum 0, its CG a few cm below its ground
# plane): kept as the minimum. Dropped, the altitude fell back to PX4's EKF height, metres
# off in SIH, and take-off / fly-to trusted it (issue 9).
RANGE_BELOW_MIN_SLACK_M = 0.1
# DISTANCE_SENSOR.current_distance is uint16 centimetres: a small negative distance sent
# unclamped wraps to just below 655.36 m (suspected for PX4 SIH at -0.07 m; not confirmed).
WRAP_M = 655.36


class MavsdkTelemetry:
    """The newest of each MAVSDK telemetry stream, and the VehicleState made from them."""

    def __init__(self, clock: Clock, *, altitude_source: str = "distance_sensor",
                 distance_sensor_timeout_s: float = 0.5) -> None:
        self.clock = clock
        self.altitude_source = altitude_source
        self.distance_sensor_timeout_s = distance_sensor_timeout_s
        self.t_pos: float | None = None  # link clock at the newest position sample
        self.target: TargetState | None = None
        self.att = (0.0, 0.0, 0.0)  # roll, pitch, yaw (rad)
        self.pos = (math.nan, math.nan, math.nan)  # NED m
        self.vel = (0.0, 0.0, 0.0)  # NED m/s
        self.range: tuple[float, float] | None = None  # (t_s, metres)
        self.accel_up_mps2 = 0.0
        self.armed_known = False
        self.armed = False
        self.landed_state = 0
        self.flight_mode = ""
        self.dropped_targets = 0
        self.rejected_ranges = 0
        self._t_range_warned = -math.inf
        self.texts: deque[tuple[float, str]] = deque(maxlen=32)  # (t_s, STATUSTEXT / event)

    @property
    def in_air(self) -> bool:
        return self.landed_state not in (0, ON_GROUND)

    @property
    def on_ground(self) -> bool:
        return self.landed_state == ON_GROUND

    # -- one handler per subscription ---------------------------------------------------
    def on_position(self, pv: Any) -> None:
        p, v = pv.position, pv.velocity
        self.pos = (p.north_m, p.east_m, p.down_m)
        self.vel = (v.north_m_s, v.east_m_s, v.down_m_s)
        self.t_pos = self.clock.now()

    def on_attitude(self, e: Any) -> None:
        self.att = (math.radians(e.roll_deg), math.radians(e.pitch_deg),
                    math.radians(e.yaw_deg))

    def on_range(self, d: Any) -> None:
        """A downward range within the sensor's limits (slightly below the minimum: the
        minimum, see ``RANGE_BELOW_MIN_SLACK_M``); others are no reading."""
        dist, lo = d.current_distance_m, d.minimum_distance_m
        if d.maximum_distance_m < dist <= WRAP_M and WRAP_M - dist <= RANGE_BELOW_MIN_SLACK_M:
            dist = dist - WRAP_M  # a wrapped small negative: the ground, below the minimum
        now = self.clock.now()
        if math.isfinite(dist) and lo - RANGE_BELOW_MIN_SLACK_M <= dist <= d.maximum_distance_m:
            self.range = (now, max(dist, lo))
            return
        self.rejected_ranges += 1
        if now - self._t_range_warned >= 10.0:  # say what the sensor sent, not just "stale"
            self._t_range_warned = now
            log.warning("distance sensor reading %.3f m outside [%.2f, %.2f] m: no altitude "
                        "from it (%d such readings so far)", d.current_distance_m, lo,
                        d.maximum_distance_m, self.rejected_ranges)

    def on_imu(self, imu: Any) -> None:
        """Specific force (FRD) rotated to world-down by roll and pitch, then up minus g."""
        a = imu.acceleration_frd
        r, p = self.att[0], self.att[1]
        f_down = -math.sin(p) * a.forward_m_s2 + math.sin(r) * math.cos(p) * a.right_m_s2 \
            + math.cos(r) * math.cos(p) * a.down_m_s2
        self.accel_up_mps2 = -f_down - GRAVITY_MPS2

    def on_armed(self, armed: bool) -> None:
        self.armed, self.armed_known = bool(armed), True

    def on_landed_state(self, state: Any) -> None:
        self.landed_state = int(state)

    def on_flight_mode(self, mode: Any) -> None:
        self.flight_mode = getattr(mode, "name", str(mode))

    def on_status_text(self, st: Any) -> None:
        """STATUSTEXT (older PX4, ArduPilot): kept for the reasons of refusals."""
        self.texts.append((self.clock.now(), str(st.text)))

    def on_event(self, ev: Any) -> None:
        """A PX4 event (PX4 1.14+ reports e.g. "Arming denied: ..." as events only)."""
        self.texts.append((self.clock.now(), str(ev.message)))

    def texts_since(self, t_s: float) -> list[str]:
        """Texts received at or after ``t_s`` (link clock), oldest first."""
        return [text for t, text in self.texts if t >= t_s]

    def on_landing_target(self, msg: Any) -> None:
        """LANDING_TARGET as MavlinkDirect's JSON fields → pad in the heading frame."""
        try:
            f = json.loads(msg.fields_json)
            xyz = (float(f["x"]), float(f["y"]), float(f["z"]))
            frame, valid = int(f["frame"]), int(f.get("position_valid", 0))
        except (ValueError, KeyError, TypeError):
            self.dropped_targets += 1
            return
        pose = VehiclePose(self.pos, *self.att) if math.isfinite(self.pos[0]) else None
        rel = landing_target_to_heading(frame, xyz, pose) if valid else None
        if rel is None:
            self.dropped_targets += 1
            return
        self.target = TargetState(self.clock.now(), rel, True)

    # -- for the tick -------------------------------------------------------------------
    def vehicle(self) -> VehicleState | None:
        """The newest position sample with the newest attitude, range and flags."""
        if self.t_pos is None:
            return None
        alt = -self.pos[2]
        if self.altitude_source == "distance_sensor" and self.range is not None:
            t_r, dist = self.range
            if self.t_pos - t_r <= self.distance_sensor_timeout_s:
                alt = dist
        return VehicleState(self.t_pos, self.pos, self.vel, self.att[2], alt,
                            armed=self.armed, landed=self.on_ground,
                            accel_up_mps2=self.accel_up_mps2)
