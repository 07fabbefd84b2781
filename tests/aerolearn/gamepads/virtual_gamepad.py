"""A real SDL virtual joystick for tests: pygame's joystick API sees it as a plugged-in pad.

SDL >= 2.0.14 can attach a virtual joystick (``SDL_JoystickAttachVirtual``) and set its
axes and buttons (``SDL_JoystickSetVirtualAxis`` / ``...Button``). These are called with
ctypes on the very SDL library pygame has loaded (found in ``/proc/self/maps``), so
``pygame.joystick`` — and the daemon's :class:`~aerolearn.gamepads.pygame_gamepad.PygameGamepad`
on top of it — enumerates the device, gets JOYDEVICEADDED/REMOVED, and reads the values
on its next event pump, exactly as for a USB pad. No /dev/uinput, no kernel device.

The layout is the Logitech F310 in X mode (6 axes, 11 buttons, 1 hat; see
configs/gamepads/logitech_f310.toml), and :meth:`VirtualGamepad.sticks`,
:meth:`~VirtualGamepad.trigger` and :meth:`~VirtualGamepad.press` go through that mapping
file's own tables, so a test speaks the operator's language.
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path
from typing import Any

from aerolearn.gamepads.pygame_gamepad import AxisMap, PadMapping, load_mapping

ROOT = Path(__file__).resolve().parents[3]
F310 = str(ROOT / "configs" / "gamepads" / "logitech_f310.toml")
JOYSTICK_TYPE_GAMECONTROLLER = 1
SDL_INIT_JOYSTICK = 0x200
N_AXES, N_BUTTONS, N_HATS = 6, 11, 1  # an F310 in X mode
F310_REST = {2: -1.0, 5: -1.0}  # LT and RT axes rest at -1; sticks at 0


NAME = b"Logitech Gamepad F310 (SDL virtual)"  # the mapping's name_hint "F310" fits it


class VirtualDesc(ctypes.Structure):
    """SDL_VirtualJoystickDesc (SDL >= 2.24, version 1): a named device."""

    _fields_ = [(n, ctypes.c_uint16) for n in ("version", "type", "naxes", "nbuttons", "nhats",
                                               "vendor_id", "product_id", "padding")] + [
        ("button_mask", ctypes.c_uint32), ("axis_mask", ctypes.c_uint32),
        ("name", ctypes.c_char_p), ("userdata", ctypes.c_void_p)] + [
        (n, ctypes.c_void_p) for n in ("Update", "SetPlayerIndex", "Rumble", "RumbleTriggers",
                                       "SetLED", "SendEffect")]


class VirtualPadUnavailable(RuntimeError):
    """This SDL cannot attach virtual joysticks (older than 2.0.14, or not loaded)."""


def pygame_sdl() -> ctypes.CDLL:
    """The SDL2 library the running pygame uses, with the virtual-joystick prototypes."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    import pygame

    pygame.joystick.init()  # loads SDL and starts its joystick subsystem
    major, minor, patch = pygame.get_sdl_version()
    if (major, minor, patch) < (2, 0, 14):
        raise VirtualPadUnavailable(f"SDL {major}.{minor}.{patch} < 2.0.14: no virtual joystick")
    paths = {line.split()[-1] for line in Path("/proc/self/maps").read_text().splitlines()
             if "libSDL2-2" in line or "libSDL2.so" in line}
    if len(paths) != 1:
        raise VirtualPadUnavailable(f"expected one loaded libSDL2, found {sorted(paths)}")
    sdl = ctypes.CDLL(paths.pop())  # dlopen of a loaded library: the same instance
    c_int, ptr = ctypes.c_int, ctypes.c_void_p
    for name, args, res in (
        ("SDL_JoystickAttachVirtual", [c_int, c_int, c_int, c_int], c_int),
        ("SDL_JoystickDetachVirtual", [c_int], c_int),
        ("SDL_JoystickOpen", [c_int], ptr),
        ("SDL_JoystickClose", [ptr], None),
        ("SDL_JoystickSetVirtualAxis", [ptr, c_int, ctypes.c_int16], c_int),
        ("SDL_JoystickSetVirtualButton", [ptr, c_int, ctypes.c_uint8], c_int),
        ("SDL_GetError", [], ctypes.c_char_p),
        ("SDL_InitSubSystem", [ctypes.c_uint32], c_int),
        ("SDL_QuitSubSystem", [ctypes.c_uint32], None),
        ("SDL_WasInit", [ctypes.c_uint32], ctypes.c_uint32),
    ):
        fn = getattr(sdl, name)
        fn.argtypes, fn.restype = args, res
    if hasattr(sdl, "SDL_JoystickAttachVirtualEx"):
        ex = sdl.SDL_JoystickAttachVirtualEx
        ex.argtypes, ex.restype = [ctypes.POINTER(VirtualDesc)], c_int
    return sdl


