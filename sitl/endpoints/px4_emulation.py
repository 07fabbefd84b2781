"""PX4 behaviour for the SITL MAVLink vehicle: modes, commands, setpoints, failsafe.

No networking here: :class:`FlightLogic` turns commands and setpoints (already decoded)
into mode changes, and each tick into a body-velocity setpoint for the simulator's
offboard-style inner loop;  guidance is pure (:mod:`sitl.endpoints.px4_guidance`;
setpoint decoding and the state snapshot are in :mod:`sitl.endpoints.px4_inputs`). See
:mod:`sitl.endpoints.mavlink_vehicle` for the behaviour as a whole; numbers named like PX4
parameters (COM_OF_LOSS_T, MIS_TAKEOFF_ALT, ...) mean what they mean in PX4 and can be
read and set through the MAVLink parameter protocol.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass
from typing import Any, Literal

from aerolearn.core.config import check_choice, check_positive, check_range
from aerolearn.core.errors import ConfigError
from aerolearn.core.types import LandingOutcome, StartPose, VelocityCommand
from aerolearn.links.mavlink_target import ned_to_heading
from sitl.endpoints.px4_guidance import Px4VelocityResponse, goto, land_speed, offboard, rtl
from sitl.endpoints.px4_inputs import Setpoint, decode_setpoint

# MAV_RESULT values (protocol numbers)
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED = 0, 1, 2, 3
# MAV_CMD values handled here
CMD_NAV_LAND, CMD_NAV_TAKEOFF, CMD_DO_SET_MODE, CMD_ARM_DISARM = 21, 22, 176, 400
MAX_TAKEOFF_ALT_M = 120.0  # above home; the usual legal ceiling for small UAS


class Mode(enum.Enum):
    """The PX4 modes the SITL flies (POSCTL has no sticks here: it holds)."""

    POSCTL = "POSCTL"
    HOLD = "HOLD"
    TAKEOFF = "TAKEOFF"
    LAND = "LAND"
    OFFBOARD = "OFFBOARD"
    RTL = "RTL"


#: (main, sub) of PX4's custom mode; custom_mode = main << 16 | sub << 24
PX4_MAIN_SUB: dict[Mode, tuple[int, int]] = {
    Mode.POSCTL: (3, 0),
    Mode.HOLD: (4, 3),
    Mode.TAKEOFF: (4, 2),
    Mode.LAND: (4, 6),
    Mode.OFFBOARD: (6, 0),
    Mode.RTL: (4, 5),
}
_MODE_BY_MAIN_SUB = {v: k for k, v in PX4_MAIN_SUB.items()}


def px4_custom_mode(mode: Mode) -> int:
    main, sub = PX4_MAIN_SUB[mode]
    return (main << 16) | (sub << 24)


@dataclass(frozen=True)
class LogicConfig:
    """PX4 behaviour; the defaults are PX4's (main 2026-03, SITL) for the parameters named
    in the comments, measured against PX4 SIH by tests/conformance."""

    start_mode: Literal["air", "ground"] = "air"
    takeoff_alt_m: float = 2.5  # MIS_TAKEOFF_ALT
    takeoff_reset_alt_m: float = 0.3  # simulator restart height for a take-off
    of_loss_timeout_s: float = 1.0  # COM_OF_LOSS_T
    offboard_loss_action: int = 0  # COM_OBL_RC_ACT: 0-2 -> NAV_RCL_ACT, 3 RTL, 4 Land, 5 Hold
    rc_loss_action: int = 2  # NAV_RCL_ACT: 0/1 Hold, 2 Return, 3 Land
    hold_then_land_s: float = 5.0  # SIM_OBL_LAND_T; 0 = stay in the failsafe hold
    disarm_after_land_s: float = 2.0  # COM_DISARM_LAND
    disarm_preflight_s: float = 10.0  # COM_DISARM_PRFLT
    obc_loss_s: float = 5.0  # COM_OBC_LOSS_T (answered; the emulation has no warning)
    land_speed_mps: float = 0.7  # MPC_LAND_SPEED
    land_crawl_mps: float = 0.3  # MPC_LAND_CRWL, below MPC_LAND_ALT3 (range finder)
    land_crawl_alt_m: float = 1.0  # MPC_LAND_ALT3
    takeoff_speed_mps: float = 1.5  # MPC_TKO_SPEED
    takeoff_ramp_s: float = 3.0  # MPC_TKO_RAMP_T
    rtl_return_alt_m: float = 30.0  # RTL_RETURN_ALT (above home; no cone)
    rtl_climb_mps: float = 3.0  # MPC_Z_V_AUTO_UP
    land_z_vel_max_mps: float = 0.25  # LNDMC_Z_VEL_MAX
    land_detect_s: float = 1.5  # touchdown -> landed (PX4's land-detector hysteresis)
    velocity_response: Literal["direct", "px4_sih"] = "direct"  # offboard velocity lag
    max_speed_mps: float = 2.0  # horizontal limit of position control
    position_gain_per_s: float = 1.2
    yaw_gain_per_s: float = 1.5
    max_yaw_rate_rad_s: float = 1.0
    home_lat_deg: float = 47.397742  # PX4 SITL's default home
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0
    # EKF height error: PX4's local z (LOCAL_POSITION_NED, position setpoints) this far
    # above the truth; PX4 SIH's GPS/baro height puts it metres off (issue 9). The range
    # sensor still reads the true height above ground.
    height_bias_m: float = 0.0

    def __post_init__(self) -> None:
        check_choice("start_mode", self.start_mode, ("air", "ground"))
        check_choice("offboard_loss_action", self.offboard_loss_action, (0, 1, 2, 3, 4, 5))
        check_choice("rc_loss_action", self.rc_loss_action, (0, 1, 2, 3))
        check_choice("velocity_response", self.velocity_response, ("direct", "px4_sih"))
        check_range("takeoff_alt_m", self.takeoff_alt_m, 0.5, 50.0)
        check_range("takeoff_reset_alt_m", self.takeoff_reset_alt_m, 0.05, self.takeoff_alt_m)
        check_range("of_loss_timeout_s", self.of_loss_timeout_s, 0.1, 60.0)
        check_range("hold_then_land_s", self.hold_then_land_s, 0.0, 600.0)
        check_range("rtl_return_alt_m", self.rtl_return_alt_m, 1.0, 150.0)
        check_range("height_bias_m", self.height_bias_m, -10.0, 10.0)
        check_range("takeoff_ramp_s", self.takeoff_ramp_s, 0.0, 10.0)
        limits = {"disarm_after_land_s": 600.0, "disarm_preflight_s": 600.0,
                  "obc_loss_s": 600.0, "land_speed_mps": 5.0, "land_crawl_mps": 5.0,
                  "land_crawl_alt_m": 50.0, "rtl_climb_mps": 10.0, "takeoff_speed_mps": 5.0,
                  "land_z_vel_max_mps": 5.0, "land_detect_s": 60.0, "max_speed_mps": 20.0,
                  "position_gain_per_s": 10.0, "yaw_gain_per_s": 10.0,
                  "max_yaw_rate_rad_s": 10.0}
        for key, hi in limits.items():
            check_positive(key, getattr(self, key))  # upper bounds: PX4's parameter maxima
            check_range(key, getattr(self, key), None, hi, "a multirotor's scale")
        check_range("home_lat_deg", self.home_lat_deg, -89.0, 89.0)
        check_range("home_lon_deg", self.home_lon_deg, -180.0, 180.0)


#: parameter name -> (LogicConfig field, MAV_PARAM_TYPE: 9 = REAL32, 6 = INT32)
PARAMS: dict[str, tuple[str, int]] = {
    "MIS_TAKEOFF_ALT": ("takeoff_alt_m", 9),
    "COM_OF_LOSS_T": ("of_loss_timeout_s", 9),
    "COM_OBL_RC_ACT": ("offboard_loss_action", 6),
    "NAV_RCL_ACT": ("rc_loss_action", 6),
    "COM_OBC_LOSS_T": ("obc_loss_s", 9),
    "SIM_OBL_LAND_T": ("hold_then_land_s", 9),
    "COM_DISARM_LAND": ("disarm_after_land_s", 9),
    "COM_DISARM_PRFLT": ("disarm_preflight_s", 9),
    "MPC_LAND_SPEED": ("land_speed_mps", 9),
    "MPC_LAND_CRWL": ("land_crawl_mps", 9),
    "MPC_LAND_ALT3": ("land_crawl_alt_m", 9),
    "MPC_TKO_SPEED": ("takeoff_speed_mps", 9),
    "MPC_TKO_RAMP_T": ("takeoff_ramp_s", 9),
    "MPC_Z_V_AUTO_UP": ("rtl_climb_mps", 9),
    "RTL_RETURN_ALT": ("rtl_return_alt_m", 9),
    "LNDMC_Z_VEL_MAX": ("land_z_vel_max_mps", 9),
}
#: COM_OBL_RC_ACT 3/4/5 and NAV_RCL_ACT 0-3 -> the mode PX4 enters (0-2 need manual control)
OBL_MODES = {3: "RTL", 4: "LAND", 5: "HOLD"}
RCL_MODES = {0: "HOLD", 1: "HOLD", 2: "RTL", 3: "LAND"}


def loss_mode(cfg: LogicConfig) -> str:
    """The mode an offboard loss leads to with no manual control (PX4's fallback)."""
    return OBL_MODES.get(cfg.offboard_loss_action) or RCL_MODES[cfg.rc_loss_action]


@dataclass(frozen=True, slots=True)
class VehicleEvent:
    """Something the vehicle did, in vehicle time (mode changes, failsafe, touchdown)."""

    t_s: float
    kind: str
    detail: str = ""


class FlightLogic:
    """Modes, arming, failsafe and the simulator's inner-loop setpoint, tick by tick."""

    def __init__(self, cfg: LogicConfig, sim: Any, *, seed: int, start: StartPose, pad: Any):
        self.cfg = cfg
        self.sim = sim
        self.seed, self.start, self.pad = seed, start, pad
        self.events: list[VehicleEvent] = []
        self.mode = self.user_mode = Mode.HOLD  # user_mode: the last mode asked for
        self.setpoint: Setpoint | None = None
        self.failsafe = False
        self.outcomes: list[LandingOutcome | None] = []
        self.episode = 0
        self.ground_ned_m = (start.north_m, start.east_m, 0.0)
        self.home_ned_m = (start.north_m, start.east_m, 0.0)
        self.ground_yaw_rad = start.yaw_rad
        self.takeoff_target_m = cfg.takeoff_alt_m
        self._t = self._t_fs = self._t_landed = self._t_armed = self._t_takeoff = 0.0
        self._t_touch: float | None = None  # touched down, not yet detected as landed
        self._t_land_cond: float | None = None
        self.sim_active = cfg.start_mode == "air"
        self.armed = self.flying = self.sim_active
        self.hold_ned_m: tuple[float, float, float] = (start.north_m, start.east_m,
                                                       -start.altitude_m)
        self._response = Px4VelocityResponse()
        if self.sim_active:
            self.sim.reset(seed=seed, start=start, pad=pad)

    @property
    def landed(self) -> bool:
        return not self.flying

    # -- per tick -----------------------------------------------------------------------
    def tick(self, t_s: float, dt_s: float) -> None:
        self._t = t_s
        if not self.flying:
            if self.sim_active:  # after a touchdown: sensors run on, a moving pad carries us
                self.sim.step(dt_s)
            self._auto_disarm(t_s)
            return
        est = self.sim.vehicle_state()
        self._supervise(t_s, est)
        if self._t_touch is not None:  # on the floor: the land detector decides
            self.sim.step(dt_s)
            self._detect_landing(t_s)
            return
        cmd = self._guidance(t_s, est)
        if self.cfg.velocity_response == "px4_sih" and self.mode is Mode.OFFBOARD:
            cmd = self._response(cmd, dt_s)
        self.sim.set_velocity_setpoint(cmd)
        self.sim.step(dt_s)
        if self.sim.done:
            self._touchdown(t_s)

    def _guidance(self, t_s: float, est: Any) -> VelocityCommand:
        c, pos, yaw = self.cfg, est.pos_ned_m, est.yaw_rad
        hn, he, hd = self.hold_ned_m
        if self.mode is Mode.OFFBOARD:
            return offboard(self.setpoint, pos, yaw, c)
        if self.mode is Mode.TAKEOFF:
            ramp = min(1.0, (t_s - self._t_takeoff) / c.takeoff_ramp_s) if c.takeoff_ramp_s else 1
            return goto((hn, he, -self.takeoff_target_m), pos, yaw, c,
                        vz_max_mps=max(0.05, c.takeoff_speed_mps * ramp))
        if self.mode is Mode.LAND:
            cmd = goto((hn, he, pos[2]), pos, yaw, c, vz_max_mps=0.0)
            return VelocityCommand(cmd.forward_mps, cmd.right_mps,
                                   land_speed(c, est.altitude_m), 0.0)
        if self.mode is Mode.RTL:
            # the simulator ends an episode above its ceiling: return 1 m below it
            ceiling = float(getattr(getattr(self.sim, "cfg", None), "ceiling_m", math.inf))
            alt = min(max(c.rtl_return_alt_m, -self.hold_ned_m[2]), ceiling - 1.0)
            return rtl(self.home_ned_m, pos, yaw, est.altitude_m, c, alt)
        return goto((hn, he, hd), pos, yaw, c, vz_max_mps=c.takeoff_speed_mps)

    def _supervise(self, t_s: float, est: Any) -> None:
        c = self.cfg
        if self.mode is Mode.OFFBOARD:
            age = math.inf if self.setpoint is None else t_s - self.setpoint.t_s
            if age > c.of_loss_timeout_s:
                nxt = Mode(loss_mode(c))
                self._set_mode(nxt, est.pos_ned_m, f"offboard lost: setpoint age {age:.2f} s")
                self.failsafe, self._t_fs = True, t_s
                self.event("failsafe", f"offboard_lost age={age:.3f}")
        elif self.mode is Mode.HOLD and self.failsafe and c.hold_then_land_s > 0:
            if t_s - self._t_fs >= c.hold_then_land_s:
                self._set_mode(Mode.LAND, est.pos_ned_m, "failsafe hold timed out")
        elif self.mode is Mode.TAKEOFF and -est.pos_ned_m[2] >= self.takeoff_target_m - 0.05:
            self.user_mode = Mode.HOLD  # PX4's navigator loiters after a take-off
            self._set_mode(Mode.HOLD, est.pos_ned_m, "takeoff altitude reached")

    def _touchdown(self, t_s: float) -> None:
        out = self.sim.outcome
        self.outcomes.append(out)
        self._t_touch, self._t_land_cond = t_s, None
        detail = "" if out is None else f"{out.reason} r={out.r_m:.3f} on_pad={out.on_pad}"
        self.event("touchdown", detail)
        self._detect_landing(t_s)

    def _detect_landing(self, t_s: float) -> None:
        """PX4's land detector on the floor: a commanded descent (LAND, RTL's descent, or an
        offboard setpoint down >= 1.1 x LNDMC_Z_VEL_MAX) held for ``land_detect_s``."""
        c, sp = self.cfg, self.setpoint
        wants_down = self.mode in (Mode.LAND, Mode.RTL) or (
            self.mode is Mode.OFFBOARD and sp is not None and sp.kind != "position_ned"
            and sp.xyz[2] >= 1.1 * c.land_z_vel_max_mps)
        if not wants_down:
            self._t_land_cond = None
            return
        if self._t_land_cond is None:
            self._t_land_cond = t_s
        if t_s - self._t_land_cond >= c.land_detect_s - 1e-9:
            self.flying, self._t_landed, self._t_touch = False, t_s, None
            self.event("landed", f"detected {t_s - self._t_land_cond:.2f} s after descent")

    def _auto_disarm(self, t_s: float) -> None:
        if not self.armed:
            return
        since = t_s - max(self._t_landed, self._t_armed)
        limit = (self.cfg.disarm_after_land_s if self._t_landed > self._t_armed
                 else self.cfg.disarm_preflight_s)
        if since >= limit:
            self._disarm("auto")

    def _disarm(self, why: str) -> None:
        """Disarm; a failsafe ends and PX4 returns to the mode last asked for."""
        self.armed = False
        self.event("disarmed", why)
        self.failsafe = False
        self._set_mode(self.user_mode, self.ground_ned_m, "disarmed: user-intended mode")

    # -- inputs -------------------------------------------------------------------------
    def event(self, kind: str, detail: str = "") -> None:
        self.events.append(VehicleEvent(self._t, kind, detail))

    def on_setpoint(self, msg: Any, t_s: float) -> str:
        z = msg.z + self.cfg.height_bias_m  # PX4's (biased) frame -> truth
        sp = decode_setpoint(t_s, msg.coordinate_frame, msg.type_mask, (msg.x, msg.y, z),
                             (msg.vx, msg.vy, msg.vz), msg.yaw, msg.yaw_rate)
        if isinstance(sp, str):
            return sp
        self.setpoint = sp
        return "ok"

    def _fresh_setpoint(self) -> bool:
        sp = self.setpoint
        return sp is not None and self._t - sp.t_s <= self.cfg.of_loss_timeout_s

    def on_command(self, cmd: int, p: tuple[float, ...], t_s: float) -> int:
        self._t = t_s
        if cmd == CMD_ARM_DISARM:
            return self._arm(p[0])
        if cmd == CMD_DO_SET_MODE:
            return self._do_set_mode(p)
        if cmd == CMD_NAV_TAKEOFF:
            return self._takeoff(p[6])
        if cmd == CMD_NAV_LAND:
            return self._command_mode(Mode.LAND, "land command")
        return UNSUPPORTED

    def _arm(self, p1: float) -> int:
        if p1 == 1.0:
            if self.mode is Mode.OFFBOARD and not self._fresh_setpoint():
                self.event("denied", "arm in OFFBOARD without setpoints")
                return TEMPORARILY_REJECTED  # PX4: "Resolve system health failures first"
            if not self.armed:
                self.armed, self._t_armed = True, self._t
                self.event("armed")
            return ACCEPTED
        if p1 == 0.0:
            if self.flying:
                return TEMPORARILY_REJECTED
            if self.armed:
                self._disarm("command")
            return ACCEPTED
        return DENIED

    def _do_set_mode(self, p: tuple[float, ...]) -> int:
        base, main, sub = p[0], p[1], p[2] if math.isfinite(p[2]) else 0.0
        if not (math.isfinite(base) and int(base) & 1 and math.isfinite(main)):
            return DENIED
        mode = _MODE_BY_MAIN_SUB.get((int(main), int(sub)))
        if mode is None:
            return DENIED
        if mode is Mode.TAKEOFF:
            return self._takeoff(math.nan)
        if mode is Mode.OFFBOARD and not self._fresh_setpoint():
            self.user_mode = mode  # PX4 accepts, but stays until the setpoints come
            self.event("offboard", "accepted without setpoints: mode unchanged")
            return ACCEPTED
        return self._command_mode(mode, "mode command")

    def _command_mode(self, mode: Mode, why: str) -> int:
        est = self.sim.vehicle_state() if self.flying else None
        pos = est.pos_ned_m if est is not None else self.ground_ned_m
        if mode is Mode.OFFBOARD and self.mode is not Mode.OFFBOARD and est is not None:
            self._response.reset(ned_to_heading(est.vel_ned_mps, est.yaw_rad)[:2])
        self.failsafe = False
        self.user_mode = mode
        self._set_mode(mode, pos, why)
        return ACCEPTED

    def _takeoff(self, p7_amsl_m: float) -> int:
        if math.isinf(p7_amsl_m):  # NaN means "the default altitude"; ±inf is no altitude
            self.event("denied", f"takeoff altitude {p7_amsl_m!r}")
            return DENIED
        if not self.armed:
            return ACCEPTED  # PX4 acknowledges a take-off while disarmed, and stays put
        alt = p7_amsl_m - self.cfg.home_alt_m if math.isfinite(p7_amsl_m) else self.takeoff_alt()
        if not 0.0 < alt <= MAX_TAKEOFF_ALT_M:  # 1e30 m AMSL is a unit error, not a target
            self.event("denied", f"takeoff altitude {alt:.3g} m outside (0, {MAX_TAKEOFF_ALT_M}]")
            return DENIED
        self.failsafe, self.user_mode, self._t_takeoff = False, Mode.TAKEOFF, self._t
        if self.flying:  # in the air: climb to the take-off altitude (or hold above it)
            pos = self.sim.vehicle_state().pos_ned_m
            self.takeoff_target_m = max(alt, -pos[2])
            self._set_mode(Mode.TAKEOFF, pos, "takeoff in the air")
            return ACCEPTED
        s = self.start
        start = StartPose(s.north_m, s.east_m, self.cfg.takeoff_reset_alt_m, s.yaw_rad)
        self.sim.reset(seed=self.seed + self.episode, start=start, pad=self.pad)
        self.episode += 1
        self.sim_active = self.flying = True
        self._t_touch = None
        self.takeoff_target_m = max(alt, self.cfg.takeoff_reset_alt_m)
        self._set_mode(Mode.TAKEOFF, (s.north_m, s.east_m, -self.takeoff_target_m), "takeoff")
        return ACCEPTED

    def _set_mode(self, mode: Mode, pos: tuple[float, float, float], why: str) -> None:
        self.hold_ned_m = (pos[0], pos[1], pos[2])
        if mode is not self.mode:
            self.event("mode", f"{self.mode.value}->{mode.value} ({why})")
        self.mode = mode

    # -- parameters ---------------------------------------------------------------------
    def takeoff_alt(self) -> float:
        return self.param("MIS_TAKEOFF_ALT")

    def param(self, name: str) -> float:
        return float(getattr(self.cfg, PARAMS[name][0]))

    def set_param(self, name: str, value: float) -> bool:
        """Set a runtime parameter; False if the value is not allowed (unchanged)."""
        fieldname, ptype = PARAMS[name]
        new: Any = int(value) if ptype == 6 and value == int(value) else value
        try:
            self.cfg = dataclasses.replace(self.cfg, **{fieldname: new})
        except ConfigError:  # out of range
            return False
        return True
