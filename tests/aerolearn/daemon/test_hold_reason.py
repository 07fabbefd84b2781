"""Why a tick holds: every hold the arbiter (or the envelope) chooses names its reason, and
the intake says which data is stale. Pure functions, no daemon."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import pytest

from aerolearn.core.types import (
    Authority,
    EnvelopeClamp,
    EpisodeKind,
    GamepadState,
    HoldReason,
    Source,
    TargetState,
    VehicleState,
    VelocityCommand,
)
from aerolearn.daemon.arbiter import (
    ArbiterConfig,
    ArbiterInputs,
    ArbiterState,
    Decision,
    arbitrate,
)
from aerolearn.daemon.envelope import EnvelopeConfig, apply_envelope
from aerolearn.daemon.episode import tick_hold_reason, tick_why
from aerolearn.daemon.telemetry import Intake, TelemetryConfig

CFG = ArbiterConfig()
CMD = VelocityCommand(0.2, 0.1, 0.1, 0.0)
T = 10.0
LIVE = GamepadState(t_s=T)  # connected, trigger released, fresh
HELD = GamepadState(t_s=T, trigger=True)


def one(pad: GamepadState | None, *, kind: EpisodeKind = EpisodeKind.AUTONOMOUS,
        cmd: VelocityCommand | None = CMD, state: ArbiterState | None = None,
        cfg: ArbiterConfig = CFG, **kw: Any) -> tuple[ArbiterState, Decision]:
    inputs = ArbiterInputs(now_s=T, kind=kind, pad=pad, auto_cmd=cmd, **kw)
    return arbitrate(state or ArbiterState(), inputs, cfg)


def reason(pad: GamepadState | None, **kw: Any) -> HoldReason:
    _, d = one(pad, **kw)
    assert d.source == Source.FAILSAFE
    return d.hold_reason


def test_flying_ticks_have_no_hold_reason() -> None:
    for pad, kind in ((LIVE, EpisodeKind.AUTONOMOUS), (HELD, EpisodeKind.AUTONOMOUS),
                      (LIVE, EpisodeKind.DEMONSTRATION), (LIVE, EpisodeKind.BASELINE)):
        _, d = one(pad, kind=kind)
        assert d.source != Source.FAILSAFE and d.hold_reason == HoldReason.NONE


@pytest.mark.parametrize(("pad", "why"), [
    (None, HoldReason.GAMEPAD_LOST),
    (GamepadState(t_s=T, connected=False), HoldReason.GAMEPAD_LOST),
    (GamepadState(t_s=T - 1.0), HoldReason.GAMEPAD_LOST),  # reading older than pad_stale_s
    (GamepadState(t_s=math.nan), HoldReason.GAMEPAD_LOST),
])
def test_gamepad_lost(pad: GamepadState | None, why: HoldReason) -> None:
    assert reason(pad) == why


def test_lockout_then_pad_back_without_trigger_awaits_the_trigger() -> None:
    state, d = one(None)
    assert d.authority == Authority.LOCKOUT
    _, d = one(LIVE, state=state)  # back, trigger released: still held
    assert d.source == Source.FAILSAFE and d.hold_reason == HoldReason.AWAIT_TRIGGER
    # a gamepad lost wins over stale telemetry (the arbiter decides authority first)
    assert reason(None, telemetry_stale=True, stale_reason=HoldReason.STALE_PAD) == \
        HoldReason.GAMEPAD_LOST


def test_demonstration_with_trigger_released_under_required_trigger() -> None:
    cfg = replace(CFG, demo_requires_trigger=True)
    assert reason(LIVE, kind=EpisodeKind.DEMONSTRATION, cfg=cfg) == \
        HoldReason.DEMO_TRIGGER_RELEASED


@pytest.mark.parametrize("why", [HoldReason.STALE_TELEMETRY, HoldReason.STALE_PAD])
def test_stale_data_names_which(why: HoldReason) -> None:
    assert reason(LIVE, telemetry_stale=True, stale_reason=why) == why
    assert reason(LIVE, telemetry_stale=True, telemetry_land=True, stale_reason=why) == why


def test_deadline_miss_after_the_reuse_and_no_command_without_a_miss() -> None:
    state, d = one(LIVE)  # a command: remembered
    state, d = one(LIVE, cmd=None, state=state, deadline_missed=True)
    assert d.source == Source.POLICY and d.hold_reason == HoldReason.NONE
    _, d = one(LIVE, cmd=None, state=state, deadline_missed=True)  # reuse spent
    assert d.source == Source.FAILSAFE and d.hold_reason == HoldReason.DEADLINE_MISS
    assert reason(LIVE, cmd=None) == HoldReason.NO_COMMAND  # e.g. no policy trained yet


def test_every_hold_has_a_reason_over_many_inputs() -> None:
    """Sweep the inputs the arbiter looks at: a FAILSAFE tick never has reason NONE, a
    flying tick always has."""
    pads = [None, LIVE, HELD, GamepadState(t_s=T, connected=False), GamepadState(t_s=0.0)]
    n = 0
    for kind in EpisodeKind:
        for pad in pads:
            for cmd in (CMD, None):
                for stale in (False, True):
                    for missed in (False, True):
                        for cfg in (CFG, replace(CFG, demo_requires_trigger=True,
                                                 require_supervisor=False)):
                            _, d = one(pad, kind=kind, cmd=cmd, cfg=cfg, telemetry_stale=stale,
                                       stale_reason=HoldReason.STALE_PAD,
                                       deadline_missed=missed)
                            hold = d.source == Source.FAILSAFE
                            assert hold == (d.hold_reason != HoldReason.NONE)
                            n += hold
    assert n > 50


def test_envelope_names_the_clamped_limits_and_a_nonfinite_command() -> None:
    cfg = EnvelopeConfig()
    veh = VehicleState(t_s=0.0, pos_ned_m=(0.0, 0.0, -3.0), vel_ned_mps=(0.0, 0.0, 0.0),
                       yaw_rad=0.0, altitude_m=3.0)
    _, rep = apply_envelope(VelocityCommand(5.0, 0.0, 0.0, 3.0), veh, cfg)
    assert rep.mask == EnvelopeClamp.HORIZONTAL_SPEED | EnvelopeClamp.YAW_RATE
    _, rep = apply_envelope(VelocityCommand(0.0, 0.0, 3.0, 0.0), veh, cfg)
    assert rep.mask == EnvelopeClamp.DESCENT
    _, rep = apply_envelope(CMD, veh, cfg)
    assert rep.mask == EnvelopeClamp.NONE
    out, rep = apply_envelope(VelocityCommand(math.nan, 0.0, 0.0, 0.0), veh, cfg)
    assert rep.mask == EnvelopeClamp.NON_FINITE
    _, d = one(LIVE, cmd=VelocityCommand(math.nan, 0.0, 0.0, 0.0))
    assert d.source == Source.POLICY
    assert tick_hold_reason(d, rep) == HoldReason.ENVELOPE_NONFINITE


def test_intake_says_which_data_is_stale() -> None:
    intake = Intake(TelemetryConfig(stale_s=0.3, land_s=1.0))
    assert intake.snapshot(0.0).stale_reason == HoldReason.STALE_TELEMETRY  # nothing yet
    veh = VehicleState(t_s=0.0, pos_ned_m=(0.0, 0.0, -2.0), vel_ned_mps=(0.0, 0.0, 0.0),
                       yaw_rad=0.0, altitude_m=2.0)
    intake.update_vehicle(veh)
    snap = intake.snapshot(0.1)
    assert snap.stale and snap.stale_reason == HoldReason.STALE_PAD  # no pad estimate yet
    intake.update_target(TargetState(t_s=0.05, pad_rel_heading_m=(1.0, 0.0, 2.0)))
    snap = intake.snapshot(0.2)
    assert not snap.stale and snap.stale_reason == HoldReason.NONE
    intake.update_vehicle(replace(veh, t_s=0.5))
    snap = intake.snapshot(0.6)  # vehicle fresh (0.1 s), pad estimate 0.55 s old
    assert snap.stale_reason == HoldReason.STALE_PAD
    snap = intake.snapshot(1.0)  # both old: the vehicle's telemetry is named
    assert snap.stale_reason == HoldReason.STALE_TELEMETRY


def test_tick_why_records_ages_gamepad_and_authority() -> None:
    intake = Intake()
    intake.update_vehicle(VehicleState(t_s=9.98, pos_ned_m=(0.0, 0.0, -2.0),
                                       vel_ned_mps=(0.0, 0.0, 0.0), yaw_rad=0.0,
                                       altitude_m=2.0))
    snap = intake.snapshot(T)
    _, d = one(HELD, telemetry_stale=snap.stale, stale_reason=snap.stale_reason)
    _, rep = apply_envelope(d.command, snap.vehicle, EnvelopeConfig())
    w = tick_why(T, snap, replace(HELD, t_s=T - 0.04), d, rep, False)
    assert w.telemetry_age_s == pytest.approx(0.02) and w.pad_obs_age_s == math.inf
    assert w.gamepad_connected and w.gamepad_trigger and w.gamepad_age_s == pytest.approx(0.04)
    assert w.authority == Authority.HUMAN and w.hold_reason == HoldReason.NONE
    w = tick_why(T, snap, None, d, rep, True)
    assert not w.gamepad_connected and w.gamepad_age_s == math.inf and w.deadline_missed
