"""Operator input: the `Gamepad` interface, its config, and the backend registry.

A backend is picked by ``GamepadConfig.type``; :data:`GAMEPADS` maps each name to an import
string ``"module:Class"`` imported only when chosen (pygame is never imported by the
scripted or simulated-pilot backends). Every backend class is built as
``Class(cfg, **deps)`` — ``deps`` are run-time objects a config file cannot hold (the
script of the scripted pad, the truth feed of the simulated pilot, a fake pygame module).

A gamepad reports *sticks*, not velocities: :class:`~aerolearn.core.types.GamepadState` holds
mapped, signed stick values in [-1, 1] and the authority trigger. Deadzone, expo and
maximum rates are applied by :func:`aerolearn.gamepads.mapping.sticks_to_command` with
``GamepadConfig.shape``, the same shape the simulated pilot inverts.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from aerolearn.core.config import (
    check_choice,
    check_file,
    check_range,
    load_backend,
    resolve_config_path,
)
from aerolearn.core.types import GamepadState
from aerolearn.gamepads.mapping import StickShape

GAMEPADS: dict[str, str] = {
    "pygame": "aerolearn.gamepads.pygame_gamepad:PygameGamepad",
    "scripted": "aerolearn.gamepads.scripted:ScriptedGamepad",
    "sim_pilot": "aerolearn.gamepads.sim_pilot:SimPilotGamepad",
}


class Gamepad(Protocol):
    """Where the operator's sticks and authority trigger come from."""

    def start(self) -> None:
        """Open the device (or begin the script); a missing device is not an error."""
        ...

    def read(self, now_s: float) -> GamepadState:
        """Newest input at ``now_s``; never blocks, never raises — a lost or absent device
        reads as ``connected=False`` with the trigger released."""
        ...

    def close(self) -> None:
        """Release the device; safe to call twice."""
        ...


_ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True, slots=True)
class GamepadConfig:
    """Which gamepad backend, which device, and how its raw axes map onto sticks.

    ``mapping_file`` is a TOML file with one table per ``mapping_mode`` (see
    ``configs/gamepads/logitech_f310.toml``); a relative path is looked up from the working
    directory, then from the project root. ``device_name`` (case-insensitive substring of
    the joystick name), when set, wins over ``device_index``.
    """

    type: str = "pygame"
    shape: StickShape = field(default_factory=StickShape)
    mapping_file: str = "configs/gamepads/logitech_f310.toml"
    mapping_mode: str = "xinput"
    device_index: int = 0
    device_name: str = ""

    def __post_init__(self) -> None:
        check_choice("type", self.type, GAMEPADS)
        check_range("device_index", self.device_index, 0, 64)
        if self.type == "pygame":
            check_file("mapping_file", resolve_config_path(self.mapping_file, _ROOT))



def make_gamepad(cfg: GamepadConfig, **deps: Any) -> Gamepad:
    """Build the backend ``cfg.type`` names (its packages are imported only now)."""
    cls = load_backend(GAMEPADS[cfg.type])
    pad: Gamepad = cls(cfg, **deps)
    return pad
