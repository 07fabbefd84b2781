"""Ground truth of a simulated world beside a real autopilot: PX4 SIH's truth port, pure parts.

PX4's SIH sends its simulated vehicle (not the EKF estimate) as HIL_STATE_QUATERNION at
25 Hz on the truth port (../shared/px4-sitl/README.md): ``lat``/``lon`` in degE7, ``alt``
in mm above sea level, ``vx/vy/vz`` in cm/s NED, the attitude quaternion (w, x, y, z) and
body rates. There is no local x/y/z, so :func:`geodetic_to_ned` projects onto the local
NED plane about the SIH home (``SIH_LOC_LAT0``/``LON0``, ground at ``SIH_LOC_H0`` 489.4 m)
the way PX4's own map projection does (azimuthal equidistant, R = 6 371 000 m). degE7
quantises the position to 1.1 cm north and 0.75 cm east at 47°.

Everything here is pure: decode a truth sample, extrapolate it to now, put it together
with the pad into the :class:`sitl.state.TruthState` the simulated pilot watches, and
detect the touchdown that gives the landing outcome (:class:`TouchdownDetector`).
:func:`encode_hil_state` is the other direction, for the SITL's PX4-like emulation, so the
pad camera can be tried against it before real PX4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

from aerolearn.core.config import check_range
from aerolearn.core.types import LandingOutcome
from aerolearn.links.mavlink_target import euler_from_quat
from sitl.state import TruthState
from sitl.world.pad import PadConfig, landing_outcome

EARTH_RADIUS_M = 6_371_000.0  # PX4's CONSTANTS_RADIUS_OF_EARTH


@dataclass(frozen=True)
class GeoOrigin:
    """Where local NED (0, 0, 0) is: SIH's home and ground height (PX4 SITL defaults)."""

    lat_deg: float = 47.397742  # SIH_LOC_LAT0
    lon_deg: float = 8.545594  # SIH_LOC_LON0
    ground_alt_m: float = 489.4  # SIH_LOC_H0: the floor

    def __post_init__(self) -> None:
        check_range("lat_deg", self.lat_deg, -89.0, 89.0)
        check_range("lon_deg", self.lon_deg, -180.0, 180.0)
        check_range("ground_alt_m", self.ground_alt_m, -500.0, 9000.0)


def geodetic_to_ned(o: GeoOrigin, lat_deg: float, lon_deg: float,
                    alt_m: float) -> tuple[float, float, float]:
    """Latitude/longitude/altitude → NED metres about ``o`` (down = below the floor)."""
    lat0, lon0 = math.radians(o.lat_deg), math.radians(o.lon_deg)
    lat, dlon = math.radians(lat_deg), math.radians(lon_deg) - lon0
    cos_c = math.sin(lat0) * math.sin(lat) + math.cos(lat0) * math.cos(lat) * math.cos(dlon)
    c = math.acos(max(-1.0, min(1.0, cos_c)))
    k = c / math.sin(c) if abs(c) > 1e-12 else 1.0
    n = k * (math.cos(lat0) * math.sin(lat) - math.sin(lat0) * math.cos(lat) * math.cos(dlon))
    e = k * math.cos(lat) * math.sin(dlon)
    return (n * EARTH_RADIUS_M, e * EARTH_RADIUS_M, o.ground_alt_m - alt_m)


def ned_to_geodetic(o: GeoOrigin, ned_m: tuple[float, float, float]
                    ) -> tuple[float, float, float]:
    """Inverse of :func:`geodetic_to_ned`: (lat_deg, lon_deg, alt_m)."""
    x, y = ned_m[0] / EARTH_RADIUS_M, ned_m[1] / EARTH_RADIUS_M
    lat0, lon0 = math.radians(o.lat_deg), math.radians(o.lon_deg)
    c = math.hypot(x, y)
    if c < 1e-12:
        lat, lon = lat0, lon0
    else:
        sc, cc = math.sin(c), math.cos(c)
        lat = math.asin(cc * math.sin(lat0) + x * sc * math.cos(lat0) / c)
        lon = lon0 + math.atan2(y * sc, c * math.cos(lat0) * cc - x * math.sin(lat0) * sc)
    return (math.degrees(lat), math.degrees(lon), o.ground_alt_m - ned_m[2])


class VehicleTruth(NamedTuple):
    """One truth sample of the vehicle, stamped with the receiver's clock."""

    t_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_mps: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    omega_frd_rad_s: tuple[float, float, float]


