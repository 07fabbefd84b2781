"""The daemon's pygame backend against a real SDL virtual joystick (virtual_gamepad.py):
enumeration, the F310 mapping's sticks, trigger and operator buttons, unplug and re-plug."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from typing import Any

import pytest

from aerolearn.gamepads import GamepadConfig
from aerolearn.gamepads.pygame_gamepad import PygameGamepad


def _virtual_gamepad() -> Any:
    name = "virtual_gamepad"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name(f"{name}.py"))
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    return sys.modules[name]


def test_pygame_backend_reads_a_virtual_f310(caplog: pytest.LogCaptureFixture) -> None:
    vg = _virtual_gamepad()
    pad = vg.VirtualGamepad()
    pad.attach()
    g = PygameGamepad(GamepadConfig(type="pygame", device_name="F310"))
    try:
        g.start()
        rest = g.read(0.0)
        assert rest.connected and g.device_name == vg.NAME.decode()
        assert (rest.forward, rest.right, rest.up, rest.yaw, rest.trigger) == (0, 0, 0, 0, False)
        assert "check it before flying" not in caplog.text  # the name fits the mapping
        pad.sticks(forward=0.5, right=-0.25, up=-1.0, yaw=0.75)
        pad.trigger(True)
        pad.hold("autonomous")
        s = g.read(0.1)
        sticks = (s.forward, s.right, s.up, s.yaw)
        assert sticks == pytest.approx((0.5, -0.25, -1.0, 0.75), abs=1e-4)
        assert s.trigger and s.buttons == frozenset({"autonomous"})
        pad.axis(pad.mapping.trigger.index, 0.4)  # between release_below and press_above
        pad.hold("autonomous", False)
        pad.hold("abort")
        s = g.read(0.2)
        assert s.trigger and s.buttons == frozenset({"abort"})  # hysteresis: still held
        pad.trigger(False)
        assert not g.read(0.3).trigger
        pad.detach()  # unplugged: JOYDEVICEREMOVED
        gone = g.read(0.4)
        assert not gone.connected and gone.buttons == frozenset() and g.disconnects == 1
        pad.attach()  # plugged back in: JOYDEVICEADDED → re-opened
        assert g.read(0.5).connected and g.connects == 2
    finally:
        pad.detach()
        g.close()
