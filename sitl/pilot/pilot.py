"""Simulated expert pilot: produces the same signals as a gamepad (docs/design.md §4).

The pilot watches the *ground truth* the way a person watches the vehicle: late
(``perception_delay_s``) and with slowly wandering errors (Ornstein–Uhlenbeck noise on the
perceived relative position, height, yaw and velocities, re-drawn at every reset so each
flight has its own bias). It thinks in velocities and, like a person, can only move sticks:
the command goes through :func:`aerolearn.gamepads.mapping.command_to_sticks`, then a
first-order hand lag and stick noise.

Landing strategy (pure functions below): *approach* at a cruise height, heading held,
until within ``align_radius_m`` of the pad; *descend* with a rate that slows near the pad;
below ``final_height_m`` hover and *correct* if off-centre, then put it down. The pad's
perceived velocity is fed forward and the relative position is led by ``lead_s``, so a
moving pad is tracked without lag.

As a supervisor (``mode="supervise"``) it holds the trigger only while intervening; when
to take over and when to release is decided in :mod:`sitl.pilot.supervisor`.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from aerolearn.core.config import check_choice
from aerolearn.core.types import CueState, GamepadState, VelocityCommand
from aerolearn.gamepads.mapping import StickShape, command_to_sticks
from sitl.pilot.config import Mode, Phase, PilotConfig, PilotView
from sitl.pilot.supervisor import INF, SupervisorState, supervise, takeover_reason
from sitl.state import TruthState

__all__ = [  # public API, with the supervisor names re-exported from sitl.pilot.supervisor
    "INF", "Mode", "Phase", "PilotConfig", "PilotView", "SimulatedPilot", "SupervisorState",
    "horizontal_command", "landing_command", "next_phase", "perceive", "supervise",
    "takeover_reason", "to_heading", "vertical_command", "wrap_pi", "yaw_command",
]

def wrap_pi(a: float) -> float:
    """Angle wrapped to [-π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def to_heading(north: float, east: float, yaw_rad: float) -> tuple[float, float]:
    """World (north, east) vector → heading frame (forward, right)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return c * north + s * east, -s * north + c * east


def perceive(truth: TruthState, noise: Sequence[float]) -> PilotView:
    """Truth + the pilot's current errors (8: rel N/E, height, yaw, veh vel N/E, pad vel N/E)."""
    rel_n = truth.pad_pos_ned_m[0] - truth.pos_ned_m[0] + noise[0]
    rel_e = truth.pad_pos_ned_m[1] - truth.pos_ned_m[1] + noise[1]
    yaw = wrap_pi(truth.yaw_rad + noise[3])
    vn, ve = truth.vel_ned_mps[0] + noise[4], truth.vel_ned_mps[1] + noise[5]
    pn, pe = truth.pad_vel_ned_mps[0] + noise[6], truth.pad_vel_ned_mps[1] + noise[7]
    fwd, right = to_heading(rel_n, rel_e, yaw)
    rvf, rvr = to_heading(pn - vn, pe - ve, yaw)
    pvf, pvr = to_heading(pn, pe, yaw)
    return PilotView(truth.t_s, fwd, right, truth.pad_rel_heading_m[2] + noise[2],
                     truth.altitude_m + noise[2], yaw, rvf, rvr, pvf, pvr)


def next_phase(phase: Phase, view: PilotView, cfg: PilotConfig) -> Phase:
    """Landing phase with hysteresis: approach → descend ⇄ correct; far off → approach."""
    d, h = view.distance_m, view.height_m
    if phase != "approach" and d > cfg.abort_radius_m and h > cfg.commit_height_m:
        return "approach"
    if phase == "approach":
        return "descend" if d < cfg.align_radius_m else "approach"
    if phase == "descend" and h < cfg.final_height_m and d > cfg.final_radius_m \
            and h > cfg.commit_height_m:
        return "correct"
    if phase == "correct" and (d < cfg.final_resume_radius_m or h <= cfg.commit_height_m):
        return "descend"
    return phase


def horizontal_command(view: PilotView, speed_limit_mps: float,
                       cfg: PilotConfig) -> tuple[float, float]:
    """Pad velocity fed forward + gain × led relative position, closing speed limited."""
    aim_f = view.rel_fwd_m + view.rel_vel_fwd_mps * cfg.lead_s
    aim_r = view.rel_right_m + view.rel_vel_right_mps * cfg.lead_s
    vf, vr = cfg.position_gain_1_s * aim_f, cfg.position_gain_1_s * aim_r
    mag = math.hypot(vf, vr)
    if mag > speed_limit_mps:
        vf, vr = vf * speed_limit_mps / mag, vr * speed_limit_mps / mag
    ff = cfg.pad_velocity_feedforward
    return vf + ff * view.pad_vel_fwd_mps, vr + ff * view.pad_vel_right_mps


def vertical_command(phase: Phase, view: PilotView, cfg: PilotConfig) -> float:
    """Down velocity: cruise height while approaching, slowing descent, hover to correct."""
    h = view.height_m
    if phase == "approach":
        dv = cfg.height_gain_1_s * (h - cfg.approach_height_m)
        return max(-cfg.climb_mps, min(cfg.approach_descend_mps, dv))
    if phase == "correct":
        return 0.0
    return max(cfg.final_descend_mps, min(cfg.descend_mps, cfg.height_gain_1_s * h))


def yaw_command(yaw_rad: float, ref_rad: float, cfg: PilotConfig) -> float:
    """Hold the heading: small, rate-limited corrections outside a deadband."""
    err = wrap_pi(yaw_rad - ref_rad)
    if abs(err) <= cfg.yaw_deadband_rad:
        return 0.0
    rate = -cfg.yaw_gain_1_s * err
    return max(-cfg.max_yaw_rate_rad_s, min(cfg.max_yaw_rate_rad_s, rate))


def landing_command(view: PilotView, phase: Phase, yaw_ref_rad: float,
                    cfg: PilotConfig) -> tuple[VelocityCommand, Phase]:
    """One decision of the landing strategy: the velocity the pilot wants, and the phase."""
    phase = next_phase(phase, view, cfg)
    limit = cfg.approach_speed_mps if phase == "approach" else cfg.descend_speed_mps
    fwd, right = horizontal_command(view, limit, cfg)
    cmd = VelocityCommand(fwd, right, vertical_command(phase, view, cfg),
                          yaw_command(view.yaw_rad, yaw_ref_rad, cfg))
    return cmd, phase


# ---- the pilot (thin stateful shell) ------------------------------------------------------

class SimulatedPilot:
    """A seeded model of an expert operator holding a gamepad; see the module docstring."""

    def __init__(self, cfg: PilotConfig | None = None, shape: StickShape | None = None,
                 seed: int = 0) -> None:
        self.cfg = cfg or PilotConfig()
        self.shape = shape or StickShape()
        c = self.cfg
        self._noise_std = [c.position_noise_m] * 2 + [c.height_noise_m, c.yaw_noise_rad] \
            + [c.velocity_noise_mps] * 4
        self._noise_tau = [c.position_noise_tau_s] * 4 + [c.velocity_noise_tau_s] * 4
        self._bias = [*c.position_bias_ne_m, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        self._ou_dt, self._ou_a, self._ou_k = -1.0, [0.0] * 8, [0.0] * 8
        self.reset(seed, "demonstrate")

    def reset(self, seed: int, mode: Mode = "demonstrate") -> None:
        """Start a new flight: fresh errors (seeded), hands centred, supervisor idle."""
        check_choice("mode", mode, ("demonstrate", "supervise"))
        self.mode: Mode = mode
        self._rng = np.random.default_rng(seed)
        self._buf: list[float] = []
        self._noise = [z * sd for z, sd in zip(self._normals(8), self._noise_std, strict=True)]
        self._seen: deque[TruthState] = deque()
        self._sticks = [0.0, 0.0, 0.0, 0.0]
        self._phase: Phase = "approach"
        self._yaw_ref: float | None = None
        self._sup = SupervisorState()
        self._last_t: float | None = None
        self._integ = (0.0, 0.0)  # drift trim, heading frame (m/s)
        self._durations: list[float] = []
        self.takeover_reasons: list[str] = []

    @property
    def intervening(self) -> bool:
        return self._sup.intervening

    @property
    def interventions(self) -> int:
        return len(self.takeover_reasons)

    @property
    def intervention_durations_s(self) -> tuple[float, ...]:
        """Durations of the finished interventions, plus the running one so far."""
        if self._sup.intervening and self._last_t is not None:
            return (*self._durations, self._last_t - self._sup.started_s)
        return tuple(self._durations)

    @property
    def phase(self) -> Phase:
        return self._phase

    def update(self, truth: TruthState, cue: CueState | None = None) -> GamepadState:
        """One control tick: watch, decide, move the sticks."""
        dt = 0.0 if self._last_t is None else max(0.0, truth.t_s - self._last_t)
        self._last_t = truth.t_s
        view = self._perceive(truth, dt)
        if self._yaw_ref is None:
            self._yaw_ref = view.yaw_rad
        if self.mode == "supervise":
            self._supervise(truth.t_s, cue or CueState(), view)
        human = self.mode == "demonstrate" or self._sup.intervening
        target = (0.0, 0.0, 0.0, 0.0)
        if human:
            cmd, self._phase = landing_command(view, self._phase, self._yaw_ref, self.cfg)
            target = command_to_sticks(self._trim(cmd, view, dt), self.shape)
        else:
            self._integ = (0.0, 0.0)
        f, r, u, y = self._move_sticks(target, dt, human)
        return GamepadState(t_s=truth.t_s, forward=f, right=r, up=u, yaw=y, trigger=human)

    def _trim(self, cmd: VelocityCommand, view: PilotView, dt: float) -> VelocityCommand:
        """Add the drift trim (``position_integral_1_s2``; off at 0) near the pad only.

        Outside ``integral_radius_m`` the trim is held but not applied: a trim wound up
        against a drifting flight stack (PX4 SIH) once cancelled the whole approach command
        after the vehicle had drifted out, and the pilot hovered 2–4 m off the pad for the
        episode's 120 s (issue 9)."""
        c = self.cfg
        if c.position_integral_1_s2 <= 0.0:
            return cmd
        if view.distance_m >= c.integral_radius_m:
            return cmd
        lim, k = c.integral_limit_mps, c.position_integral_1_s2 * dt
        self._integ = (max(-lim, min(lim, self._integ[0] + k * view.rel_fwd_m)),
                       max(-lim, min(lim, self._integ[1] + k * view.rel_right_m)))
        return replace(cmd, forward_mps=cmd.forward_mps + self._integ[0],
                       right_mps=cmd.right_mps + self._integ[1])

    def _perceive(self, truth: TruthState, dt: float) -> PilotView:
        self._seen.append(truth)
        horizon = truth.t_s - self.cfg.perception_delay_s
        while len(self._seen) > 1 and self._seen[1].t_s <= horizon:
            self._seen.popleft()
        if dt > 0.0:
            if dt != self._ou_dt:  # exact OU discretisation, cached for the tick length
                self._ou_dt = dt
                self._ou_a = [math.exp(-dt / tau) for tau in self._noise_tau]
                self._ou_k = [sd * math.sqrt(1.0 - a * a)
                              for a, sd in zip(self._ou_a, self._noise_std, strict=True)]
            z = self._normals(8)
            self._noise = [a * x + k * zi for a, x, k, zi
                           in zip(self._ou_a, self._noise, self._ou_k, z, strict=True)]
        return perceive(self._seen[0], [x + b for x, b in zip(self._noise, self._bias,
                                                             strict=True)])

    def _normals(self, n: int) -> list[float]:
        """Next ``n`` standard normals, drawn in blocks (numpy per call is slow per tick)."""
        if len(self._buf) < n:
            self._buf = self._rng.standard_normal(1024).tolist()
        out, self._buf = self._buf[-n:], self._buf[:-n]
        return out

    def _supervise(self, t_s: float, cue: CueState, view: PilotView) -> None:
        before = self._sup
        self._sup = supervise(before, t_s, cue, view, self.cfg)
        if self._sup.intervening and not before.intervening:
            self.takeover_reasons.append(self._sup.reason)
            self._yaw_ref = view.yaw_rad  # hold the heading the vehicle has now
            self._phase = "approach"
        elif before.intervening and not self._sup.intervening:
            self._durations.append(t_s - before.started_s)

    def _move_sticks(self, target: tuple[float, float, float, float], dt: float,
                     active: bool) -> tuple[float, float, float, float]:
        """First-order hand lag towards ``target``, plus tremor while the hand is active."""
        k = 1.0 - math.exp(-dt / self.cfg.stick_lag_s) if dt > 0.0 else 0.0
        self._sticks = [s + k * (g - s) for s, g in zip(self._sticks, target, strict=True)]
        sd = self.cfg.stick_noise if active else 0.0
        z = self._normals(4)
        f, r, u, y = (max(-1.0, min(1.0, s + sd * zi))
                      for s, zi in zip(self._sticks, z, strict=True))
        return f, r, u, y
