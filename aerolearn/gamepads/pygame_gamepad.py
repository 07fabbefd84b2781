"""pygame (SDL2) joystick backend, plus the pure raw-input → GamepadState decoding.

Raw SDL joystick indices differ between pads, drivers and the pad's X/D mode switch, so
they live in a TOML mapping file (``configs/gamepads/``), never in code. :func:`decode`
turns raw axes/buttons/hats into a :class:`~aerolearn.core.types.GamepadState` through a
:class:`PadMapping`; it is pure and tested without pygame. :class:`PygameGamepad` is the
thin shell: it pumps only joystick events (non-blocking), reads the current axis values,
marks the pad ``connected=False`` on JOYDEVICEREMOVED and re-opens it on JOYDEVICEADDED.

pygame is imported only when a ``PygameGamepad`` starts.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Literal

from aerolearn.core.config import check_range, from_mapping, load_toml
from aerolearn.core.errors import ConfigError, GamepadError
from aerolearn.core.types import GamepadState
from aerolearn.gamepads import GamepadConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class AxisMap:
    """One stick channel: raw ``source`` number ``index``, optionally sign-inverted.

    SDL axes read -1 at stick-up/left; hats read (x, y) with y = +1 for up.
    """

    index: int
    invert: bool = False
    source: Literal["axis", "hat_x", "hat_y"] = "axis"

    def __post_init__(self) -> None:
        check_range("index", self.index, 0, 63)


@dataclass(frozen=True, slots=True)
class TriggerMap:
    """The authority control: a button, or an analog axis with press/release hysteresis.

    An axis trigger counts as held once its value rises above ``press_above`` and until it
    falls below ``release_below`` (SDL trigger axes rest at -1, full pull +1).
    """

    kind: Literal["axis", "button"] = "button"
    index: int = 4
    press_above: float = 0.5
    release_below: float = 0.25

    def __post_init__(self) -> None:
        check_range("index", self.index, 0, 63)
        check_range("press_above", self.press_above, -1.0, 1.0)
        check_range("release_below", self.release_below, -1.0, self.press_above)


OPERATOR_BUTTONS = ("demo", "autonomous", "abort", "discard", "keep")
"""Field mode's operator buttons (aerolearn.daemon.field_machine), in ButtonMap order."""


@dataclass(frozen=True, slots=True)
class ButtonMap:
    """Raw button number of each field-mode operator button; -1 = not mapped."""

    demo: int = -1
    autonomous: int = -1
    abort: int = -1
    discard: int = -1
    keep: int = -1

    def __post_init__(self) -> None:
        seen: dict[int, str] = {}
        for name in OPERATOR_BUTTONS:
            index = getattr(self, name)
            check_range(name, index, -1, 63)
            if index >= 0 and index in seen:
                raise ConfigError(name, f"button {index} is already {seen[index]!r}",
                                  value=index)
            seen[index] = name

    def pressed(self, buttons: Sequence[bool]) -> frozenset[str]:
        """Names of the mapped buttons held in ``buttons``."""
        return frozenset(f.name for f in fields(self)
                         if 0 <= (i := getattr(self, f.name)) < len(buttons) and buttons[i])


@dataclass(frozen=True, slots=True)
class PadMapping:
    """Raw joystick layout → operator sticks (conventions of aerolearn.gamepads.mapping)."""

    forward: AxisMap
    right: AxisMap
    up: AxisMap
    yaw: AxisMap
    trigger: TriggerMap
    name_hint: str = ""  # substring of the SDL joystick name this layout was written for
    buttons: ButtonMap = field(default_factory=ButtonMap)  # field mode's operator buttons

    def __post_init__(self) -> None:
        t = self.trigger
        if t.kind == "button" and t.index in [getattr(self.buttons, n) for n in OPERATOR_BUTTONS]:
            raise ConfigError("buttons", f"button {t.index} is the authority trigger",
                              value=t.index)


def _resolve(path: str) -> Path:
    p = Path(path)
    if p.is_absolute() or p.exists():
        return p
    root_relative = Path(__file__).resolve().parents[2] / p
    return root_relative if root_relative.exists() else p


def load_mapping(path: str, mode: str) -> PadMapping:
    """The ``[mode]`` table of the mapping file ``path`` as a checked :class:`PadMapping`."""
    p = _resolve(path)
    data = load_toml(p)
    modes = sorted(k for k, v in data.items() if isinstance(v, dict))
    if mode not in modes:
        raise ConfigError(
            "mapping_mode", f"got {mode!r}; allowed: {', '.join(modes)}", source=str(p), value=mode
        )
    return from_mapping(PadMapping, data[mode], prefix=mode, source=str(p))


def _channel(m: AxisMap, axes: Sequence[float], hats: Sequence[tuple[int, int]]) -> float | None:
    """The mapped value of one channel in [-1, 1], or None if the device lacks it."""
    if m.source == "axis":
        if m.index >= len(axes):
            return None
        raw = float(axes[m.index])
    else:
        if m.index >= len(hats):
            return None
        raw = float(hats[m.index][0 if m.source == "hat_x" else 1])
    if not math.isfinite(raw):
        raw = 0.0
    raw = max(-1.0, min(1.0, raw))
    return -raw if m.invert else raw


def _trigger(
    t: TriggerMap, axes: Sequence[float], buttons: Sequence[bool], prev: bool
) -> bool | None:
    if t.kind == "button":
        return bool(buttons[t.index]) if t.index < len(buttons) else None
    if t.index >= len(axes):
        return None
    v = float(axes[t.index])
    if not math.isfinite(v):
        return False
    return v > (t.release_below if prev else t.press_above)


