"""State, command and record types shared by the daemon, the links and the SITL.

Frames: NED world (x north, y east, z down); body FRD. The policy sees the pad in the
*heading frame*: the vehicle's yaw-only frame, x forward, y right, level with the ground.
Every quantity carries its unit in its name.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass


class Source(enum.IntEnum):
    """Who produced the executed action of a tick."""

    HUMAN = 0
    POLICY = 1
    BASELINE = 2
    FAILSAFE = 3


class HoldReason(enum.IntEnum):
    """Why a tick's executed command is a hold the daemon chose (NONE: it is not).

    One value per place that holds (:func:`aerolearn.daemon.arbiter.arbitrate` and the
    envelope's non-finite guard); recorded per tick so a HOLD can always be explained.
    """

    NONE = 0
    STALE_TELEMETRY = 1  # vehicle telemetry older than [telemetry] stale_s, or never received
    STALE_PAD = 2  # the pad estimate is (the vehicle telemetry is fresh)
    DEADLINE_MISS = 3  # inference missed its deadline and the one reuse is spent
    GAMEPAD_LOST = 4  # gamepad disconnected or its reading older than pad_stale_s
    AWAIT_TRIGGER = 5  # gamepad back after a loss: held until the trigger is pulled
    DEMO_TRIGGER_RELEASED = 6  # demonstration with demo_requires_trigger, trigger released
    NO_COMMAND = 7  # no policy/baseline command without a deadline miss (no policy yet)
    ENVELOPE_NONFINITE = 8  # the envelope replaced a NaN/inf command by a hold
    UNRECORDED = 9  # read from a dataset written before reasons were recorded (a hold)

    @property
    def label(self) -> str:
        return self.name.lower()


class EnvelopeClamp(enum.IntFlag):
    """Which limits of the safety envelope changed a command (a bitmask per tick)."""

    NONE = 0
    HORIZONTAL_SPEED = 1
    GEOFENCE = 2
    CLIMB = 4
    DESCENT = 8
    YAW_RATE = 16
    NON_FINITE = 32


class Authority(enum.IntEnum):
    """Who is allowed to fly (the arbiter's state; see :mod:`aerolearn.daemon.arbiter`)."""

    HUMAN = 0
    AUTO = 1
    LOCKOUT = 2


class EpisodeKind(enum.IntEnum):
    """What an episode is for; decides how its human samples are tagged."""

    DEMONSTRATION = 0  # human flies the whole landing
    AUTONOMOUS = 1  # policy flies, human may intervene
    BASELINE = 2  # a classical controller flies


@dataclass(frozen=True, slots=True)
class VelocityCommand:
    """Body velocity / yaw-rate setpoint, as MAVSDK's VelocityBodyYawspeed (but in rad/s)."""

    forward_mps: float = 0.0
    right_mps: float = 0.0
    down_mps: float = 0.0
    yaw_rate_rad_s: float = 0.0

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.forward_mps, self.right_mps, self.down_mps, self.yaw_rate_rad_s)

    @staticmethod
    def from_seq(values: tuple[float, ...] | list[float]) -> VelocityCommand:
        f, r, d, y = (float(v) for v in values)
        return VelocityCommand(f, r, d, y)

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in self.as_tuple())


HOLD = VelocityCommand()


@dataclass(frozen=True, slots=True)
class VehicleState:
    """What the daemon knows about the vehicle at ``t_s`` (link clock)."""

    t_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_mps: tuple[float, float, float]
    yaw_rad: float
    altitude_m: float  # above the surface below (sensor / estimate), positive up
    armed: bool = True
    landed: bool = False
    accel_up_mps2: float = 0.0  # specific force along world-up minus g (for the altitude filter)


@dataclass(frozen=True, slots=True)
class TargetState:
    """Pad relative to the vehicle in the heading frame (x forward, y right, z down)."""

    t_s: float
    pad_rel_heading_m: tuple[float, float, float]
    valid: bool = True


