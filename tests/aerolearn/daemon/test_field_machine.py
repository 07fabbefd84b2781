"""Field mode's pure state machine: operator events and outcomes → actions."""

from __future__ import annotations

from collections.abc import Sequence

import pytest

from aerolearn.core.errors import ConfigError
from aerolearn.core.types import EpisodeKind
from aerolearn.daemon.field_machine import (
    Abort,
    Action,
    Discard,
    EpisodeEnded,
    Epochs,
    Event,
    FieldConfig,
    FieldState,
    Fly,
    Keep,
    Op,
    PadChanged,
    PadEdges,
    Pressed,
    Say,
    Train,
    TrainingDone,
    pad_events,
    step,
)
from aerolearn.gamepads.pygame_gamepad import ButtonMap, load_mapping

DEMO, AUTO = EpisodeKind.DEMONSTRATION, EpisodeKind.AUTONOMOUS
EPOCHS = Epochs(initial=30, update=10)


def run(events: Sequence[Event], cfg: FieldConfig | None = None,
        state: FieldState | None = None) -> tuple[FieldState, list[Action]]:
    state = state or FieldState()
    out: list[Action] = []
    for ev in events:
        state, actions = step(state, ev, cfg or FieldConfig(), EPOCHS)
        out += actions
    return state, out


def acts(actions: list[Action]) -> list[Action]:
    """The actions that do something (lines left out)."""
    return [a for a in actions if not isinstance(a, Say)]


def says(actions: list[Action]) -> list[str]:
    return [a.text for a in actions if isinstance(a, Say)]


def ended(index: int, kind: EpisodeKind, human: int) -> EpisodeEnded:
    return EpisodeEnded(index, kind, human, f"episode {index}")


def test_no_arming_without_a_gamepad_unless_configured() -> None:
    state, out = run([Pressed(Op.DEMO)])
    assert acts(out) == [] and says(out) == ["not arming: no gamepad connected"]
    assert state.flying is None
    _, out = run([Pressed(Op.DEMO)], FieldConfig(require_gamepad=False))
    assert acts(out) == [Fly(DEMO)]


def test_the_paper_loop_from_buttons() -> None:
    """demo → end → keep (first training, initial epochs) → autonomous → take-over episode
    → next start keeps it (update epochs) → abort → discard (never trained on)."""
    state, out = run([
        PadChanged(True), Pressed(Op.AUTONOMOUS),  # no policy yet: refused
        Pressed(Op.DEMO), Pressed(Op.DEMO),  # the second press: already flying
        ended(0, DEMO, 400), Pressed(Op.KEEP),
        TrainingDone(True, 1, "v1 live"),
        Pressed(Op.AUTONOMOUS), ended(1, AUTO, 80),
        Pressed(Op.AUTONOMOUS),  # keeps episode 1 → training v2, and flies
        Pressed(Op.ABORT), Pressed(Op.ABORT),  # one abort only
        ended(2, AUTO, 60), Pressed(Op.DISCARD),
    ])
    assert acts(out) == [Fly(DEMO), Keep(0), Train(30, (0,)), Fly(AUTO), Keep(1),
                         Train(10, (1,)), Fly(AUTO), Abort("hold"), Discard(2)]
    lines = says(out)
    assert "autonomous: no policy yet (fly a demonstration and KEEP it)" in lines
    assert "demo: ignored, a demonstration episode is flying (ABORT first)" in lines
    assert state.last is not None and state.last.status == "discarded"
    assert state.training == (1,) and state.waiting == ()


def test_buttons_between_and_during_episodes() -> None:
    flying = FieldState(pad_connected=True, has_policy=True, flying=AUTO)
    _, out = run([Pressed(Op.DISCARD), Pressed(Op.KEEP)], state=flying)
    assert acts(out) == []  # nothing touches the data mid-flight
    _, out = run([Pressed(Op.ABORT), Pressed(Op.KEEP), Pressed(Op.DISCARD)],
                 state=FieldState(pad_connected=True))
    assert acts(out) == [] and len(says(out)) == 3
    _, out = run([Pressed(Op.ABORT)], FieldConfig(abort="land"), flying)
    assert acts(out) == [Abort("land")]


