"""PX4 behaviour for the SITL MAVLink vehicle: modes, commands, setpoints, failsafe.

No networking here: :class:`FlightLogic` turns commands and setpoints (already decoded)
into mode changes, and each tick into a body-velocity setpoint for the simulator's
offboard-style inner loop; :func:`guidance` is pure (setpoint decoding and the state
snapshot are in :mod:`sitl.endpoints.px4_inputs`). See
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


#: (main, sub) of PX4's custom mode; custom_mode = main << 16 | sub << 24
PX4_MAIN_SUB: dict[Mode, tuple[int, int]] = {
    Mode.POSCTL: (3, 0),
    Mode.HOLD: (4, 3),
    Mode.TAKEOFF: (4, 2),
    Mode.LAND: (4, 6),
    Mode.OFFBOARD: (6, 0),
}
_MODE_BY_MAIN_SUB = {v: k for k, v in PX4_MAIN_SUB.items()}


def px4_custom_mode(mode: Mode) -> int:
    main, sub = PX4_MAIN_SUB[mode]
    return (main << 16) | (sub << 24)


@dataclass(frozen=True)
class LogicConfig:
    """PX4 behaviour; the defaults of the runtime parameters named in the comments."""

    start_mode: Literal["air", "ground"] = "air"
    takeoff_alt_m: float = 1.5  # MIS_TAKEOFF_ALT
    takeoff_reset_alt_m: float = 0.3  # simulator restart height for a take-off
    of_loss_timeout_s: float = 1.0  # COM_OF_LOSS_T
    setpoint_stale_s: float = 0.5  # PX4's 2 Hz rule: older setpoints are not flown
    offboard_loss_action: Literal["hold", "land"] = "hold"  # COM_OBL_RC_ACT 5 / 4
    hold_then_land_s: float = 5.0  # SIM_OBL_LAND_T; 0 = stay in the failsafe hold
    disarm_after_land_s: float = 2.0  # COM_DISARM_LAND
    disarm_preflight_s: float = 10.0  # COM_DISARM_PRFLT
    land_speed_mps: float = 0.5  # MPC_LAND_SPEED
    takeoff_speed_mps: float = 1.0  # MPC_TKO_SPEED
    max_speed_mps: float = 2.0  # horizontal limit of position control
    position_gain_per_s: float = 1.2
    yaw_gain_per_s: float = 1.5
    max_yaw_rate_rad_s: float = 1.0
    home_lat_deg: float = 47.397742  # PX4 SITL's default home
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0

    def __post_init__(self) -> None:
        check_choice("start_mode", self.start_mode, ("air", "ground"))
        check_choice("offboard_loss_action", self.offboard_loss_action, ("hold", "land"))
        check_range("takeoff_alt_m", self.takeoff_alt_m, 0.5, 50.0)
        check_range("takeoff_reset_alt_m", self.takeoff_reset_alt_m, 0.05, self.takeoff_alt_m)
        check_range("of_loss_timeout_s", self.of_loss_timeout_s, 0.1, 60.0)
        check_range("setpoint_stale_s", self.setpoint_stale_s, 0.05, self.of_loss_timeout_s)
        check_range("hold_then_land_s", self.hold_then_land_s, 0.0, 600.0)
        for key, hi in (("disarm_after_land_s", 600.0), ("disarm_preflight_s", 600.0),
                        ("land_speed_mps", 5.0), ("takeoff_speed_mps", 5.0),
                        ("max_speed_mps", 20.0), ("position_gain_per_s", 10.0),
                        ("yaw_gain_per_s", 10.0), ("max_yaw_rate_rad_s", 10.0)):
            check_positive(key, getattr(self, key))  # upper bounds: PX4's parameter maxima
            check_range(key, getattr(self, key), None, hi, "a multirotor's scale")
        check_range("home_lat_deg", self.home_lat_deg, -89.0, 89.0)
        check_range("home_lon_deg", self.home_lon_deg, -180.0, 180.0)


#: parameter name -> (LogicConfig field, MAV_PARAM_TYPE: 9 = REAL32, 6 = INT32)
PARAMS: dict[str, tuple[str, int]] = {
    "MIS_TAKEOFF_ALT": ("takeoff_alt_m", 9),
    "COM_OF_LOSS_T": ("of_loss_timeout_s", 9),
    "COM_OBL_RC_ACT": ("offboard_loss_action", 6),
    "SIM_OBL_LAND_T": ("hold_then_land_s", 9),
    "COM_DISARM_LAND": ("disarm_after_land_s", 9),
    "COM_DISARM_PRFLT": ("disarm_preflight_s", 9),
    "MPC_LAND_SPEED": ("land_speed_mps", 9),
    "MPC_TKO_SPEED": ("takeoff_speed_mps", 9),
}


@dataclass(frozen=True, slots=True)
class VehicleEvent:
    """Something the vehicle did, in vehicle time (mode changes, failsafe, touchdown)."""

    t_s: float
    kind: str
    detail: str = ""


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def goto(
    target_ned: tuple[float, float, float], pos: tuple[float, float, float], yaw_rad: float,
    cfg: LogicConfig, *, vz_max_mps: float, yaw_target: float | None = None,
) -> VelocityCommand:
    """P position control to ``target_ned``, speed-limited, as a heading-frame velocity."""
    k = cfg.position_gain_per_s
    vn, ve = k * (target_ned[0] - pos[0]), k * (target_ned[1] - pos[1])
    vd = max(-vz_max_mps, min(vz_max_mps, k * (target_ned[2] - pos[2])))
    h = math.hypot(vn, ve)
    if h > cfg.max_speed_mps:
        vn, ve = vn * cfg.max_speed_mps / h, ve * cfg.max_speed_mps / h
    fwd, right, down = ned_to_heading((vn, ve, vd), yaw_rad)
    rate = 0.0
    if yaw_target is not None:
        lim = cfg.max_yaw_rate_rad_s
        rate = max(-lim, min(lim, cfg.yaw_gain_per_s * _wrap(yaw_target - yaw_rad)))
    return VelocityCommand(fwd, right, down, rate)


def guidance(
    mode: Mode, pos: tuple[float, float, float], yaw_rad: float, hold_ned: tuple[float, ...],
    sp: Setpoint | None, sp_fresh: bool, cfg: LogicConfig, takeoff_alt_m: float,
) -> VelocityCommand:
    """The body-velocity setpoint the autopilot's inner loop tracks in ``mode``."""
    if mode is Mode.OFFBOARD:
        if sp is None or not sp_fresh:
            return VelocityCommand()  # brake: stale offboard setpoints are not flown
        if sp.kind == "position_ned":
            return goto(sp.xyz, pos, yaw_rad, cfg, vz_max_mps=cfg.takeoff_speed_mps,
                        yaw_target=sp.yaw_rad)
        f, r, d = sp.xyz if sp.kind == "velocity_body" else ned_to_heading(sp.xyz, yaw_rad)
        rate = sp.yaw_rate_rad_s
        if rate is None:
            rate = goto(pos, pos, yaw_rad, cfg, vz_max_mps=0.0, yaw_target=sp.yaw_rad
                        ).yaw_rate_rad_s
        return VelocityCommand(f, r, d, rate)
    hn, he, hd = hold_ned[0], hold_ned[1], hold_ned[2]
    if mode is Mode.TAKEOFF:
        return goto((hn, he, -takeoff_alt_m), pos, yaw_rad, cfg, vz_max_mps=cfg.takeoff_speed_mps)
    if mode is Mode.LAND:
        cmd = goto((hn, he, pos[2]), pos, yaw_rad, cfg, vz_max_mps=0.0)
        return VelocityCommand(cmd.forward_mps, cmd.right_mps, cfg.land_speed_mps, 0.0)
    return goto((hn, he, hd), pos, yaw_rad, cfg, vz_max_mps=cfg.takeoff_speed_mps)


