"""Arbiter: authority transitions, re-arm after a lost gamepad, staleness, missed deadlines."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from aerolearn.core.errors import ConfigError
from aerolearn.core.types import HOLD, EpisodeKind, GamepadState, Source, VelocityCommand
from aerolearn.daemon.arbiter import (
    ArbiterConfig,
    ArbiterInputs,
    ArbiterState,
    Authority,
    Decision,
    arbitrate,
)
from aerolearn.gamepads.mapping import sticks_to_command

CFG = ArbiterConfig()
POLICY = VelocityCommand(0.4, -0.1, 0.2, 0.05)
AUTO, DEMO, BASE = EpisodeKind.AUTONOMOUS, EpisodeKind.DEMONSTRATION, EpisodeKind.BASELINE


def pad(t: float, trigger: bool = False, fwd: float = 0.8, connected: bool = True) -> GamepadState:
    return GamepadState(t_s=t, forward=fwd, up=0.5, trigger=trigger, connected=connected)


class Run:
    """Ticks the arbiter at 50 Hz, remembering every decision."""

    def __init__(self, kind: EpisodeKind, cfg: ArbiterConfig = CFG) -> None:
        self.kind, self.cfg = kind, cfg
        self.state = ArbiterState()
        self.t = 0.0
        self.log: list[Decision] = []

    def tick(self, p: GamepadState | None | str = "live", trigger: bool = False,
             cmd: VelocityCommand | None = POLICY, stale: bool = False,
             land: bool = False) -> Decision:
        reading = pad(self.t, trigger) if isinstance(p, str) else p
        inputs = ArbiterInputs(self.t, self.kind, reading, cmd, stale, land)
        self.state, d = arbitrate(self.state, inputs, self.cfg)
        self.log.append(d)
        self.t += 0.02
        return d


def test_trigger_held_gives_the_human_authority_and_records_it():
    run = Run(AUTO)
    d = run.tick(trigger=True)
    human = sticks_to_command(pad(0.0), CFG.shape)
    assert (d.source, d.command, d.human_action, d.record_as_human, d.alert) == (
        Source.HUMAN, human, human, True, False)
    assert run.state.counters.interventions == 1


def test_release_hands_back_to_the_policy():
    run = Run(AUTO)
    assert run.tick().source == Source.POLICY
    assert run.tick(trigger=True).source == Source.HUMAN
    d = run.tick(trigger=False)
    assert (d.source, d.command, d.human_action, d.record_as_human) == (
        Source.POLICY, POLICY, None, False)
    c = run.state.counters
    assert (c.interventions, c.handbacks, c.human_ticks, c.auto_ticks) == (1, 1, 1, 2)


def test_baseline_episode_flies_the_baseline_and_does_not_learn_by_default():
    run = Run(BASE)
    assert run.tick().source == Source.BASELINE
    d = run.tick(trigger=True)
    assert d.source == Source.HUMAN and not d.record_as_human
    learn = Run(BASE, ArbiterConfig(learn_from_baseline=True))
    assert learn.tick(trigger=True).record_as_human


def test_demonstration_the_human_flies_with_or_without_trigger():
    run = Run(DEMO)
    for trig in (False, True, False):
        d = run.tick(trigger=trig, cmd=None)
        assert d.source == Source.HUMAN and d.record_as_human
    strict = Run(DEMO, ArbiterConfig(demo_requires_trigger=True))
    assert strict.tick(trigger=True, cmd=None).source == Source.HUMAN
    d = strict.tick(trigger=False, cmd=None)
    assert (d.source, d.command, d.alert) == (Source.FAILSAFE, HOLD, False)
    waiting = Run(DEMO, ArbiterConfig(demo_requires_trigger=True))
    assert waiting.tick(trigger=False, cmd=None).command == HOLD
    assert waiting.state.counters.handbacks == 0


@pytest.mark.parametrize("loss", ["none", "disconnected", "stale"])
def test_gamepad_lost_under_human_authority_holds_and_alerts(loss):
    run = Run(AUTO)
    run.tick(trigger=True)
    lost = {"none": None, "disconnected": pad(run.t, True, connected=False),
            "stale": pad(run.t - 0.5, True)}[loss]
    d = run.tick(lost)
    assert (d.source, d.command, d.alert, d.record_as_human) == (Source.FAILSAFE, HOLD, True, False)
    assert d.authority == Authority.LOCKOUT and run.state.counters.pad_losses == 1


def test_after_a_loss_the_policy_gets_authority_only_through_pull_and_release():
    run = Run(AUTO)
    run.tick(trigger=True)
    run.tick(None)
    for _ in range(20):  # pad back with the trigger released: still hold, not the policy
        d = run.tick(trigger=False)
        assert (d.source, d.command, d.alert) == (Source.FAILSAFE, HOLD, True)
    assert run.tick(trigger=True).source == Source.HUMAN  # operator takes authority back
    assert run.tick(trigger=False).source == Source.POLICY  # and hands it over explicitly
    assert run.state.counters.pad_losses == 1


def test_policy_never_flies_unsupervised_unless_configured():
    run = Run(AUTO)
    run.tick()
    d = run.tick(pad(run.t, connected=False))
    assert d.source == Source.FAILSAFE and d.alert
    assert run.tick().source == Source.FAILSAFE  # back, released: still locked out
    free = Run(AUTO, ArbiterConfig(require_supervisor=False))
    free.tick()
    assert free.tick(None).source == Source.POLICY


def test_missing_gamepad_at_episode_start_locks_out():
    run = Run(AUTO)
    assert run.tick(None).authority == Authority.LOCKOUT
    demo = Run(DEMO)
    assert demo.tick(None, cmd=None).authority == Authority.LOCKOUT


def test_stale_telemetry_holds_the_policy_and_requests_land_when_long():
    run = Run(AUTO)
    run.tick()
    d = run.tick(stale=True)
    assert (d.source, d.command, d.alert, d.request_land) == (Source.FAILSAFE, HOLD, True, False)
    d = run.tick(stale=True, land=True)
    assert d.request_land and d.command == HOLD
    assert run.tick().source == Source.POLICY  # telemetry back: the policy still has authority
    assert run.state.counters.stale_ticks == 2


def test_human_keeps_flying_on_stale_telemetry_but_is_not_recorded():
    run = Run(AUTO)
    d = run.tick(trigger=True, stale=True, land=True)
    assert d.source == Source.HUMAN and d.alert and not d.record_as_human and not d.request_land


def test_missed_deadline_repeats_last_action_once_then_holds():
    run = Run(AUTO)
    run.tick(cmd=POLICY)
    d1 = run.tick(cmd=None)
    assert (d1.source, d1.command, d1.alert) == (Source.POLICY, POLICY, False)
    d2 = run.tick(cmd=None)
    assert (d2.source, d2.command, d2.alert) == (Source.FAILSAFE, HOLD, True)
    assert run.tick(cmd=None).command == HOLD
    assert run.tick(cmd=POLICY).command == POLICY
    assert run.state.counters.deadline_misses == 3


def test_no_stale_policy_action_is_reused_after_a_human_period():
    run = Run(AUTO)
    run.tick(cmd=POLICY)
    run.tick(trigger=True)
    d = run.tick(trigger=False, cmd=None)  # first policy tick after hand-back misses
    assert d.command == HOLD and d.source == Source.FAILSAFE


def test_first_policy_tick_missing_holds():
    d = Run(AUTO).tick(cmd=None)
    assert d.command == HOLD and d.alert


def test_config_is_checked():
    with pytest.raises(ConfigError, match="pad_stale_s"):
        ArbiterConfig(pad_stale_s=-1.0)
    with pytest.raises(ConfigError, match="max_reused_ticks"):
        ArbiterConfig(max_reused_ticks=-1)


def test_random_sequences_never_pass_authority_silently():
    """Over random input sequences: the policy flies only after a live release it saw, a
    human sample is recorded only from a live held trigger, and commands are what the
    inputs allow."""
    rng = np.random.default_rng(3)
    for kind in (AUTO, BASE, DEMO):
        run = Run(kind)
        prev_live_trigger: bool | None = None
        policy_allowed = kind != DEMO  # autonomous episodes start with the policy
        for _ in range(3000):
            r = rng.random()
            p = None if r < 0.05 else pad(run.t - (0.5 if r < 0.1 else 0.0),
                                          trigger=bool(rng.random() < 0.4),
                                          connected=bool(rng.random() > 0.05))
            cmd = POLICY if rng.random() > 0.1 else None
            d = run.tick(p, cmd=cmd, stale=bool(rng.random() < 0.05))
            live = p is not None and p.connected and run.t - 0.02 - p.t_s <= CFG.pad_stale_s
            trig = live and p is not None and p.trigger
            if not live or trig:
                policy_allowed = False
            elif prev_live_trigger:
                policy_allowed = True
            if d.source in (Source.POLICY, Source.BASELINE):
                assert policy_allowed and not trig
            if d.record_as_human:
                assert live and (trig or kind == DEMO)
            assert d.command.is_finite() and (d.command == HOLD) == (d.source == Source.FAILSAFE)
            prev_live_trigger = trig if live else None
        assert run.state.counters.ticks == 3000


def test_counters_add_up():
    run = Run(AUTO)
    for trig, cmd in itertools.product((False, True), (POLICY, None)):
        run.tick(trigger=trig, cmd=cmd)
    c = run.state.counters
    assert c.ticks == 4 and c.human_ticks + c.auto_ticks + c.hold_ticks == 4
    assert (c.human_ticks, c.deadline_misses) == (2, 1)