def test_training_waits_for_retrain_every_and_skips_short_episodes() -> None:
    cfg = FieldConfig(retrain_every=2, min_human_ticks=50, require_gamepad=False)
    state, out = run([
        Pressed(Op.DEMO), ended(0, DEMO, 400), Pressed(Op.KEEP),  # 1 of 2
        Pressed(Op.DEMO), ended(1, DEMO, 10), Pressed(Op.KEEP),  # too short: not counted
        Pressed(Op.DEMO), ended(2, DEMO, 300), Pressed(Op.KEEP),  # 2 of 2 → train
    ], cfg)
    assert [a for a in out if isinstance(a, Train)] == [Train(30, (0, 2))]
    # kept while that training runs: waits for the next one, which starts when it ends
    state, out = run([Pressed(Op.DEMO), ended(3, DEMO, 300), Pressed(Op.KEEP),
                      Pressed(Op.DEMO), ended(4, DEMO, 300), Pressed(Op.KEEP)], cfg, state)
    assert not [a for a in out if isinstance(a, Train)] and state.waiting == (3, 4)
    state, out = run([TrainingDone(True, 1, "v1 live")], cfg, state)
    assert acts(out) == [Train(10, (3, 4))]


def test_discarding_a_trained_episode_asks_for_a_retraining() -> None:
    state, out = run([PadChanged(True), Pressed(Op.DEMO), ended(0, DEMO, 400), Pressed(Op.KEEP),
                      Pressed(Op.DISCARD)])  # during its own training
    assert acts(out)[-1] == Discard(0) and state.retrain
    assert "episode 0 was trained on: retraining without it" in says(out)
    state, out = run([TrainingDone(True, 1, "v1")], state=state)
    assert acts(out) == [Train(10, ())]
    _, out = run([Pressed(Op.DISCARD)], state=state)  # twice: nothing more
    assert acts(out) == []


def test_auto_keep_off_leaves_it_pending() -> None:
    cfg = FieldConfig(auto_keep=False, require_gamepad=False)
    state, out = run([Pressed(Op.DEMO), ended(0, DEMO, 400), Pressed(Op.DEMO)], cfg)
    assert acts(out) == [Fly(DEMO), Fly(DEMO)]
    assert state.last is not None and state.last.status == "pending"


def test_pad_edges_press_once_per_push_and_reset_on_loss() -> None:
    e, evs = pad_events(PadEdges(), True, frozenset({"demo"}))
    assert evs == (PadChanged(True), Pressed(Op.DEMO))
    e, evs = pad_events(e, True, frozenset({"demo", "keep"}))
    assert evs == (Pressed(Op.KEEP),)  # held demo: no second press
    e, evs = pad_events(e, False, frozenset({"demo"}))
    assert evs == (PadChanged(False),)
    e, evs = pad_events(e, True, frozenset({"demo", "bogus"}))
    assert evs == (PadChanged(True), Pressed(Op.DEMO))  # unknown names ignored


def test_lost_pad_lines() -> None:
    state, out = run([PadChanged(False)])
    assert out == []  # never connected: the wait message speaks
    _, out = run([PadChanged(True), Pressed(Op.DEMO), PadChanged(False)])
    assert says(out)[-1] == "gamepad lost (the vehicle holds until the trigger is pulled)"


def test_button_map_from_the_f310_file_and_its_checks() -> None:
    for mode, demo in (("xinput", 3), ("dinput", 3)):
        m = load_mapping("configs/gamepads/logitech_f310.toml", mode)
        assert m.buttons.demo == demo and m.buttons.abort >= 0
    pressed = [False] * 11
    pressed[1] = pressed[6] = True
    assert ButtonMap(abort=1, discard=6).pressed(pressed) == frozenset({"abort", "discard"})
    assert ButtonMap(keep=40).pressed(pressed) == frozenset()  # beyond the device: never held
    with pytest.raises(ConfigError) as err:
        ButtonMap(demo=2, abort=2)
    assert err.value.key == "abort"


def test_field_config_checks_name_the_key() -> None:
    for kwargs, key in (({"abort": "crash"}, "abort"), ({"retrain_every": 0}, "retrain_every"),
                        ({"poll_hz": 0.0}, "poll_hz")):
        with pytest.raises(ConfigError) as err:
            FieldConfig(**kwargs)  # type: ignore[arg-type]
        assert err.value.key == key
