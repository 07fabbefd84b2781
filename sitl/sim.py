"""The lockstep SITL: vehicle + inner loop + pad + wind + sensors, one seeded episode.

``step(dt)`` advances by whole fixed physics steps (``physics_hz``); the inner loop, the
wind and the sensors run at their own divided rates inside it (see sitl.inner_loop and
sitl.world.sensors). The scalar hot path is plain floats and ``math`` (numpy per call would be
~20× slower for one vehicle); sitl.batched runs the same equations over numpy arrays.

Randomness: ``reset(seed=...)`` makes one ``np.random.Generator`` and spawns a child per
consumer (wind, mocap+altitude, pad camera, IMU), so reading a sensor more or less often
never changes the trajectory or another sensor.

Episode end: touchdown of a landing-gear point on the surface under it (pad top or floor),
crash (touchdown faster than ``crash_speed_mps`` or tilt beyond ``crash_tilt_rad``),
``pad_side_collision`` (a foot ran into the pad's side, not down onto its top: never a
landing), leaving the geofence box/ceiling, or timeout. After the end ``step`` integrates no
more physics and the outcome is frozen; the clock and the pad still advance. A vehicle
stopped by a surface (touchdown, crash, pad side collision) is at rest: velocity and body
rates 0, or riding along with the pad it landed on at the pad's velocity. After a geofence
exit or a timeout the state stays the snapshot of the flight at its end.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field

import numpy as np

from aerolearn.core.config import check_file, check_positive, check_range
from aerolearn.core.errors import ConfigError
from aerolearn.core.types import (
    LandingOutcome,
    StartPose,
    TargetState,
    VehicleState,
    VelocityCommand,
)
from sitl.inner_loop import (
    InnerLoopConfig,
    attitude_command,
    clamp_attitude,
    clamp_velocity,
    make_gains,
    rate_loop,
    velocity_loop,
)
from sitl.physics.dynamics import (
    lowest_foot_height,
    make_plant,
    pad_side_impact,
    rotation,
    step,
    trimmed_hover,
    yaw_of,
)
from sitl.physics.params import VehicleParams, load_vehicle, resolve_path
from sitl.physics.plant import GRAVITY_MPS2, SCALAR, State
from sitl.physics.wind import WindConfig, gust_coeffs, gust_step, initial_gust, mean_wind_ned
from sitl.state import ImuSample, TruthState
from sitl.world.pad import PadConfig, PadTrack, landing_outcome, surface_height
from sitl.world.sensors import NormalStream, SensorConfig, TargetQueue

__all__ = ["PadConfig", "SensorConfig", "SimConfig", "Simulator", "WindConfig",
           "InnerLoopConfig"]


#: outcomes in which a surface stopped the vehicle: its frozen state is at rest
STOPPED = ("touchdown", "crash", "pad_side_collision")


def check_step(dt_s: object) -> float:
    """``dt_s`` as a float if it is a finite real number >= 0, else a ValueError naming it."""
    dt = float(dt_s) if isinstance(dt_s, numbers.Real) else math.nan
    if not 0.0 <= dt < math.inf:
        raise ValueError(f"dt_s must be a finite number of seconds >= 0, got {dt_s!r}")
    return dt


@dataclass(frozen=True)
class SimConfig:
    """Everything the SITL needs; load with ``aerolearn.core.config.from_mapping``."""

    physics_hz: float = 500.0
    vehicle_file: str = "configs/vehicle.toml"
    max_episode_s: float = 60.0
    geofence_half_m: float = 10.0  # box centred on the origin
    ceiling_m: float = 6.0  # above the floor
    crash_speed_mps: float = 2.5
    crash_tilt_rad: float = 1.396  # 80°
    ground_effect: bool = True
    ground_effect_gain: float = 1.0  # × Cheeseman–Bennett's (R/4z)² term (1 = the model)
    pad: PadConfig = field(default_factory=PadConfig)
    wind: WindConfig = field(default_factory=WindConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    inner_loop: InnerLoopConfig = field(default_factory=InnerLoopConfig)

    def __post_init__(self) -> None:
        check_range("physics_hz", self.physics_hz, 50.0, 10000.0)
        check_file("vehicle_file", resolve_path(self.vehicle_file))
        for name in ("max_episode_s", "geofence_half_m", "ceiling_m", "crash_speed_mps"):
            check_positive(name, getattr(self, name))
        check_range("max_episode_s", self.max_episode_s, None, 3600.0, "s of simulated flight")
        check_range("geofence_half_m", self.geofence_half_m, None, 1000.0, "m")
        check_range("ceiling_m", self.ceiling_m, None, 120.0, "m, the small-drone ceiling")
        check_range("crash_speed_mps", self.crash_speed_mps, None, 20.0, "m/s")
        for name in ("mocap_hz", "altitude_hz", "target_hz"):
            check_range(f"sensors.{name}", getattr(self.sensors, name), None, self.physics_hz,
                        "Hz; sensors are sampled in the physics loop, at most physics_hz")
        check_range("crash_tilt_rad", self.crash_tilt_rad, 0.1, math.pi)
        check_range("ground_effect_gain", self.ground_effect_gain, 0.0, 3.0,
                    "× the model's ground effect; 3 gives 4× thrust at the R/2 clip")
        for key, hz in (("inner_loop.rate_loop_hz", self.inner_loop.rate_loop_hz),
                        ("inner_loop.velocity_loop_hz", self.inner_loop.velocity_loop_hz),
                        ("wind.update_hz", self.wind.update_hz)):
            ratio = self.physics_hz / hz
            if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
                raise ConfigError(key, f"physics_hz ({self.physics_hz}) must be a whole "
                                  f"multiple of it, got {hz}", value=hz)

    def divider(self, hz: float) -> int:
        """Physics steps per tick of a loop running at ``hz``."""
        return round(self.physics_hz / hz)


class Simulator:
    """One simulated vehicle in lockstep. See the module docstring for the contract."""

    def __init__(self, cfg: SimConfig | None = None) -> None:
        self.cfg = cfg or SimConfig()
        self.vehicle: VehicleParams = load_vehicle(resolve_path(self.cfg.vehicle_file))
        self._h = 1.0 / self.cfg.physics_hz
        self._gains = make_gains(self.cfg.inner_loop, self.vehicle)
        self._div_vel = self.cfg.divider(self.cfg.inner_loop.velocity_loop_hz)
        self._div_rate = self.cfg.divider(self.cfg.inner_loop.rate_loop_hz)
        self._div_wind = self.cfg.divider(self.cfg.wind.update_hz)
        self._gust_c = gust_coeffs(self.cfg.wind, self._div_wind * self._h)
        self.reset(seed=0, start=StartPose(0.0, 0.0, 1.0))

    # ---- episode ----------------------------------------------------------------------------
    def reset(self, *, seed: int, start: StartPose, pad: PadConfig | None = None) -> TruthState:
        """New episode: vehicle in trimmed hover at ``start``, everything seeded by ``seed``."""
        cfg = self.cfg
        self._pad_cfg = pad or cfg.pad
        self._track = PadTrack(self._pad_cfg)
        self._pad_ne = self._track.state(0.0)
        root = np.random.default_rng(seed)
        wind_rng, mocap_rng, cam_rng, imu_rng = root.spawn(4)
        self._wind_stream = NormalStream(wind_rng)
        self._mocap_stream = NormalStream(mocap_rng)
        self._imu_stream = NormalStream(imu_rng)
        self._targets = TargetQueue(cfg.sensors, NormalStream(cam_rng))
        b = imu_rng.standard_normal(6).tolist()
        sc = cfg.sensors
        self._imu_bias = tuple([sc.imu_accel_bias_mps2 * v for v in b[:3]]
                               + [sc.imu_gyro_bias_rad_s * v for v in b[3:]])
        self._wind_mean = mean_wind_ned(cfg.wind, wind_rng)
        self._gust = initial_gust(cfg.wind, self._wind_stream.take(3))
        self._wind = tuple(m + g for m, g in zip(self._wind_mean, self._gust, strict=True))
        self.set_payload(0.0, (0.0, 0.0, 0.0))
        self._padt = self._pad_tuple()
        self._s, self._wcmd, ratio = trimmed_hover(
            self._plant, start.north_m, start.east_m, start.altitude_m, start.yaw_rad, self._padt)
        if lowest_foot_height(SCALAR, self._plant, self._s, rotation(*self._s[6:10]),
                              self._padt) <= 0.0:
            raise ValueError(f"start {start} puts the landing gear into the surface")
        self._mode, self._sp = "velocity", (0.0, 0.0, 0.0, 0.0)
        self._hover_id = GRAVITY_MPS2 * (1.0 - 1.0 / ratio)
        self._vinteg = (0.0, 0.0, self._hover_id, start.yaw_rad, 0.0)
        q = self._s[6:10]
        self._att = (*q, self._plant.mass_kg * GRAVITY_MPS2 / ratio, 0.0,
                     cfg.inner_loop.att_yaw_p)
        self._rl = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._n, self._t_req = 0, 0.0
        self._outcome: LandingOutcome | None = None
        self._landed = False
        self._carry: tuple[float, float] | None = None
        self._vs_cache: VehicleState | None = None
        self._next_sense = [0.0, 0.0, 0.0]  # mocap, altitude, camera
        self._s_prev = self._s
        self._sense(0.0, self._s, self._s, self._padt)
        return self.truth()

    def step(self, dt_s: float) -> None:
        """Advance ``dt_s`` in whole physics steps (the remainder carries over).

        ``dt_s`` must be finite and >= 0 (0 is a no-op); anything else is refused with a
        ValueError before any state changes.
        """
        t_req = self._t_req + check_step(dt_s)
        target = int(t_req * self.cfg.physics_hz + 1e-6)
        self._t_req = t_req
        if target <= self._n:
            return
        if self._outcome is None:
            self._run(target - self._n)
        if self._n < target:  # episode over: the clock and the pad go on
            self._n = target
            self._ride()

    def _run(self, n: int) -> None:
        """The hot loop: inner loop, wind, physics, end checks, sensor ticks."""
        ops, pl, g, h = SCALAR, self._plant, self._gains, self._h
        s, wc, att, rl, integ = self._s, self._wcmd, self._att, self._rl, self._vinteg
        wind, padt, gust, wm = self._wind, self._padt, self._gust, self._wind_mean
        dv, dr, dw, k = self._div_vel, self._div_rate, self._div_wind, self._n
        vdt, rdt, gc, take = dv * h, dr * h, self._gust_c, self._wind_stream.take
        far_lim, low_lim = padt[2] + self._reach, self._pad_cfg.height_m + self._reach + 0.05
        cos_crash, fence, ceil = (math.cos(self.cfg.crash_tilt_rad), self.cfg.geofence_half_m,
                                  self.cfg.ceiling_m)
        t_end, moving, vel_mode, sp = self.cfg.max_episode_s - 1e-9, self._track.moving, \
            self._mode == "velocity", self._sp
        next_sense, reason, prev = min(self._next_sense) - 1e-9, "", self._s_prev
        for _ in range(n):
            if k % dv == 0:
                yaw = yaw_of(ops, s[6], s[7], s[8], s[9])
                if vel_mode:
                    att, integ = velocity_loop(ops, g, s, yaw, sp, integ, vdt)
                else:
                    att = attitude_command(ops, g, yaw, sp)
            if k % dr == 0:
                wc, rl = rate_loop(ops, g, s, att, rl, rdt)
            if k % dw == 0:
                gust = gust_step(gc, gust, take(3))
                wind = (wm[0] + gust[0], wm[1] + gust[1], wm[2] + gust[2])
            far = abs(s[0] - padt[0]) > far_lim or abs(s[1] - padt[1]) > far_lim
            prev, s = s, step(ops, pl, s, wc, wind, None if far else padt)
            k += 1
            t = k * h
            if moving:
                self._pad_ne = p = self._track.state(t)
                padt = (p[0], p[1], padt[2], padt[3])
            if 1.0 - 2.0 * (s[7] * s[7] + s[8] * s[8]) < cos_crash:
                reason = "crash"
            elif -s[2] < low_lim and lowest_foot_height(ops, pl, s, rotation(*s[6:10]),
                                                        padt) <= 0.0:
                reason = "touchdown"
            elif abs(s[0]) > fence or abs(s[1]) > fence or -s[2] > ceil:
                reason = "geofence"
            elif t >= t_end:
                reason = "timeout"
            if reason or t >= next_sense:
                self._sense(t, s, prev, padt)
                next_sense = min(self._next_sense) - 1e-9
                if reason:
                    break
        self._s, self._wcmd, self._att, self._rl, self._vinteg = s, wc, att, rl, integ
        self._s_prev = prev
        self._wind, self._padt, self._gust, self._n = wind, padt, gust, k
        if reason:
            self._end(reason)

    # ---- commands -------------------------------------------------------------------------
    def set_velocity_setpoint(self, cmd: VelocityCommand) -> None:
        """Offboard body-velocity mode: heading-frame forward/right, down (m/s), yaw rate."""
        if self._mode != "velocity":
            self._enter_velocity_mode()
        self._sp = clamp_velocity(self.cfg.inner_loop, cmd.forward_mps, cmd.right_mps,
                                  cmd.down_mps, cmd.yaw_rate_rad_s)

    def set_attitude_setpoint(self, roll_rad: float, pitch_rad: float, yaw_rate_rad_s: float,
                              throttle: float) -> None:
        """Attitude mode (ROSFlight ROLL_PITCH_YAWRATE_THROTTLE); throttle is thrust/full."""
        self._mode = "attitude"
        self._sp = clamp_attitude(self.cfg.inner_loop, roll_rad, pitch_rad, yaw_rate_rad_s,
                                  throttle)

    def set_payload(self, mass_delta_kg: float,
                    cg_offset_frd_m: tuple[float, float, float]) -> None:
        """Change mass and CG relative to the nominal vehicle (replaces an earlier change)."""
        cx, cy, cz = (float(v) for v in cg_offset_frd_m)
        pl = make_plant(self.vehicle, self._h, float(mass_delta_kg), (cx, cy, cz),
                        self.cfg.ground_effect, self.cfg.ground_effect_gain)
        self._plant = pl
        self._reach = max(math.sqrt(x * x + y * y + z * z)
                          for x, y, z in pl.rotors_frd_m + pl.feet_frd_m)

    def _enter_velocity_mode(self) -> None:
        """Switching into velocity mode: integrators from hover, heading held where it is."""
        s = self._s
        self._mode = "velocity"
        self._vinteg = (0.0, 0.0, self._hover_id, yaw_of(SCALAR, s[6], s[7], s[8], s[9]), s[12])

    # ---- clock and outcome ----------------------------------------------------------------
    @property
    def t_s(self) -> float:
        return self._n * self._h

    @property
    def done(self) -> bool:
        return self._outcome is not None

    @property
    def outcome(self) -> LandingOutcome | None:
        return self._outcome

    @property
    def hover_throttle(self) -> float:
        """Throttle (attitude mode) that carries the nominal weight out of ground effect."""
        return self._gains.mass_kg * GRAVITY_MPS2 / self._gains.thrust_max_n

    # ---- observations ---------------------------------------------------------------------
    def truth(self) -> TruthState:
        s = self._s
        pn, pe = self._pad_ne[0], self._pad_ne[1]
        top = self._pad_cfg.height_m
        yaw = yaw_of(SCALAR, s[6], s[7], s[8], s[9])
        c, sn = math.cos(yaw), math.sin(yaw)
        dn, de, dd = pn - s[0], pe - s[1], -top - s[2]
        return TruthState(
            t_s=self.t_s, pos_ned_m=(s[0], s[1], s[2]), vel_ned_mps=(s[3], s[4], s[5]),
            quat_wxyz=(s[6], s[7], s[8], s[9]), omega_frd_rad_s=(s[10], s[11], s[12]),
            yaw_rad=yaw, altitude_m=-s[2] - self.surface_height_m(s[0], s[1]),
            pad_pos_ned_m=(pn, pe, -top), pad_vel_ned_mps=(self._pad_ne[2], self._pad_ne[3], 0.0),
            pad_rel_heading_m=(c * dn + sn * de, -sn * dn + c * de, dd),
            rotor_speed_rad_s=(s[13], s[14], s[15], s[16]), landed=self._landed,
        )

    def vehicle_state(self) -> VehicleState:
        """Latest mocap sample (noisy pos/vel/yaw), altitude-sensor reading, IMU up-accel."""
        if self._vs_cache is None:
            self._vs_cache = self._mocap_measurement()
        return self._vs_cache

    def target_state(self) -> TargetState | None:
        """Newest delivered pad measurement (t_s = capture time); None before the first."""
        return self._targets.latest(self.t_s)

    def imu(self) -> ImuSample:
        """Accelerometer (specific force) and gyro now, with noise and per-episode bias."""
        fx, fy, fz = self._specific_force(self._s, self._s_prev)
        s, n, b, c = self._s, self._imu_stream.take(6), self._imu_bias, self.cfg.sensors
        a, gy = c.imu_accel_noise_mps2, c.imu_gyro_noise_rad_s
        return ImuSample(
            self.t_s,
            (fx + b[0] + a * n[0], fy + b[1] + a * n[1], fz + b[2] + a * n[2]),
            (s[10] + b[3] + gy * n[3], s[11] + b[4] + gy * n[4], s[12] + b[5] + gy * n[5]),
        )

    def surface_height_m(self, north_m: float, east_m: float) -> float:
        """Pad top if (north, east) is inside the pad square, else the floor (0)."""
        return float(surface_height(SCALAR, north_m, east_m, self._pad_tuple()))

    def _pad_tuple(self) -> tuple[float, float, float, float]:
        return (self._pad_ne[0], self._pad_ne[1], 0.5 * self._pad_cfg.size_m,
                self._pad_cfg.height_m)

    def _specific_force(self, s: State, prev: State) -> tuple[float, float, float]:
        """Non-gravity acceleration in body FRD over the last step: what an accelerometer reads.

        From the velocity change of the last physics step, which the integrator made
        exactly R·F/m + g (so this equals the aerodynamic force / mass, without
        recomputing it); at rest on a surface it is the reaction to gravity.
        """
        h = self._h
        an, ae = (s[3] - prev[3]) / h, (s[4] - prev[4]) / h
        ad = (s[5] - prev[5]) / h - GRAVITY_MPS2
        r = rotation(prev[6], prev[7], prev[8], prev[9])
        return (r[0] * an + r[3] * ae + r[6] * ad, r[1] * an + r[4] * ae + r[7] * ad,
                r[2] * an + r[5] * ae + r[8] * ad)

    def _sense(self, t: float, s: State, prev: State,
               padt: tuple[float, float, float, float]) -> None:
        """Take the sensor samples that are due at ``t`` (mocap, altitude, camera)."""
        c, nxt = self.cfg.sensors, self._next_sense
        if t >= nxt[0] - 1e-9:
            self._mocap = (t, s, prev, self._mocap_stream.take(8))
            self._vs_cache = None
            nxt[0] = (math.floor(t * c.mocap_hz + 1e-6) + 1) / c.mocap_hz
        if t >= nxt[1] - 1e-9:
            alt = -s[2] - surface_height(SCALAR, s[0], s[1], padt)
            self._altitude = (t, alt + c.altitude_noise_m * self._mocap_stream.take(1)[0])
            self._vs_cache = None
            nxt[1] = (math.floor(t * c.altitude_hz + 1e-6) + 1) / c.altitude_hz
        if t >= nxt[2] - 1e-9:
            yaw = yaw_of(SCALAR, s[6], s[7], s[8], s[9])
            self._targets.capture(t, (s[0], s[1], s[2]), yaw, (padt[0], padt[1], -padt[3]))
            nxt[2] = (math.floor(t * c.target_hz + 1e-6) + 1) / c.target_hz

    def _end(self, reason: str) -> None:
        """Record the outcome; a vehicle stopped by a surface is put at rest (see STOPPED)."""
        s, t = self._s, self.t_s
        if reason == "touchdown" and pad_side_impact(SCALAR, self._plant, s, self._s_prev,
                                                     self._padt):
            reason = "pad_side_collision"
        pn, pe, pvn, pve = self._pad_ne
        rel = (s[0] - pn, s[1] - pe)
        half = 0.5 * self._pad_cfg.size_m
        over_pad = abs(rel[0]) <= half and abs(rel[1]) <= half
        vs = (pvn, pve) if over_pad else (0.0, 0.0)
        speed = math.sqrt((s[3] - vs[0]) ** 2 + (s[4] - vs[1]) ** 2 + s[5] ** 2)
        if reason == "touchdown" and speed > self.cfg.crash_speed_mps:
            reason = "crash"
        if reason in ("geofence", "timeout"):
            speed = math.nan
        self._outcome = landing_outcome(self._pad_cfg, reason, rel, speed, t)
        self._landed = reason == "touchdown"
        if reason in STOPPED:
            vs = vs if self._landed else (0.0, 0.0)
            self._s = self._s_prev = (*s[:3], vs[0], vs[1], 0.0, *s[6:10], 0.0, 0.0, 0.0,
                                      *s[13:])
        if self._landed and over_pad:
            self._carry = (rel[0], rel[1])

    def _ride(self) -> None:
        """After the end: move the pad to the current time; a vehicle landed on it rides."""
        t = self.t_s
        self._pad_ne = p = self._track.state(t)
        self._padt = self._pad_tuple()
        if self._carry is not None:
            s = self._s
            self._s = (p[0] + self._carry[0], p[1] + self._carry[1], s[2], p[2], p[3],
                       *s[5:])
        self._s_prev = self._s
        self._sense(t, self._s, self._s, self._padt)

    def _mocap_measurement(self) -> VehicleState:
        t, s, prev, n = self._mocap
        c = self.cfg.sensors
        up = -(s[5] - prev[5]) / self._h  # upward acceleration over the last physics step
        yaw = yaw_of(SCALAR, s[6], s[7], s[8], s[9]) + c.mocap_yaw_noise_rad * n[6]
        p, v = c.mocap_pos_noise_m, c.mocap_vel_noise_mps
        return VehicleState(
            t_s=t, pos_ned_m=(s[0] + p * n[0], s[1] + p * n[1], s[2] + p * n[2]),
            vel_ned_mps=(s[3] + v * n[3], s[4] + v * n[4], s[5] + v * n[5]),
            yaw_rad=math.atan2(math.sin(yaw), math.cos(yaw)), altitude_m=self._altitude[1],
            armed=True, landed=self._landed,
            accel_up_mps2=up - self._imu_bias[2] + c.imu_accel_noise_mps2 * n[7],
        )