class FlightLogic:
    """Modes, arming, failsafe and the simulator's inner-loop setpoint, tick by tick."""

    def __init__(self, cfg: LogicConfig, sim: Any, *, seed: int, start: StartPose, pad: Any):
        self.cfg = cfg
        self.sim = sim
        self.seed, self.start, self.pad = seed, start, pad
        self.events: list[VehicleEvent] = []
        self.mode = Mode.HOLD
        self.setpoint: Setpoint | None = None
        self.failsafe = False
        self.outcomes: list[LandingOutcome | None] = []
        self.episode = 0
        self.ground_ned_m = (start.north_m, start.east_m, 0.0)
        self.ground_yaw_rad = start.yaw_rad
        self.takeoff_target_m = cfg.takeoff_alt_m
        self._t = self._t_fs = self._t_landed = self._t_armed = 0.0
        self.sim_active = cfg.start_mode == "air"
        self.armed = self.flying = self.sim_active
        self.hold_ned_m: tuple[float, float, float] = (start.north_m, start.east_m,
                                                       -start.altitude_m)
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
        fresh = self.setpoint is not None and t_s - self.setpoint.t_s <= self.cfg.setpoint_stale_s
        cmd = guidance(self.mode, est.pos_ned_m, est.yaw_rad, self.hold_ned_m, self.setpoint,
                       fresh, self.cfg, self.takeoff_target_m)
        self.sim.set_velocity_setpoint(cmd)
        self.sim.step(dt_s)
        if self.sim.done:
            self._touchdown(t_s)

    def _supervise(self, t_s: float, est: Any) -> None:
        c = self.cfg
        if self.mode is Mode.OFFBOARD:
            age = math.inf if self.setpoint is None else t_s - self.setpoint.t_s
            if age > c.of_loss_timeout_s:
                nxt = Mode.LAND if c.offboard_loss_action == "land" else Mode.HOLD
                self._set_mode(nxt, est.pos_ned_m, f"offboard lost: setpoint age {age:.2f} s")
                self.failsafe, self._t_fs = True, t_s
                self.event("failsafe", f"offboard_lost age={age:.3f}")
        elif self.mode is Mode.HOLD and self.failsafe and c.hold_then_land_s > 0:
            if t_s - self._t_fs >= c.hold_then_land_s:
                self._set_mode(Mode.LAND, est.pos_ned_m, "failsafe hold timed out")
        elif self.mode is Mode.TAKEOFF and -est.pos_ned_m[2] >= self.takeoff_target_m - 0.05:
            self._set_mode(Mode.HOLD, est.pos_ned_m, "takeoff altitude reached")

    def _touchdown(self, t_s: float) -> None:
        out = self.sim.outcome
        self.outcomes.append(out)
        self.flying, self._t_landed = False, t_s
        detail = "" if out is None else f"{out.reason} r={out.r_m:.3f} on_pad={out.on_pad}"
        self.event("touchdown", detail)

    def _auto_disarm(self, t_s: float) -> None:
        if not self.armed:
            return
        since = t_s - max(self._t_landed, self._t_armed)
        limit = (self.cfg.disarm_after_land_s if self._t_landed > self._t_armed
                 else self.cfg.disarm_preflight_s)
        if since >= limit:
            self.armed = False
            self.event("disarmed", "auto")

    # -- inputs -------------------------------------------------------------------------
    def event(self, kind: str, detail: str = "") -> None:
        self.events.append(VehicleEvent(self._t, kind, detail))

    def on_setpoint(self, msg: Any, t_s: float) -> str:
        sp = decode_setpoint(t_s, msg.coordinate_frame, msg.type_mask, (msg.x, msg.y, msg.z),
                             (msg.vx, msg.vy, msg.vz), msg.yaw, msg.yaw_rate)
        if isinstance(sp, str):
            return sp
        self.setpoint = sp
        return "ok"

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
            if not self.armed:
                self.armed, self._t_armed = True, self._t
                self.event("armed")
            return ACCEPTED
        if p1 == 0.0:
            if self.flying:
                return DENIED
            if self.armed:
                self.armed = False
                self.event("disarmed", "command")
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
        if mode is Mode.OFFBOARD:
            sp = self.setpoint
            if sp is None or self._t - sp.t_s > self.cfg.setpoint_stale_s:
                return DENIED  # PX4 needs the setpoint stream before offboard
        return self._command_mode(mode, "mode command")

    def _command_mode(self, mode: Mode, why: str) -> int:
        pos = self.sim.vehicle_state().pos_ned_m if self.flying else self.ground_ned_m
        self.failsafe = False
        self._set_mode(mode, pos, why)
        return ACCEPTED

    def _takeoff(self, p7_amsl_m: float) -> int:
        if not self.armed or self.flying:
            return DENIED
        alt = p7_amsl_m - self.cfg.home_alt_m if math.isfinite(p7_amsl_m) else self.takeoff_alt()
        if not 0.0 < alt <= MAX_TAKEOFF_ALT_M:  # 1e30 m AMSL is a unit error, not a target
            self.event("denied", f"takeoff altitude {alt:.3g} m outside (0, {MAX_TAKEOFF_ALT_M}]")
            return DENIED
        s = self.start
        start = StartPose(s.north_m, s.east_m, self.cfg.takeoff_reset_alt_m, s.yaw_rad)
        self.sim.reset(seed=self.seed + self.episode, start=start, pad=self.pad)
        self.episode += 1
        self.sim_active = self.flying = True
        self.takeoff_target_m = max(alt, self.cfg.takeoff_reset_alt_m)
        self.failsafe = False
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
        fieldname, _ = PARAMS[name]
        value = getattr(self.cfg, fieldname)
        if name == "COM_OBL_RC_ACT":
            return 4.0 if value == "land" else 5.0
        return float(value)

    def set_param(self, name: str, value: float) -> bool:
        """Set a runtime parameter; False if the value is not allowed (unchanged)."""
        fieldname, _ = PARAMS[name]
        new: Any = value
        if name == "COM_OBL_RC_ACT":
            if value not in (4.0, 5.0):
                return False
            new = "land" if value == 4.0 else "hold"
        try:
            self.cfg = dataclasses.replace(self.cfg, **{fieldname: new})
        except ConfigError:  # out of range
            return False
        return True