def decode_hil_state(msg: Any, origin: GeoOrigin, t_s: float) -> VehicleTruth:
    """HIL_STATE_QUATERNION (SIH's units) → :class:`VehicleTruth` in local NED."""
    pos = geodetic_to_ned(origin, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
    w, x, y, z = (float(v) for v in msg.attitude_quaternion)
    if w < 0.0:  # SIH sends (-1, 0, 0, 0) at rest: the same rotation, flipped sign
        w, x, y, z = -w, -x, -y, -z
    return VehicleTruth(t_s, pos, (msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01), (w, x, y, z),
                        (float(msg.rollspeed), float(msg.pitchspeed), float(msg.yawspeed)))


def encode_hil_state(mav: Any, origin: GeoOrigin, pos_ned_m: tuple[float, float, float],
                     vel_ned_mps: tuple[float, float, float],
                     quat_wxyz: tuple[float, float, float, float],
                     omega_frd_rad_s: tuple[float, float, float]) -> Any:
    """A HIL_STATE_QUATERNION as SIH sends it (time_usec 0, accelerations 0)."""
    lat, lon, alt = ned_to_geodetic(origin, pos_ned_m)
    v = [max(-32767, min(32767, round(c * 100.0))) for c in vel_ned_mps]
    return mav.hil_state_quaternion_encode(
        0, [float(q) for q in quat_wxyz], *(float(w) for w in omega_frd_rad_s),
        round(lat * 1e7), round(lon * 1e7), round(alt * 1000.0), v[0], v[1], v[2], 0, 0,
        0, 0, 0)


def extrapolate(v: VehicleTruth, t_s: float, max_s: float = 0.2) -> VehicleTruth:
    """The sample moved on at its velocity to ``t_s`` (at most ``max_s``): a 25 Hz truth
    read at a 50 Hz tick or a 30 Hz camera frame."""
    dt = max(0.0, min(max_s, t_s - v.t_s))
    p, u = v.pos_ned_m, v.vel_ned_mps
    return v._replace(t_s=v.t_s + dt, pos_ned_m=(p[0] + u[0] * dt, p[1] + u[1] * dt,
                                                p[2] + u[2] * dt))


def pad_surface_m(pad: PadConfig, pad_ne: tuple[float, float], ne: tuple[float, float]) -> float:
    """Height of the surface under ``ne``: the pad's top inside its square, else the floor."""
    half = 0.5 * pad.size_m
    inside = abs(ne[0] - pad_ne[0]) <= half and abs(ne[1] - pad_ne[1]) <= half
    return pad.height_m if inside else 0.0


def world_truth(v: VehicleTruth, pad: PadConfig, pad_state: tuple[float, float, float, float],
                landed: bool = False) -> TruthState:
    """Vehicle + pad (north, east, v_north, v_east) as the simulator's :class:`TruthState`."""
    pn, pe, pvn, pve = pad_state
    (n, e, d), yaw = v.pos_ned_m, euler_from_quat(v.quat_wxyz)[2]
    c, s = math.cos(yaw), math.sin(yaw)
    dn, de, dd = pn - n, pe - e, -pad.height_m - d
    return TruthState(
        t_s=v.t_s, pos_ned_m=v.pos_ned_m, vel_ned_mps=v.vel_ned_mps, quat_wxyz=v.quat_wxyz,
        omega_frd_rad_s=v.omega_frd_rad_s, yaw_rad=yaw,
        altitude_m=-d - pad_surface_m(pad, (pn, pe), (n, e)),
        pad_pos_ned_m=(pn, pe, -pad.height_m), pad_vel_ned_mps=(pvn, pve, 0.0),
        pad_rel_heading_m=(c * dn + s * de, -s * dn + c * de, dd),
        rotor_speed_rad_s=(math.nan,) * 4, landed=landed)


@dataclass(frozen=True)
class TouchdownConfig:
    """When a truth sample counts as touchdown: the CG within ``contact_margin_m`` of its
    resting height over the surface (``gear_depth_m``: 0 in SIH, whose vehicle rests with
    its CG on the floor; 0.12 in the project's SITL), after being ``arm_height_m`` up."""

    gear_depth_m: float = 0.0
    contact_margin_m: float = 0.03
    arm_height_m: float = 0.3
    crash_speed_mps: float = 2.5

    def __post_init__(self) -> None:
        check_range("gear_depth_m", self.gear_depth_m, 0.0, 1.0)
        check_range("contact_margin_m", self.contact_margin_m, 0.001, 0.5)
        check_range("arm_height_m", self.arm_height_m, 0.0, 10.0)
        check_range("crash_speed_mps", self.crash_speed_mps, 0.1, 20.0)


class TouchdownDetector:
    """The first touchdown after :meth:`begin`, from truth, as a :class:`LandingOutcome`.

    The first sample within the contact margin is up to one truth period (40 ms) early; its
    position is carried on at its velocity to the height of contact (at most 0.1 s)."""

    def __init__(self, cfg: TouchdownConfig) -> None:
        self.cfg = cfg
        self.t0_s = 0.0
        self.armed = False
        self.outcome: LandingOutcome | None = None

    def begin(self, t_s: float) -> None:
        """A new episode starts at ``t_s`` (the vehicle is in the air at its start)."""
        self.t0_s, self.armed, self.outcome = t_s, False, None

    def update(self, truth: TruthState, pad: PadConfig) -> LandingOutcome | None:
        """Feed one sample; returns the outcome once, at the touchdown."""
        if self.outcome is not None:
            return None
        h = truth.altitude_m - self.cfg.gear_depth_m
        if not self.armed:
            self.armed = h > self.cfg.arm_height_m
            return None
        if h > self.cfg.contact_margin_m:
            return None
        vn, ve, vd = truth.vel_ned_mps
        lead = min(max(h, 0.0) / vd, 0.1) if vd > 0.01 else 0.0  # on to the contact itself
        pvn, pve, _ = truth.pad_vel_ned_mps
        rel = (truth.pos_ned_m[0] - truth.pad_pos_ned_m[0] + (vn - pvn) * lead,
               truth.pos_ned_m[1] - truth.pad_pos_ned_m[1] + (ve - pve) * lead)
        half = 0.5 * pad.size_m
        on_pad = abs(rel[0]) <= half and abs(rel[1]) <= half
        pv = truth.pad_vel_ned_mps if on_pad else (0.0, 0.0, 0.0)
        speed = math.dist(truth.vel_ned_mps, pv)
        reason = "touchdown" if speed <= self.cfg.crash_speed_mps else "crash"
        self.outcome = landing_outcome(pad, reason, rel, speed, truth.t_s - self.t0_s)
        return self.outcome