class VirtualGamepad:
    """One virtual F310 (X mode). ``attach()`` plugs it in, ``detach()`` pulls it out."""

    def __init__(self, mapping_file: str = F310, mode: str = "xinput") -> None:
        self.sdl = pygame_sdl()
        self.mapping: PadMapping = load_mapping(mapping_file, mode)
        self.index: int | None = None
        self._joy: Any = None

    def attach(self) -> int:
        """Plug the pad in (at rest: sticks centred, trigger released); its SDL index."""
        if self.index is not None:
            return self.index
        # Our own reference on SDL's joystick subsystem: pygame.joystick.quit() (the
        # daemon closing its gamepad) then does not free the device under our handle.
        self._check(self.sdl.SDL_InitSubSystem(SDL_INIT_JOYSTICK), "joystick init")
        if hasattr(self.sdl, "SDL_JoystickAttachVirtualEx"):  # named like the real pad
            desc = VirtualDesc(version=1, type=JOYSTICK_TYPE_GAMECONTROLLER, naxes=N_AXES,
                               nbuttons=N_BUTTONS, nhats=N_HATS, vendor_id=0x046D,
                               product_id=0xC21D, name=NAME)
            index = self.sdl.SDL_JoystickAttachVirtualEx(ctypes.byref(desc))
        else:
            index = self.sdl.SDL_JoystickAttachVirtual(JOYSTICK_TYPE_GAMECONTROLLER, N_AXES,
                                                       N_BUTTONS, N_HATS)
        if index < 0:
            raise VirtualPadUnavailable(f"attach failed: {self.sdl.SDL_GetError()!r}")
        joy = self.sdl.SDL_JoystickOpen(index)
        if not joy:
            self.sdl.SDL_JoystickDetachVirtual(index)
            raise VirtualPadUnavailable(f"open failed: {self.sdl.SDL_GetError()!r}")
        self.index, self._joy = index, joy
        # At rest, set explicitly: SDL starts a virtual game controller's axes 4 and 5
        # (its trigger slots) at -1, which on an F310 layout is the right stick's vertical.
        for i in range(N_AXES):
            self.axis(i, F310_REST.get(i, 0.0))
        if self.mapping.trigger.kind == "axis":
            self.axis(self.mapping.trigger.index, -1.0)
        return index

    def detach(self) -> None:
        """Pull the pad out (JOYDEVICEREMOVED); safe to call twice."""
        if self.index is None:
            return
        if self.sdl.SDL_WasInit(SDL_INIT_JOYSTICK):
            self.sdl.SDL_JoystickClose(self._joy)
            self.sdl.SDL_JoystickDetachVirtual(self.index)
            self.sdl.SDL_QuitSubSystem(SDL_INIT_JOYSTICK)
        self.index, self._joy = None, None

    # -- raw -------------------------------------------------------------------------------
    def axis(self, i: int, value: float) -> None:
        """Set raw axis ``i`` to ``value`` in [-1, 1]."""
        raw = int(round(max(-1.0, min(1.0, value)) * 32767))
        self._check(self.sdl.SDL_JoystickSetVirtualAxis(self._need(), i, raw), f"axis {i}")

    def button(self, i: int, held: bool) -> None:
        self._check(self.sdl.SDL_JoystickSetVirtualButton(self._need(), i, int(held)),
                    f"button {i}")

    # -- the operator's vocabulary (through the mapping file) -----------------------------
    def sticks(self, forward: float = 0.0, right: float = 0.0, up: float = 0.0,
               yaw: float = 0.0) -> None:
        """Mapped stick values in [-1, 1] (+forward, +right, +climb, +clockwise)."""
        m = self.mapping
        for chan, v in ((m.forward, forward), (m.right, right), (m.up, up), (m.yaw, yaw)):
            self._set(chan, v)

    def trigger(self, held: bool) -> None:
        """The authority trigger (LT axis in X mode: full pull / rest)."""
        t = self.mapping.trigger
        if t.kind == "axis":
            self.axis(t.index, 1.0 if held else -1.0)
        else:
            self.button(t.index, held)

    def hold(self, name: str, held: bool = True) -> None:
        """Hold (or release) the operator button ``name`` (demo, autonomous, abort, ...)."""
        index = getattr(self.mapping.buttons, name)
        if index < 0:
            raise ValueError(f"button {name!r} is not mapped in {self.mapping}")
        self.button(index, held)

    def _set(self, chan: AxisMap, value: float) -> None:
        if chan.source != "axis":
            raise ValueError(f"only axis channels are virtualised here, not {chan}")
        self.axis(chan.index, -value if chan.invert else value)

    def _need(self) -> Any:
        if self._joy is None:
            raise RuntimeError("virtual gamepad not attached")
        return self._joy

    def _check(self, rc: int, what: str) -> None:
        if rc < 0:
            raise RuntimeError(f"SDL refused {what}: {self.sdl.SDL_GetError()!r}")

    def __enter__(self) -> VirtualGamepad:
        self.attach()
        return self

    def __exit__(self, *exc: object) -> None:
        self.detach()