@dataclass(frozen=True, slots=True)
class GamepadState:
    """Operator input, already through the mapping: sticks in [-1, 1]."""

    t_s: float
    forward: float = 0.0
    right: float = 0.0
    up: float = 0.0
    yaw: float = 0.0
    trigger: bool = False  # held = human authority
    connected: bool = True
    buttons: frozenset[str] = frozenset()  # operator buttons held (field mode), by name


@dataclass(frozen=True, slots=True)
class CueState:
    """What the operator is shown: lit LED count (0..n_leds) and buzzer."""

    leds: int = 0
    buzzer: bool = False
    n_leds: int = 3
    uncertainty: float = 0.0
    alert: bool = False  # failsafe / stale / gamepad-lost: cue loudly


@dataclass(frozen=True, slots=True)
class LandingOutcome:
    """How an episode ended. Positions are of the vehicle relative to the pad centre, pad frame."""

    landed: bool
    on_pad: bool
    x_m: float
    y_m: float
    r_m: float
    touchdown_speed_mps: float
    duration_s: float
    reason: str = ""  # "touchdown", "timeout", "crash", "geofence", ...
    in_base_square: bool = False  # within the quad-base-sized square (default 0.5 m)


@dataclass(frozen=True, slots=True)
class StartPose:
    """Where an episode starts: world position of the vehicle and its heading."""

    north_m: float
    east_m: float
    altitude_m: float  # above the floor, positive up
    yaw_rad: float = 0.0


NAN4: tuple[float, float, float, float] = (math.nan, math.nan, math.nan, math.nan)
NAN3: tuple[float, float, float] = (math.nan, math.nan, math.nan)
NAN2: tuple[float, float] = (math.nan, math.nan)


@dataclass(frozen=True, slots=True)
class Sample:
    """One control tick as recorded in the replay buffer and the journal (docs/design.md §3).

    Absent values are NaN (no human input on a policy tick, no policy output on a human
    tick, no ground truth outside the SITL). ``state`` is the policy input vector.
    """

    t_s: float
    episode_index: int
    frame_index: int
    kind: EpisodeKind
    source: Source
    state: tuple[float, ...]
    action: tuple[float, float, float, float]  # executed, after the envelope
    human_action: tuple[float, float, float, float] = NAN4
    policy_mean: tuple[float, float, float, float] = NAN4
    policy_std: tuple[float, float, float, float] = NAN4
    uncertainty: float = math.nan
    cue_leds: int = 0
    cue_buzzer: bool = False
    policy_version: int = -1
    truth_vehicle_pos_ned_m: tuple[float, float, float] = NAN3
    truth_pad_pos_ned_m: tuple[float, float, float] = NAN3
    # Why (dataset format 2; defaults = "not recorded" for older data):
    hold_reason: HoldReason = HoldReason.NONE
    envelope_clamp_mask: int = 0  # EnvelopeClamp bits
    deadline_missed: bool = False  # inference missed its deadline this tick
    # Ages at the tick's scheduled time (slightly negative when a late tick sees a sample
    # stamped after it was due):
    telemetry_age_s: float = math.nan  # age of the newest vehicle telemetry (inf: none yet)
    pad_obs_age_s: float = math.nan  # age of the newest pad estimate (inf: none yet)
    gamepad_connected: bool = False
    gamepad_trigger: bool = False
    gamepad_age_s: float = math.nan  # age of the gamepad reading (inf: no reading)
    authority: int = -1  # Authority value; -1 not recorded
    # The pad's estimated world velocity in the heading frame (forward, right): the
    # pad-velocity filter's estimate at this tick, what a ``command_frame = "pad"`` policy
    # adds to its output (format 3; NaN before a fix, or not recorded).
    pad_vel_heading_est_mps: tuple[float, float] = NAN2

    @property
    def is_human(self) -> bool:
        return self.source == Source.HUMAN
