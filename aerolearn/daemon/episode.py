"""Episode bookkeeping of the daemon: what an episode is, what the tick counts, the record.

Pure data and pure functions, so the tick in :mod:`aerolearn.daemon.service` stays a thin shell.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any

from aerolearn.control import ControlInput
from aerolearn.core.types import (
    NAN2,
    NAN3,
    NAN4,
    CueState,
    EpisodeKind,
    GamepadState,
    HoldReason,
    LandingOutcome,
    Sample,
    Source,
    StartPose,
    TargetState,
    VehicleState,
    VelocityCommand,
)
from aerolearn.daemon.arbiter import Decision
from aerolearn.daemon.envelope import EnvelopeCounters, EnvelopeReport
from aerolearn.daemon.telemetry import Snapshot
from aerolearn.data.recorder import EpisodeMeta
from aerolearn.data.why import reasons_text
from aerolearn.learning.features import (
    FeatureSpec,
    frame_offset,
    pad_velocity_heading,
    state_vector,
)
from aerolearn.learning.uncertainty import Estimate
from aerolearn.links.mavlink_target import within_range

Vec3 = tuple[float, float, float]


@dataclass
class TickCounters:
    """What the tick path counted (shown in the summary, logged on shutdown)."""

    ticks: int = 0
    inference_misses: int = 0
    missed_ticks: int = 0
    envelope: EnvelopeCounters = field(default_factory=EnvelopeCounters)
    by_source: dict[Source, int] = field(default_factory=dict)
    hold_reasons: dict[HoldReason, int] = field(default_factory=dict)

    def count(self, sample: Sample) -> None:
        """Add one recorded tick's authority and hold reason."""
        src, why = Source(sample.source), HoldReason(sample.hold_reason)
        self.by_source[src] = self.by_source.get(src, 0) + 1
        if why != HoldReason.NONE:
            self.hold_reasons[why] = self.hold_reasons.get(why, 0) + 1

    def __str__(self) -> str:
        src = ", ".join(f"{s.name.lower()} {self.by_source.get(s, 0)}" for s in Source)
        return (f"{self.ticks} ticks ({src}); inference deadline misses "
                f"{self.inference_misses}, late ticks skipped {self.missed_ticks}, envelope "
                f"clamps {self.envelope.clamped}, non-finite commands {self.envelope.nan}; "
                f"hold reasons: {reasons_text(self.hold_reasons)}")


@dataclass(frozen=True, slots=True)
class TickWhy:
    """Why a tick went as it did: what :func:`make_sample` records beside the command."""

    hold_reason: HoldReason = HoldReason.NONE
    envelope_clamp_mask: int = 0
    deadline_missed: bool = False
    telemetry_age_s: float = math.nan
    pad_obs_age_s: float = math.nan
    gamepad_connected: bool = False
    gamepad_trigger: bool = False
    gamepad_age_s: float = math.nan
    authority: int = -1
    pad_vel_heading_est_mps: tuple[float, float] = NAN2


def tick_hold_reason(decision: Decision, report: EnvelopeReport) -> HoldReason:
    """The arbiter's reason on its holds; the envelope's when it replaced a non-finite
    command by a hold; else NONE."""
    if decision.source == Source.FAILSAFE:
        return decision.hold_reason
    return HoldReason.ENVELOPE_NONFINITE if report.nan else HoldReason.NONE


def tick_why(now_s: float, snap: Snapshot, pad: GamepadState | None, decision: Decision,
             report: EnvelopeReport, deadline_missed: bool) -> TickWhy:
    """Everything :class:`TickWhy` holds, from what the tick saw (pure)."""
    pad_age = now_s - pad.t_s if pad is not None else math.inf
    return TickWhy(
        hold_reason=tick_hold_reason(decision, report),
        envelope_clamp_mask=int(report.mask), deadline_missed=deadline_missed,
        telemetry_age_s=snap.vehicle_age_s, pad_obs_age_s=snap.target_age_s,
        gamepad_connected=pad is not None and pad.connected,
        gamepad_trigger=pad is not None and pad.connected and pad.trigger,
        gamepad_age_s=pad_age if math.isfinite(pad_age) else math.inf,
        authority=int(decision.authority),
        pad_vel_heading_est_mps=pad_velocity_of(snap),
    )


def pad_velocity_of(snap: Snapshot) -> tuple[float, float]:
    """The pad-velocity filter's estimate in the vehicle's heading frame (NaN without one)."""
    if snap.vehicle is None:
        return NAN2
    return pad_velocity_heading(snap.pad_vel_ned_est_mps, snap.vehicle.yaw_rad)


