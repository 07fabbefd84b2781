"""Simulated pilot, start generator and lockstep episodes against the real Simulator."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from aerolearn.core.errors import ConfigError
from aerolearn.core.types import CueState, LandingOutcome, VelocityCommand
from aerolearn.gamepads.mapping import StickShape, command_to_sticks
from sitl.pilot.pilot import (
    PilotConfig,
    PilotView,
    SimulatedPilot,
    horizontal_command,
    next_phase,
    perceive,
    to_heading,
    vertical_command,
    wrap_pi,
    yaw_command,
)
from sitl.pilot.supervisor import SupervisorState, supervise
from sitl.runner import fly_episode
from sitl.sim import PadConfig, SimConfig, Simulator
from sitl.state import TruthState
from sitl.world.starts import paper_starts, ring_starts

SHAPE = StickShape()
QUIET = PilotConfig(position_noise_m=0.0, height_noise_m=0.0, yaw_noise_rad=0.0,
                    velocity_noise_mps=0.0, stick_noise=0.0)


def view(fwd: float = 0.0, right: float = 0.0, height: float = 1.0, *, t: float = 0.0,
         rel_vel: tuple[float, float] = (0.0, 0.0), pad_vel: tuple[float, float] = (0.0, 0.0),
         yaw: float = 0.0) -> PilotView:
    return PilotView(t, fwd, right, height, height, yaw, *rel_vel, *pad_vel)


def truth(t: float, veh_ne: tuple[float, float] = (0.0, 0.0), alt: float = 1.5,
          yaw: float = 0.0, pad_ne: tuple[float, float] = (0.0, 0.0)) -> TruthState:
    d_n, d_e = pad_ne[0] - veh_ne[0], pad_ne[1] - veh_ne[1]
    c, s = math.cos(yaw), math.sin(yaw)
    rel = (c * d_n + s * d_e, -s * d_n + c * d_e, alt - 0.1)
    return TruthState(t, (veh_ne[0], veh_ne[1], -alt), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0),
                      (0.0, 0.0, 0.0), yaw, alt, (pad_ne[0], pad_ne[1], -0.1), (0.0, 0.0, 0.0),
                      rel, (0.0, 0.0, 0.0, 0.0), False)


# ---- starts ------------------------------------------------------------------------------

def test_ring_starts_are_seeded_and_inside_the_ring() -> None:
    a = ring_starts(7, 50, pad_ne_m=(1.0, -2.0))
    assert a == ring_starts(7, 50, pad_ne_m=(1.0, -2.0))
    assert a != ring_starts(8, 50, pad_ne_m=(1.0, -2.0))
    for s in a:
        assert 1.5 <= math.hypot(s.north_m - 1.0, s.east_m + 2.0) <= 3.0
        assert 1.0 <= s.altitude_m <= 2.5
        assert -math.pi <= s.yaw_rad < math.pi


def test_ring_starts_reject_a_bad_ring() -> None:
    with pytest.raises(ConfigError, match="r_max_m"):
        ring_starts(0, 3, r_min_m=2.0, r_max_m=1.0)


def test_paper_starts_are_distinct_and_spread_around_the_pad() -> None:
    sets = paper_starts(seed=3)
    assert (len(sets.demos), len(sets.rollouts), len(sets.interventions)) == (10, 6, 4)
    everything = sets.all()
    assert len({(s.north_m, s.east_m) for s in everything}) == 20
    assert paper_starts(seed=3) == sets and paper_starts(seed=4) != sets
    for group in (sets.demos, sets.rollouts, sets.interventions):
        bearings = sorted(math.atan2(s.east_m, s.north_m) for s in group)
        gaps = np.diff([*bearings, bearings[0] + 2 * math.pi])
        assert gaps.max() < math.pi  # no half of the ring left empty


# ---- pure strategy -----------------------------------------------------------------------

def test_angles_and_frames() -> None:
    assert wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_pi(-math.pi) == pytest.approx(-math.pi)
    fwd, right = to_heading(0.0, 1.0, math.pi / 2)  # facing east, pad to the east
    assert fwd == pytest.approx(1.0) and right == pytest.approx(0.0)


def test_perceive_applies_its_errors_in_the_world_frame() -> None:
    noise = [0.1, 0.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0]
    v = perceive(truth(0.0, veh_ne=(-2.0, 0.0), alt=1.1), noise)
    assert v.rel_fwd_m == pytest.approx(2.1)
    assert v.height_m == pytest.approx(1.05)


def test_phases_align_descend_correct_and_abort() -> None:
    c = PilotConfig()
    assert next_phase("approach", view(1.0), c) == "approach"
    assert next_phase("approach", view(0.1), c) == "descend"
    assert next_phase("descend", view(0.3, height=1.0), c) == "descend"  # hysteresis
    assert next_phase("descend", view(0.8, height=1.0), c) == "approach"
    assert next_phase("descend", view(0.15, height=0.3), c) == "correct"
    assert next_phase("correct", view(0.03, height=0.3), c) == "descend"
    assert next_phase("correct", view(0.15, height=0.15), c) == "descend"  # committed


def test_vertical_command_slows_near_the_pad_and_holds_to_correct() -> None:
    c = PilotConfig()
    assert vertical_command("descend", view(height=2.0), c) == pytest.approx(c.descend_mps)
    assert vertical_command("descend", view(height=0.05), c) == pytest.approx(c.final_descend_mps)
    assert vertical_command("correct", view(height=0.3), c) == 0.0
    assert vertical_command("approach", view(height=0.5), c) < 0.0  # climbs back


def test_horizontal_command_limits_closing_speed_and_feeds_pad_velocity_forward() -> None:
    c = PilotConfig()
    fwd, right = horizontal_command(view(5.0, 0.0), 0.6, c)
    assert fwd == pytest.approx(0.6) and right == pytest.approx(0.0)
    fwd, right = horizontal_command(view(0.0, 0.0, pad_vel=(0.0, 0.25)), 0.6, c)
    assert right == pytest.approx(0.25)


def test_yaw_is_held_with_small_limited_corrections() -> None:
    c = PilotConfig()
    assert yaw_command(0.03, 0.0, c) == 0.0
    assert yaw_command(2.0, 0.0, c) == pytest.approx(-c.max_yaw_rate_rad_s)
    assert yaw_command(-3.1, 3.1, c) < 0.0  # shortest way round


def test_config_errors_name_the_key() -> None:
    with pytest.raises(ConfigError, match="stick_lag_s"):
        PilotConfig(stick_lag_s=0.0)
    with pytest.raises(ConfigError, match="abort_radius_m"):
        PilotConfig(align_radius_m=0.5, abort_radius_m=0.3)
    with pytest.raises(ConfigError, match="mode"):
        SimulatedPilot().reset(0, "teleport")  # type: ignore[arg-type]


# ---- pure supervision --------------------------------------------------------------------

def run_supervisor(cues: list[CueState], views: list[PilotView], dt: float = 0.02,
                   cfg: PilotConfig = QUIET) -> list[SupervisorState]:
    st, out = SupervisorState(), []
    for i, (cue, v) in enumerate(zip(cues, views, strict=True)):
        st = supervise(st, i * dt, cue, v, cfg)
        out.append(st)
    return out


def test_supervisor_takes_over_after_reaction_delay_on_buzzer_and_releases() -> None:
    n = 500
    cues = [CueState(buzzer=50 <= i < 60) for i in range(n)]
    states = run_supervisor(cues, [view(0.05) for _ in range(n)])
    first = next(i for i, s in enumerate(states) if s.intervening)
    assert first * 0.02 == pytest.approx(1.0 + QUIET.reaction_delay_s, abs=0.03)
    assert states[first].reason == "buzzer"
    last = max(i for i, s in enumerate(states) if s.intervening)
    assert last < n - 1 and states[-1].released_s > states[first].started_s


def test_supervisor_needs_leds_lit_for_their_hold_time() -> None:
    short = [CueState(leds=3 if i < 25 else 0) for i in range(200)]  # 0.5 s < 1 s hold
    assert not any(s.intervening for s in run_supervisor(short, [view(0.5)] * 200))
    long = [CueState(leds=3) for _ in range(200)]
    states = run_supervisor(long, [view(0.5)] * 200)
    first = next(i for i, s in enumerate(states) if s.intervening)
    assert states[first].reason == "leds"
    assert first * 0.02 >= QUIET.takeover_leds_hold_s + QUIET.reaction_delay_s - 0.03


def test_supervisor_catches_a_vehicle_heading_off() -> None:
    views = [view(1.0 + 0.01 * i, rel_vel=(0.5, 0.0)) for i in range(200)]  # opening
    states = run_supervisor([CueState()] * 200, views)
    assert any(s.intervening for s in states)
    assert next(s for s in states if s.intervening).reason == "heads_off"
    low = run_supervisor([CueState()] * 100, [view(0.6, height=0.2)] * 100)
    assert next(s for s in low if s.intervening).reason == "too_low"


# ---- the pilot shell ---------------------------------------------------------------------

def test_perception_delay_holds_back_the_reaction() -> None:
    pilot = SimulatedPilot(QUIET, SHAPE, seed=0)
    pilot.reset(0, "demonstrate")
    sticks = []
    for i in range(100):
        t = i * 0.02
        east = 2.0 if t >= 1.0 else 0.0  # the pad jumps to the right at t = 1 s
        sticks.append(pilot.update(truth(t, veh_ne=(0.0, 0.0), pad_ne=(0.05, east))).right)
    jump = 50
    delay_ticks = round(QUIET.perception_delay_s / 0.02)
    assert max(abs(s) for s in sticks[jump: jump + delay_ticks]) < 0.05
    assert sticks[-1] > 0.3


def test_pilot_is_seeded_and_always_holds_the_trigger_when_demonstrating() -> None:
    def fly(seed: int) -> list[tuple[float, ...]]:
        p = SimulatedPilot(PilotConfig(), SHAPE, seed=0)
        p.reset(seed, "demonstrate")
        out: list[tuple[float, ...]] = []
        for i in range(60):
            g = p.update(truth(i * 0.02, veh_ne=(-2.0, 1.0)))
            assert g.trigger and all(-1.0 <= v <= 1.0 for v in (g.forward, g.right, g.up, g.yaw))
            out.append((g.forward, g.right, g.up, g.yaw))
        return out

    assert fly(5) == fly(5)
    assert fly(5) != fly(6)


def test_drift_trim_builds_up_near_the_pad_and_is_off_by_default() -> None:
    """A vehicle held 0.3 m behind the pad (a flight stack drifting against the command):
    without trim the forward stick settles at the proportional value; with trim it keeps
    growing, up to the trim limit, and the trim clears when the hand lets go."""
    def forward_sticks(cfg: PilotConfig) -> list[float]:
        p = SimulatedPilot(cfg, SHAPE, seed=0)
        p.reset(0, "demonstrate")
        return [p.update(truth(i * 0.02, veh_ne=(-0.3, 0.0), alt=0.4)).forward
                for i in range(500)]

    plain = forward_sticks(QUIET)
    trim = dataclasses.replace(QUIET, position_integral_1_s2=0.3, integral_limit_mps=0.2)
    trimmed = forward_sticks(trim)
    assert abs(plain[-1] - plain[250]) < 0.01 and plain[-1] > 0.1
    assert trimmed[250] > plain[250] + 0.05 and trimmed[-1] > trimmed[250]
    full = command_to_sticks(VelocityCommand(0.8 * 0.3 + 0.2, 0.0, 0.0, 0.0), SHAPE)[0]
    assert trimmed[-1] <= full + 0.01  # the trim stops at its limit
    far = SimulatedPilot(trim, SHAPE, seed=0)
    far.reset(0, "demonstrate")
    for i in range(300):  # 1.5 m out, outside integral_radius_m: no trim
        far.update(truth(i * 0.02, veh_ne=(-1.5, 0.0), alt=1.0))
    assert far._integ == (0.0, 0.0)


def test_a_wound_up_trim_does_not_cancel_the_approach_once_off_the_pad() -> None:
    """The PX4 SIH stall: the trim saturated against the flight stack's drift near the pad,
    then the vehicle drifted 2.3 m out; the held trim (−0.57 m/s) cancelled the approach
    command (0.6 m/s) and the pilot hovered there. Outside integral_radius_m the trim is
    not applied: the pilot flies back at its approach speed, and the trim is kept."""
    cfg = dataclasses.replace(QUIET, position_integral_1_s2=0.5, integral_limit_mps=0.6)
    p = SimulatedPilot(cfg, SHAPE, seed=0)  # configs/px4-sih.toml's trim
    p.reset(0, "demonstrate")
    for i in range(400):  # 0.5 m in front of the pad, held there: the trim winds up
        p.update(truth(i * 0.02, veh_ne=(0.5, 0.0), alt=1.0))
    lim = cfg.integral_limit_mps
    assert p._integ[0] == pytest.approx(-lim)
    sticks = [p.update(truth(8.0 + i * 0.02, veh_ne=(-2.3, 0.0), alt=1.0)).forward
              for i in range(100)]  # now 2.3 m behind it
    full = command_to_sticks(VelocityCommand(cfg.approach_speed_mps, 0.0, 0.0, 0.0), SHAPE)
    assert sticks[-1] == pytest.approx(full[0], abs=0.02)
    assert p._integ[0] == pytest.approx(-lim)  # held for when it is back over the pad


# ---- against the real Simulator ----------------------------------------------------------

def land_from_ring(pad: PadConfig, n: int = 20) -> list[LandingOutcome | None]:
    sim = Simulator(SimConfig())
    pilot = SimulatedPilot(PilotConfig(), SHAPE, seed=0)
    return [fly_episode(sim, pilot, SHAPE, s, seed=100 + i, pad=pad).outcome
            for i, s in enumerate(ring_starts(2024, n))]


def on_pad(outcomes: list[LandingOutcome | None]) -> list[LandingOutcome]:
    return [o for o in outcomes if o is not None and o.landed and o.on_pad
            and o.reason == "touchdown"]


def test_demonstrator_lands_on_the_static_pad() -> None:
    outcomes = land_from_ring(PadConfig())
    good = on_pad(outcomes)
    assert len(good) >= 19, outcomes
    assert np.mean([o.r_m for o in good]) <= 0.15


def test_demonstrator_lands_on_the_moving_pad() -> None:
    outcomes = land_from_ring(PadConfig(motion="line", speed_mps=0.25))
    assert len(on_pad(outcomes)) >= 18, outcomes


def test_supervisor_takes_over_on_the_buzzer_then_releases() -> None:
    cfg = PilotConfig()
    sim = Simulator(SimConfig())
    pilot = SimulatedPilot(cfg, SHAPE, seed=0)
    start = ring_starts(11, 1)[0]
    res = fly_episode(sim, pilot, SHAPE, start, seed=1, mode="supervise",
                      cue=lambda t: CueState(buzzer=t >= 3.0))
    assert res.interventions >= 1
    first = int(np.argmax(res.human))
    assert not res.human[:first].any()
    assert res.t_s[first] == pytest.approx(3.0 + cfg.reaction_delay_s, abs=0.05)
    released = first + int(np.argmin(res.human[first:]))
    assert released > first and not res.human[released]  # handed back later
    assert res.intervention_durations_s[0] >= cfg.min_intervention_s


def test_supervisor_takes_over_when_the_autopilot_flies_away() -> None:
    sim = Simulator(SimConfig())
    pilot = SimulatedPilot(PilotConfig(), SHAPE, seed=0)
    start = dataclasses.replace(ring_starts(12, 1)[0], yaw_rad=0.0)
    away_north = -1.0 if start.north_m < 0 else 1.0

    def away(_: TruthState) -> VelocityCommand:  # yaw 0: forward = north
        return VelocityCommand(forward_mps=0.6 * away_north)

    res = fly_episode(sim, pilot, SHAPE, start, seed=2, mode="supervise", autonomy=away)
    assert res.interventions >= 1
    assert pilot.takeover_reasons[0] == "heads_off"
    first = int(np.argmax(res.human))
    assert first > 0 and not res.human[:first].any()
    rel = res.vehicle_pos_ned_m[:, :2] - res.pad_pos_ned_m[:, :2]
    dist = np.hypot(rel[:, 0], rel[:, 1])
    assert dist[first] < dist[0] + 1.5  # caught well before it was far away
    assert dist[first:].min() < 0.3  # and brought back over the pad


def test_supervisor_leaves_a_good_autopilot_alone() -> None:
    def track(t: TruthState) -> VelocityCommand:  # P on the true relative position
        fwd, right, _ = t.pad_rel_heading_m
        down = 0.3 if math.hypot(fwd, right) < 0.2 else 0.0
        return VelocityCommand(float(np.clip(0.8 * fwd, -0.5, 0.5)),
                               float(np.clip(0.8 * right, -0.5, 0.5)), down, 0.0)

    sim = Simulator(SimConfig())
    pilot = SimulatedPilot(PilotConfig(), SHAPE, seed=0)
    for i, start in enumerate(ring_starts(6, 3)):
        res = fly_episode(sim, pilot, SHAPE, start, seed=i, mode="supervise", autonomy=track)
        assert res.interventions == 0 and not res.human.any()
        assert res.outcome is not None and res.outcome.on_pad


def test_a_viewpoint_bias_shifts_where_the_pilot_lands() -> None:
    sim = Simulator(SimConfig())
    pilot = SimulatedPilot(PilotConfig(position_bias_ne_m=(0.12, 0.0)), SHAPE, seed=0)
    xs = [fly_episode(sim, pilot, SHAPE, s, seed=i).outcome.x_m  # type: ignore[union-attr]
          for i, s in enumerate(ring_starts(9, 4))]
    assert 0.06 < float(np.mean(xs)) < 0.18
