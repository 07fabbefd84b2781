"""MAVLink 2 messages of the SITL PX4-like vehicle, built from a :class:`Snapshot`.

One function per message id; :meth:`TelemetryEncoder.encode` returns None for ids this
vehicle cannot produce, which is how REQUEST_MESSAGE / SET_MESSAGE_INTERVAL decide their
answer. Units follow the MAVLink definitions (mm, cm/s, cdeg, degE7 ...).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import Any

from aerolearn.links.mavlink_target import MAV_FRAME_BODY_FRD, heading_to_body_frd
from sitl.endpoints.px4_emulation import PARAMS, FlightLogic, LogicConfig, Mode, px4_custom_mode
from sitl.endpoints.px4_inputs import Snapshot

EARTH_RADIUS_M = 6_371_000.0
_SENSORS = (1 | 2 | 4 | 8 | 32  # gyro, accel, mag, baro, GPS
            | 1024 | 2048 | 4096 | 8192 | 16384 | 32768  # rate/att/yaw/z/xy control, motors
            | (1 << 21) | (1 << 28))  # AHRS, PREARM_CHECK
# PARAM_FLOAT, COMMAND_INT, PARAM_ENCODE_BYTEWISE, SET_POSITION_TARGET_LOCAL_NED, MAVLINK2:
# the subset of PX4's capabilities (59647 on PX4 SIH) this vehicle really implements
_CAPABILITIES = 2 | 8 | 16 | 128 | 8192
PX4_SW_VERSION = 0x01110000  # 1.17.0 (type 0: development), what PX4 SIH main reports


class TelemetryEncoder:
    """Builds pymavlink message objects; stateless apart from the dialect module."""

    def __init__(self, mavlink2: Any, cfg: LogicConfig) -> None:
        self.m = mavlink2
        self.cfg = cfg
        m = mavlink2
        self._builders: dict[int, Callable[[float, Snapshot, FlightLogic], Any]] = {
            m.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            m.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            m.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            m.MAVLINK_MSG_ID_GPS_RAW_INT: self.gps_raw_int,
            m.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            m.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self.attitude_quaternion,
            m.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.local_position_ned,
            m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position_int,
            m.MAVLINK_MSG_ID_HIGHRES_IMU: self.highres_imu,
            m.MAVLINK_MSG_ID_DISTANCE_SENSOR: self.distance_sensor,
            m.MAVLINK_MSG_ID_LANDING_TARGET: self.landing_target,
            m.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
        }

    def encode(self, msg_id: int, t_s: float, snap: Snapshot, logic: FlightLogic) -> Any:
        build = self._builders.get(msg_id)
        return None if build is None else build(t_s, snap, logic)

    # -- status -------------------------------------------------------------------------
    def heartbeat(self, t_s: float, snap: Snapshot, lg: FlightLogic) -> Any:
        m = self.m
        # PX4 sets AUTO | GUIDED | STABILIZE in its auto modes and OFFBOARD (measured: 29)
        base = (m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | m.MAV_MODE_FLAG_STABILIZE_ENABLED
                | m.MAV_MODE_FLAG_GUIDED_ENABLED)
        if lg.mode is not Mode.POSCTL:
            base |= m.MAV_MODE_FLAG_AUTO_ENABLED
        if lg.armed:
            base |= m.MAV_MODE_FLAG_SAFETY_ARMED
        state = (m.MAV_STATE_CRITICAL if lg.failsafe else
                 m.MAV_STATE_ACTIVE if lg.armed else m.MAV_STATE_STANDBY)
        return m.MAVLink_heartbeat_message(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4, base,
                                           px4_custom_mode(lg.mode), state, 3)

    def sys_status(self, t_s: float, snap: Snapshot, lg: FlightLogic) -> Any:
        return self.m.MAVLink_sys_status_message(_SENSORS, _SENSORS, _SENSORS, 100, 16000,
                                                 -1, 95, 0, 0, 0, 0, 0, 0)

    def extended_sys_state(self, t_s: float, snap: Snapshot, lg: FlightLogic) -> Any:
        m = self.m
        if not lg.flying:
            landed = m.MAV_LANDED_STATE_ON_GROUND
        elif lg.mode is Mode.TAKEOFF:
            landed = m.MAV_LANDED_STATE_TAKEOFF
        elif lg.mode is Mode.LAND:
            landed = m.MAV_LANDED_STATE_LANDING
        else:
            landed = m.MAV_LANDED_STATE_IN_AIR
        return m.MAVLink_extended_sys_state_message(m.MAV_VTOL_STATE_UNDEFINED, landed)

    def home_position(self, t_s: float, snap: Snapshot, lg: FlightLogic) -> Any:
        c = self.cfg
        return self.m.MAVLink_home_position_message(
            int(c.home_lat_deg * 1e7), int(c.home_lon_deg * 1e7), int(c.home_alt_m * 1000),
            0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, _usec(t_s))

    def gps_raw_int(self, t_s: float, snap: Snapshot, lg: FlightLogic) -> Any:
        lat, lon, alt_mm = self._geodetic(snap.pos_ned_m)
        n, e = snap.vel_ned_mps[0], snap.vel_ned_mps[1]
        cog = int(math.degrees(math.atan2(e, n)) % 360 * 100)
        return self.m.MAVLink_gps_raw_int_message(
            _usec(t_s), 3, lat, lon, alt_mm, 80, 120, int(math.hypot(n, e) * 100), cog, 12)

    def autopilot_version(self, t_s: float, snap: Snapshot, lg: FlightLogic) -> Any:
        zeros8 = [0] * 8
        return self.m.MAVLink_autopilot_version_message(
            _CAPABILITIES, PX4_SW_VERSION, 0, 0, 0, zeros8, zeros8, zeros8, 0, 0, 0x5A4C,
            [0] * 18)

    # -- state --------------------------------------------------------------------------
    def attitude(self, t_s: float, snap: Snapshot, lg: FlightLogic) -> Any:
        p, q, r = snap.rates_frd_rad_s
        return self.m.MAVLink_attitude_message(_ms(t_s), snap.roll_rad, snap.pitch_rad,
                                               snap.yaw_rad, p, q, r)

    def attitude_quaternion(self, t_s: float, snap: Snapshot, lg: FlightLogic) -> Any:
        w, x, y, z = snap.quat_wxyz
        p, q, r = snap.rates_frd_rad_s
        return self.m.MAVLink_attitude_quaternion_message(_ms(t_s), w, x, y, z, p, q, r,
                                                          [0.0, 0.0, 0.0, 0.0])

    def local_position_ned(self, t_s: float, snap: Snapshot, lg: FlightLogic) -> Any:
        (x, y, z), (vx, vy, vz) = snap.pos_ned_m, snap.vel_ned_mps
        z -= lg.cfg.height_bias_m  # the EKF's height error (LogicConfig.height_bias_m)
        return self.m.MAVLink_local_position_ned_message(_ms(t_s), x, y, z, vx, vy, vz)

    def global_position_int(self, t_s: float, snap: Snapshot, lg: FlightLogic) -> Any:
        lat, lon, alt_mm = self._geodetic(snap.pos_ned_m)
        vx, vy, vz = (int(v * 100) for v in snap.vel_ned_mps)
        hdg = int(math.degrees(snap.yaw_rad) % 360 * 100)
        rel_mm = int(-snap.pos_ned_m[2] * 1000)
        return self.m.MAVLink_global_position_int_message(_ms(t_s), lat, lon, alt_mm, rel_mm,
                                                          vx, vy, vz, hdg)

    def highres_imu(self, t_s: float, snap: Snapshot, lg: FlightLogic) -> Any:
        ax, ay, az = snap.accel_frd_mps2
        gx, gy, gz = snap.rates_frd_rad_s
        return self.m.MAVLink_highres_imu_message(_usec(t_s), ax, ay, az, gx, gy, gz,
                                                  0.2, 0.0, 0.4, 1013.0, 0.0, 0.0, 25.0,
                                                  0x3F, 0)

    def distance_sensor(self, t_s: float, snap: Snapshot, lg: FlightLogic) -> Any:
        m = self.m
        cm = int(max(1.0, min(1000.0, snap.altitude_m * 100)))
        return m.MAVLink_distance_sensor_message(_ms(t_s), 1, 1000, cm,
                                                 m.MAV_DISTANCE_SENSOR_LASER, 0,
                                                 m.MAV_SENSOR_ROTATION_PITCH_270, 0)

    def landing_target(self, t_s: float, snap: Snapshot, lg: FlightLogic) -> Any:
        rel = snap.pad_rel_heading_m
        if rel is None:
            return None
        x, y, z = heading_to_body_frd(rel, snap.roll_rad, snap.pitch_rad)
        dist = math.sqrt(x * x + y * y + z * z)
        return self.m.MAVLink_landing_target_message(
            _usec(t_s), 0, MAV_FRAME_BODY_FRD, math.atan2(y, z), math.atan2(-x, z), dist,
            0.0, 0.0, x, y, z, [1.0, 0.0, 0.0, 0.0], self.m.LANDING_TARGET_TYPE_VISION_FIDUCIAL, 1)

    def _geodetic(self, ned: tuple[float, float, float]) -> tuple[int, int, int]:
        c = self.cfg
        lat = c.home_lat_deg + math.degrees(ned[0] / EARTH_RADIUS_M)
        lon = c.home_lon_deg + math.degrees(
            ned[1] / (EARTH_RADIUS_M * math.cos(math.radians(c.home_lat_deg))))
        return int(lat * 1e7), int(lon * 1e7), int((c.home_alt_m - ned[2]) * 1000)

    # -- parameters ---------------------------------------------------------------------
    def param_replies(self, msg: Any, lg: FlightLogic) -> tuple[list[Any], bool]:
        """PARAM_VALUE answers to a PARAM_REQUEST_LIST / _READ / _SET (none if unknown), and
        whether a PARAM_SET was refused (unknown name, non-finite or out-of-range value)."""
        names = list(PARAMS)
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            return [self._param_value(n, names, lg) for n in names], False
        if kind == "PARAM_REQUEST_READ":
            if 0 <= msg.param_index < len(names):
                return [self._param_value(names[msg.param_index], names, lg)], False
            name = _param_name(msg.param_id)
            return ([self._param_value(name, names, lg)] if name in PARAMS else []), False
        name = _param_name(msg.param_id)
        if name not in PARAMS:
            return [], True
        value = msg.param_value
        if PARAMS[name][1] == 6 and msg.param_type == 6:  # PX4 packs ints bytewise
            value = float(struct.unpack("<i", struct.pack("<f", value))[0])
        ok = math.isfinite(value) and lg.set_param(name, value)
        return [self._param_value(name, names, lg)], not ok

    def _param_value(self, name: str, names: list[str], lg: FlightLogic) -> Any:
        ptype = PARAMS[name][1]
        value = lg.param(name)
        if ptype == 6:
            value = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        return self.m.MAVLink_param_value_message(name.encode(), value, ptype, len(names),
                                                  names.index(name))


def _param_name(raw: Any) -> str:
    text = raw.decode(errors="replace") if isinstance(raw, bytes | bytearray) else str(raw)
    return text.rstrip("\x00")


def _ms(t_s: float) -> int:
    return int(t_s * 1000) & 0xFFFFFFFF


def _usec(t_s: float) -> int:
    return int(t_s * 1e6)
