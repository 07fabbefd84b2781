"""Gamepad decoding (pure), the F310 mapping file, and the pygame / scripted backends."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from aerolearn.core.errors import ConfigError
from aerolearn.core.types import GamepadState
from aerolearn.gamepads import GAMEPADS, GamepadConfig, load_backend, make_gamepad
from aerolearn.gamepads.mapping import StickShape, sticks_to_command
from aerolearn.gamepads.pygame_gamepad import (
    AxisMap,
    PadMapping,
    PygameGamepad,
    TriggerMap,
    decode,
    load_mapping,
)
from aerolearn.gamepads.scripted import ScriptedGamepad

F310 = str(Path(__file__).resolve().parents[3] / "configs" / "gamepads" / "logitech_f310.toml")
XIN = load_mapping(F310, "xinput")
DIN = load_mapping(F310, "dinput")
REST_X = [0.0, 0.0, -1.0, 0.0, 0.0, -1.0]  # X mode at rest: triggers at -1
NO_BUTTONS = [False] * 11


# ---- decode ------------------------------------------------------------------------------

def test_xinput_rest_is_centred_and_released():
    s = decode(REST_X, NO_BUTTONS, [(0, 0)], XIN, 3.0)
    assert s == GamepadState(t_s=3.0, forward=0.0, right=0.0, up=0.0, yaw=0.0, trigger=False)


def test_xinput_sticks_follow_mode2_with_sdl_signs():
    axes = list(REST_X)
    axes[4] = -1.0  # right stick pushed up → forward
    axes[3] = 0.5  # right stick right → right
    axes[1] = -0.25  # left stick up → climb
    axes[0] = -0.75  # left stick left → yaw counter-clockwise
    s = decode(axes, NO_BUTTONS, [(0, 0)], XIN, 0.0)
    assert (s.forward, s.right, s.up, s.yaw) == (1.0, 0.5, 0.25, -0.75)


def test_axis_trigger_has_press_release_hysteresis():
    def held(v: float, prev: bool) -> bool:
        axes = list(REST_X)
        axes[2] = v
        return decode(axes, NO_BUTTONS, [], XIN, 0.0, prev_trigger=prev).trigger

    assert not held(0.0, False)  # a driver's "0 until moved" reads released
    assert held(0.6, False)
    assert held(0.4, True) and not held(0.4, False)
    assert not held(0.2, True)
    assert not held(math.nan, True)


def test_dinput_uses_the_digital_left_trigger_and_its_own_axes():
    buttons = [False] * 12
    buttons[6] = True
    s = decode([0.1, 0.2, 0.3, -0.4], buttons, [(0, 0)], DIN, 1.0)
    assert s.trigger and (s.forward, s.right, s.up, s.yaw) == (0.4, 0.3, -0.2, 0.1)
    buttons[6] = False
    buttons[4] = True  # LB is not the trigger in this mapping
    assert not decode([0.0] * 4, buttons, [], DIN, 1.0).trigger


def test_nan_axes_read_centred_and_values_are_clamped():
    s = decode([math.nan, 7.0, -1.0, -3.0, math.inf, -1.0], NO_BUTTONS, [], XIN, 0.0)
    assert (s.yaw, s.up, s.right, s.forward) == (0.0, -1.0, -1.0, 0.0)
    assert s.connected


def test_a_device_missing_a_mapped_input_reads_disconnected():
    assert not decode([0.0, 0.0, -1.0], NO_BUTTONS, [], XIN, 0.0).connected
    assert not decode([0.0] * 4, [False] * 5, [], DIN, 0.0).connected


def test_hat_channels_and_button_trigger():
    m = PadMapping(
        forward=AxisMap(0, source="hat_y"), right=AxisMap(0, source="hat_x"),
        up=AxisMap(0), yaw=AxisMap(1, invert=True), trigger=TriggerMap(kind="button", index=0),
    )
    s = decode([0.5, 0.5], [True], [(1, -1)], m, 0.0)
    assert (s.forward, s.right, s.up, s.yaw, s.trigger) == (-1.0, 1.0, 0.5, -0.5, True)
    assert not decode([0.5, 0.5], [True], [], m, 0.0).connected


def test_decoded_sticks_go_through_the_shared_shape():
    axes = list(REST_X)
    axes[4] = -0.03  # inside the deadzone
    axes[1] = -1.0
    cmd = sticks_to_command(decode(axes, NO_BUTTONS, [], XIN, 0.0), StickShape())
    assert cmd.forward_mps == 0.0 and cmd.down_mps == pytest.approx(-0.5)


def test_mapping_file_errors_name_the_key():
    with pytest.raises(ConfigError, match="mapping_mode"):
        load_mapping(F310, "bluetooth")
    with pytest.raises(ConfigError, match="file not found"):
        load_mapping("configs/gamepads/nope.toml", "xinput")


def test_mapping_table_is_checked(tmp_path):
    bad = tmp_path / "pad.toml"
    bad.write_text(
        "[m]\nforward={index=1}\nright={index=2}\nup={index=3}\nyaw={index=0}\n"
        "trigger={kind='axis', index=2, press_above=0.2, release_below=0.5}\n"
    )
    with pytest.raises(ConfigError, match=r"m\.trigger\.release_below"):
        load_mapping(str(bad), "m")
    bad.write_text("[m]\nforwards={index=1}\n")
    with pytest.raises(ConfigError, match="unknown key"):
        load_mapping(str(bad), "m")


def test_default_config_finds_the_mapping_from_any_working_directory(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    assert PygameGamepad(GamepadConfig()).mapping == XIN


# ---- pygame backend: real pygame, no joystick ---------------------------------------------

def test_pygame_without_a_joystick_reads_disconnected_and_never_raises():
    pad = PygameGamepad(GamepadConfig(device_name="no-such-pad-on-this-machine"))
    assert not pad.read(0.0).connected  # before start
    pad.start()
    try:
        for i in range(5):
            s = pad.read(0.02 * i)
            assert not s.connected and not s.trigger and s.t_s == 0.02 * i
    finally:
        pad.close()
        pad.close()


# ---- pygame backend: hot-plug logic against a fake SDL -------------------------------------

class FakeJoystick:
    def __init__(self, name: str, iid: int) -> None:
        self.name, self.iid = name, iid
        self.axes = list(REST_X)
        self.buttons = [False] * 11
        self.fail = False

    def init(self) -> None: ...

    def get_instance_id(self) -> int:
        return self.iid

    def get_name(self) -> str:
        return self.name

    def get_numaxes(self) -> int:
        return len(self.axes)

    def get_numbuttons(self) -> int:
        return len(self.buttons)

    def get_numhats(self) -> int:
        return 1

    def get_axis(self, i: int) -> float:
        if self.fail:
            raise RuntimeError("device went away mid-read")
        return self.axes[i]

    def get_button(self, i: int) -> int:
        return int(self.buttons[i])

    def get_hat(self, i: int) -> tuple[int, int]:
        return (0, 0)


class FakePygame:
    JOYDEVICEADDED, JOYDEVICEREMOVED, JOYAXISMOTION, JOYBALLMOTION = 1541, 1542, 1536, 1537
    JOYHATMOTION, JOYBUTTONDOWN, JOYBUTTONUP = 1538, 1539, 1540

    def __init__(self) -> None:
        self.devices: list[FakeJoystick] = []
        self.queue: list[SimpleNamespace] = []
        self.display_on = False
        fake = self
        self.display = SimpleNamespace(
            get_init=lambda: fake.display_on, init=lambda: setattr(fake, "display_on", True),
            quit=lambda: setattr(fake, "display_on", False),
        )
        self.joystick = SimpleNamespace(
            init=lambda: None, quit=lambda: None, get_count=lambda: len(fake.devices),
            Joystick=lambda i: fake.devices[i],
        )
        self.event = SimpleNamespace(get=self._get)

    def _get(self, types):
        out = [e for e in self.queue if e.type in types]
        self.queue = [e for e in self.queue if e.type not in types]
        return out

    def plug(self, joy: FakeJoystick) -> None:
        self.devices.append(joy)
        index = len(self.devices) - 1
        self.queue.append(SimpleNamespace(type=self.JOYDEVICEADDED, device_index=index))

    def unplug(self, joy: FakeJoystick) -> None:
        self.devices.remove(joy)
        self.queue.append(SimpleNamespace(type=self.JOYDEVICEREMOVED, instance_id=joy.iid))


def test_hot_unplug_reads_disconnected_and_replug_reconnects():
    pg = FakePygame()
    joy = FakeJoystick("Logitech Gamepad F310", iid=7)
    pg.plug(joy)
    pad = PygameGamepad(GamepadConfig(), pygame_module=pg)
    pad.start()
    assert pg.display_on
    joy.axes[2] = 1.0
    s = pad.read(1.0)
    assert s.connected and s.trigger and pad.device_name == "Logitech Gamepad F310"
    pg.unplug(joy)
    s = pad.read(1.02)
    assert not s.connected and not s.trigger and pad.disconnects == 1
    assert not pad.read(1.04).connected
    joy2 = FakeJoystick("Logitech Gamepad F310", iid=8)
    pg.plug(joy2)
    s = pad.read(1.06)
    assert s.connected and not s.trigger and pad.connects == 2
    pad.close()
    assert not pg.display_on


def test_read_error_reads_disconnected_then_recovers():
    pg = FakePygame()
    joy = FakeJoystick("Logitech Gamepad F310", iid=1)
    pg.plug(joy)
    pad = PygameGamepad(GamepadConfig(), pygame_module=pg)
    pad.start()
    joy.fail = True
    assert not pad.read(0.0).connected and pad.read_errors == 1
    joy.fail = False
    assert pad.read(0.02).connected  # re-scanned and re-opened


def test_device_is_chosen_by_name_over_index():
    pg = FakePygame()
    pg.plug(FakeJoystick("Some Flight Stick", iid=1))
    pg.plug(FakeJoystick("Logitech Gamepad F310", iid=2))
    pad = PygameGamepad(GamepadConfig(device_name="f310"), pygame_module=pg)
    pad.start()
    assert pad.read(0.0).connected and pad.device_name == "Logitech Gamepad F310"
    by_index = PygameGamepad(GamepadConfig(device_index=5), pygame_module=pg)
    by_index.start()
    assert not by_index.read(0.0).connected


# ---- scripted backend and registry --------------------------------------------------------

def test_scripted_plays_back_the_last_step_at_or_before_now():
    a = GamepadState(t_s=0.0, forward=0.5)
    b = GamepadState(t_s=1.0, trigger=True)
    pad = ScriptedGamepad(script=[(0.5, a), (1.0, b)])
    pad.start()
    assert not pad.read(0.4).connected
    assert pad.read(0.7) == GamepadState(t_s=0.7, forward=0.5)
    assert pad.read(1.0).trigger and pad.read(5.0).t_s == 5.0
    frozen = ScriptedGamepad(script=[(0.5, a)], stamp_now=False)
    assert frozen.read(2.0).t_s == 0.0
    pad.close()
    assert not pad.read(6.0).connected
    with pytest.raises(ValueError):
        ScriptedGamepad(script=[(1.0, a), (0.5, b)])


def test_registry_names_every_backend_and_builds_lazily():
    assert GAMEPADS["sim_pilot"] == "aerolearn.gamepads.sim_pilot:SimPilotGamepad"
    assert load_backend(GAMEPADS["pygame"]) is PygameGamepad
    pad = make_gamepad(GamepadConfig(type="scripted"), script=[(0.0, GamepadState(t_s=0.0))])
    assert isinstance(pad, ScriptedGamepad) and pad.read(0.1).connected
    with pytest.raises(ConfigError, match="type"):
        GamepadConfig(type="wiimote")


@pytest.mark.parametrize("kind", ["pygame", "scripted"])
def test_backends_conform_to_the_gamepad_protocol(kind):
    deps = {"pygame_module": FakePygame()} if kind == "pygame" else {}
    pad = make_gamepad(GamepadConfig(type=kind), **deps)
    assert not pad.read(0.0).connected  # nothing plugged in / nothing scripted yet
    pad.start()
    s = pad.read(0.1)
    assert isinstance(s, GamepadState) and not s.connected and s.t_s == 0.1
    pad.close()
    pad.close()


def test_scripted_backend_does_not_import_pygame():
    code = (
        "import sys\n"
        "from aerolearn.gamepads import GamepadConfig, make_gamepad\n"
        "make_gamepad(GamepadConfig(type='scripted')).read(0.0)\n"
        "import aerolearn.gamepads.pygame_gamepad\n"
        "assert 'pygame' not in sys.modules, 'pygame imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_gamepad_config_loads_from_a_toml_table():
    from aerolearn.core.config import from_mapping

    cfg = from_mapping(GamepadConfig, {"type": "pygame", "mapping_mode": "dinput",
                                       "shape": {"deadzone": 0.1, "max_vertical_mps": 1}})
    assert cfg.shape == StickShape(deadzone=0.1, max_vertical_mps=1.0)
    with pytest.raises(ConfigError, match=r"gamepad\.shape\.expo"):
        from_mapping(GamepadConfig, {"shape": {"expo": 3.0}}, prefix="gamepad")


def test_a_broken_sdl_is_a_gamepad_error_at_start():
    from aerolearn.core.errors import GamepadError

    pg = FakePygame()

    def broken() -> None:
        raise RuntimeError("No available video device")

    pg.display.init = broken
    pad = PygameGamepad(GamepadConfig(), pygame_module=pg)
    with pytest.raises(GamepadError, match="No available video device"):
        pad.start()
    assert not pad.read(0.0).connected