def in_command_frame(est: Estimate, spec: FeatureSpec, snap: Snapshot) -> Estimate:
    """The estimate as a command: a pad-frame policy's mean plus the pad's estimated
    velocity (``[features] command_frame = "pad"``; NaN without an estimate, which the
    envelope turns into a hold). The spread and uncertainty do not change."""
    if not spec.pad_frame:
        return est
    off = frame_offset(spec, pad_velocity_of(snap))
    mean = tuple(m + o for m, o in zip(est.mean, off, strict=True))
    return replace(est, mean=(mean[0], mean[1], mean[2], mean[3]))


@dataclass
class TargetRangeCheck:
    """The daemon's own bound on a pad sample, whatever link it came through: finite but
    farther than ``max_range_m`` (e.g. 1e30 m) is no measurement. Each rejected sample is
    counted once (the link hands the same newest sample to every tick)."""

    max_range_m: float
    rejected: int = 0
    _last_t_s: float = math.nan

    def __call__(self, t: TargetState | None) -> TargetState | None:
        if t is None or not all(math.isfinite(c) for c in t.pad_rel_heading_m):
            return t  # None, or NaN: the intake counts those as invalid
        if within_range(t.pad_rel_heading_m, self.max_range_m):
            return t
        if t.t_s != self._last_t_s:
            self._last_t_s = t.t_s
            self.rejected += 1
        return None


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode the session wants flown."""

    kind: EpisodeKind
    start: StartPose
    seed: int
    phase: str
    pad: Any = None  # sitl PadConfig for SITL links, ignored elsewhere
    pilot_mode: str = "off"  # demonstrate | supervise | off (simulated pilot only)
    controller: str = "policy"  # policy | pid | lqr | mrac | human


@dataclass
class EpisodeStats:
    """Per-episode figures gathered on the tick path (cheap running sums only)."""

    spec: EpisodeSpec
    index: int
    ticks: int = 0
    human_ticks: int = 0
    uncertainty_sum: float = 0.0
    uncertainty_n: int = 0
    interventions: int = 0
    intervention_s: float = 0.0
    buzzer_ticks: int = 0
    policy_version: int = -1
    outcome: LandingOutcome | None = None
    source_ticks: dict[Source, int] = field(default_factory=dict)
    hold_reasons: dict[HoldReason, int] = field(default_factory=dict)
    deadline_missed_ticks: int = 0
    clamped_ticks: int = 0
    _human_prev: bool = False

    @property
    def mean_uncertainty(self) -> float:
        """Mean MC-dropout uncertainty over the ticks the policy flew."""
        return self.uncertainty_sum / self.uncertainty_n if self.uncertainty_n else math.nan

    def account(self, source: Source, est: Estimate | None, dt_s: float, buzzer: bool,
                why: TickWhy | None = None) -> None:
        """Add one tick: human segments inside autonomous episodes are interventions."""
        self.ticks += 1
        self.source_ticks[Source(source)] = self.source_ticks.get(Source(source), 0) + 1
        if why is not None:
            if why.hold_reason != HoldReason.NONE:
                r = HoldReason(why.hold_reason)
                self.hold_reasons[r] = self.hold_reasons.get(r, 0) + 1
            self.deadline_missed_ticks += why.deadline_missed
            self.clamped_ticks += why.envelope_clamp_mask != 0
        human = source == Source.HUMAN
        demo = self.spec.kind == EpisodeKind.DEMONSTRATION
        if human:
            self.human_ticks += 1
            if not demo:
                self.intervention_s += dt_s
                self.interventions += not self._human_prev
        self._human_prev = human
        if est is not None and not human:
            self.uncertainty_sum += est.uncertainty
            self.uncertainty_n += 1
        self.buzzer_ticks += buzzer


def make_sample(
    now_s: float, ep: EpisodeStats, state: tuple[float, ...], cmd: VelocityCommand,
    decision: Decision, est: Estimate | None, cue: CueState, version: int,
    truth: tuple[Vec3, Vec3] | None, why: TickWhy | None = None,
) -> Sample:
    """The record of one tick (docs/design.md §3); NaN where a value does not exist."""
    veh_m, pad_m = truth if truth is not None else (NAN3, NAN3)
    w = why if why is not None else TickWhy()
    return Sample(
        t_s=now_s, episode_index=ep.index, frame_index=ep.ticks, kind=ep.spec.kind,
        source=decision.source, state=state, action=cmd.as_tuple(),
        human_action=decision.human_action.as_tuple() if decision.human_action else NAN4,
        policy_mean=est.mean if est is not None else NAN4,
        policy_std=est.std if est is not None else NAN4,
        uncertainty=est.uncertainty if est is not None else math.nan,
        cue_leds=cue.leds, cue_buzzer=cue.buzzer, policy_version=version,
        truth_vehicle_pos_ned_m=veh_m, truth_pad_pos_ned_m=pad_m,
        hold_reason=w.hold_reason, envelope_clamp_mask=w.envelope_clamp_mask,
        deadline_missed=w.deadline_missed, telemetry_age_s=w.telemetry_age_s,
        pad_obs_age_s=w.pad_obs_age_s, gamepad_connected=w.gamepad_connected,
        gamepad_trigger=w.gamepad_trigger, gamepad_age_s=w.gamepad_age_s,
        authority=w.authority, pad_vel_heading_est_mps=w.pad_vel_heading_est_mps,
    )


def estimate_outcome(
    snap: Snapshot | None, t0_s: float, pad_size_m: float, base_square_m: float
) -> LandingOutcome | None:
    """The landing outcome as the daemon saw it: the last pad measurement, rotated from the
    heading frame to NED (vehicle minus pad centre). None without a pad measurement."""
    if snap is None or snap.vehicle is None or snap.target is None:
        return None
    v = snap.vehicle
    x_m, y_m = vehicle_from_pad_ned_m(v, snap.target)
    vn, ve, vd = v.vel_ned_mps
    half, base = pad_size_m / 2, base_square_m / 2
    return LandingOutcome(
        landed=v.landed, on_pad=v.landed and abs(x_m) <= half and abs(y_m) <= half,
        x_m=x_m, y_m=y_m, r_m=math.hypot(x_m, y_m),
        touchdown_speed_mps=math.sqrt(vn * vn + ve * ve + vd * vd),
        duration_s=v.t_s - t0_s, reason="touchdown (daemon estimate)" if v.landed else "ended",
        in_base_square=v.landed and abs(x_m) <= base and abs(y_m) <= base,
    )


def vehicle_from_pad_ned_m(v: VehicleState, t: TargetState) -> tuple[float, float]:
    """Where the vehicle is from the pad centre (north, east; m): the pad measurement
    rotated from the heading frame to NED and negated."""
    px, py, _ = t.pad_rel_heading_m
    c, s = math.cos(v.yaw_rad), math.sin(v.yaw_rad)
    return -(c * px - s * py), -(s * px + c * py)


def unflown_outcome(reason: str, duration_s: float) -> LandingOutcome:
    """The outcome of an episode with nothing to measure (never flown, no telemetry)."""
    nan = math.nan
    return LandingOutcome(landed=False, on_pad=False, x_m=nan, y_m=nan, r_m=nan,
                          touchdown_speed_mps=nan, duration_s=duration_s, reason=reason)


def with_end_reason(outcome: LandingOutcome, notes: list[str]) -> LandingOutcome:
    """``outcome`` with why the daemon ended the episode in front of its own reason
    (e.g. ``"timeout: ...; touchdown"``); unchanged when the daemon did not end it."""
    if not notes:
        return outcome
    own = [outcome.reason] if outcome.reason and outcome.reason not in notes else []
    return replace(outcome, reason="; ".join([*notes, *own]))


def state_of(snap: Snapshot, spec: FeatureSpec) -> tuple[float, ...] | None:
    """The policy input of this tick, or None without fresh-enough vehicle and pad data."""
    if snap.vehicle is None or snap.target is None or not snap.target.valid:
        return None
    v = snap.vehicle
    return state_vector(snap.target.pad_rel_heading_m, v.yaw_rad, snap.altitude_est_m, spec,
                        v.vel_ned_mps, snap.pad_vel_ned_est_mps)


def control_input(snap: Snapshot) -> ControlInput:
    """What a classical baseline sees: the link's states, with the filtered altitude."""
    assert snap.vehicle is not None
    return replace(ControlInput.from_states(snap.vehicle, snap.target),
                   altitude_m=snap.altitude_est_m)


def episode_meta(spec: EpisodeSpec, version: int,
                 wall_start_unix_s: float | None = None) -> EpisodeMeta:
    """What the dataset records about an episode when it begins (its wall-clock start:
    now, unless given)."""
    pad = spec.pad
    if pad is None:
        pad_summary = "unknown"
    elif getattr(pad, "motion", "static") == "static":
        pad_summary = "static"
    else:
        pad_summary = f"{pad.motion} {pad.speed_mps:.2f} m/s"
    note = f"phase={spec.phase} controller={spec.controller} seed={spec.seed}"
    wall = time.time() if wall_start_unix_s is None else wall_start_unix_s
    return EpisodeMeta(start_pose=spec.start, pad_summary=pad_summary, policy_version=version,
                       note=note, wall_start_unix_s=wall)