def decode(
    axes: Sequence[float],
    buttons: Sequence[bool],
    hats: Sequence[tuple[int, int]],
    mapping: PadMapping,
    now_s: float,
    prev_trigger: bool = False,
) -> GamepadState:
    """Raw device input → GamepadState. A device that lacks a mapped input reads as
    disconnected (a wrong mapping must not fly); NaN axes read as centred."""
    sticks = (mapping.forward, mapping.right, mapping.up, mapping.yaw)
    chans = [_channel(m, axes, hats) for m in sticks]
    trig = _trigger(mapping.trigger, axes, buttons, prev_trigger)
    if trig is None or any(c is None for c in chans):
        return GamepadState(t_s=now_s, connected=False)
    fwd, right, up, yaw = (float(c) for c in chans if c is not None)
    return GamepadState(t_s=now_s, forward=fwd, right=right, up=up, yaw=yaw, trigger=trig,
                        buttons=mapping.buttons.pressed(buttons))


def _import_pygame() -> Any:
    """Import pygame headless-safe: no window needed, joystick events even when unfocused."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    os.environ.setdefault("SDL_JOYSTICK_ALLOW_BACKGROUND_EVENTS", "1")
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    import pygame

    return pygame


class PygameGamepad:
    """A USB/wireless gamepad through pygame's SDL2 joystick API."""

    def __init__(self, cfg: GamepadConfig, *, pygame_module: Any = None) -> None:
        self.cfg = cfg
        self.mapping = load_mapping(cfg.mapping_file, cfg.mapping_mode)
        self._pg: Any = pygame_module
        self._joy: Any = None
        self._instance_id: int | None = None
        self._trigger = False
        self._rescan = False
        self._started = False
        self._own_display = False
        self.device_name = ""
        self.connects = 0
        self.disconnects = 0
        self.read_errors = 0

    def start(self) -> None:
        if self._started:
            return
        try:
            pg = self._pg if self._pg is not None else _import_pygame()
            if not pg.display.get_init():  # SDL delivers joystick events via the video system
                pg.display.init()
                self._own_display = True
            pg.joystick.init()
        except Exception as exc:
            raise GamepadError(f"pygame joystick subsystem failed to start: {exc}") from exc
        self._pg = pg
        self._events = (
            pg.JOYDEVICEADDED, pg.JOYDEVICEREMOVED, pg.JOYAXISMOTION, pg.JOYBALLMOTION,
            pg.JOYHATMOTION, pg.JOYBUTTONDOWN, pg.JOYBUTTONUP,
        )
        self._started = True
        if not self._open():
            log.warning("no gamepad found (%s); waiting for one to be plugged in", self._wanted())

    def _wanted(self) -> str:
        if self.cfg.device_name:
            return f"name ~ {self.cfg.device_name!r}"
        return f"index {self.cfg.device_index}"

    def _pick(self) -> int | None:
        n = int(self._pg.joystick.get_count())
        if not self.cfg.device_name:
            return self.cfg.device_index if self.cfg.device_index < n else None
        want = self.cfg.device_name.casefold()
        for i in range(n):
            if want in str(self._pg.joystick.Joystick(i).get_name()).casefold():
                return i
        return None

    def _open(self) -> bool:
        idx = self._pick()
        if idx is None:
            return False
        joy = self._pg.joystick.Joystick(idx)
        joy.init()
        self._joy, self._instance_id = joy, int(joy.get_instance_id())
        self.device_name = str(joy.get_name())
        self.connects += 1
        hint = self.mapping.name_hint
        if hint and hint.casefold() not in self.device_name.casefold():
            log.warning("mapping %r was written for %r, device is %r: check it before flying",
                        self.cfg.mapping_mode, hint, self.device_name)
        log.info("gamepad connected: %s (%d axes, %d buttons)", self.device_name,
                 joy.get_numaxes(), joy.get_numbuttons())
        return True

    def _drop(self) -> None:
        if self._joy is not None:
            self.disconnects += 1
            log.warning("gamepad disconnected: %s", self.device_name)
        self._joy, self._instance_id, self._trigger = None, None, False

    def _pump(self) -> None:
        for ev in self._pg.event.get(self._events):
            if ev.type == self._pg.JOYDEVICEREMOVED and ev.instance_id == self._instance_id:
                self._drop()
            elif ev.type == self._pg.JOYDEVICEADDED and self._joy is None:
                self._rescan = True
        if self._rescan and self._joy is None:
            self._rescan = False
            self._open()

    def read(self, now_s: float) -> GamepadState:
        if not self._started:
            return GamepadState(t_s=now_s, connected=False)
        try:
            self._pump()
            joy = self._joy
            if joy is None:
                return GamepadState(t_s=now_s, connected=False)
            axes = [joy.get_axis(i) for i in range(joy.get_numaxes())]
            buttons = [bool(joy.get_button(i)) for i in range(joy.get_numbuttons())]
            hats = [tuple(joy.get_hat(i)) for i in range(joy.get_numhats())]
            state = decode(axes, buttons, hats, self.mapping, now_s, self._trigger)
        except Exception:  # a device fault reads as "lost": the arbiter then holds
            self.read_errors += 1
            if self.read_errors == 1:
                log.exception("gamepad read failed; treating the pad as disconnected")
            self._drop()
            self._rescan = True
            return GamepadState(t_s=now_s, connected=False)
        self._trigger = state.trigger
        return state

    def close(self) -> None:
        if not self._started:
            return
        self._started = False
        self._joy, self._instance_id = None, None
        self._pg.joystick.quit()
        if self._own_display:
            self._pg.display.quit()
