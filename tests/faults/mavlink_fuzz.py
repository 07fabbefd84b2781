"""A seeded, bounded MAVLink fuzzer: hostile datagrams, and per-datagram accounting.

:class:`Fuzzer` makes :class:`Case` s — one datagram each — from a seed, so a run is
repeatable byte for byte. Kinds:

* wire faults (``random``, ``truncated``, ``bad_crc``, ``bad_length``, ``bit_flip``,
  ``unknown_id``): never a good message, every one must be counted by the receiver;
* ``hostile``: a valid frame (CRC right) of a message the receiver acts on, with one field
  set to NaN, ±inf, ±1e30 or ±3.4e38 (float32's edge); ``must_drop`` when the receiver uses
  that field (a :class:`Template` names the used fields);
* ``enum``: a valid frame with an out-of-range enum (frame, mode, command id...), built by a
  template's ``enum`` function; ``must_drop`` as the template says;
* ``benign``: a template's valid base message (the receiver may act on it).

MAVLink 1 and 2 frames are mixed (``v1_share``). Targets differ only in their templates
(``tests/faults/test_mavlink_fuzz_*.py``, ``tools/fuzz_mavlink.py``). :func:`send_paced`
sends one datagram at a time from an asyncio socket and waits until the receiver has
seen it, so each datagram's effect on the receiver's counters is its own; :func:`flood`
sends bursts, and :func:`kernel_drops` (aerolearn's) reads what the kernel dropped for a
socket (``/proc/net/udp``), so a flood is accounted for too.
"""

from __future__ import annotations

import asyncio
import math
import random
import struct
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from aerolearn.links.mavlink_target import kernel_drops

__all__ = ["Case", "Fuzzer", "Template", "Tally", "flood", "kernel_drops", "raw_socket",
           "send_paced"]

HOSTILE_FLOATS = (math.nan, math.inf, -math.inf, 1e30, -1e30, 3.4e38, -3.4e38)
WIRE_KINDS = ("random", "truncated", "bad_crc", "bad_length", "bit_flip", "unknown_id")


@dataclass(frozen=True, slots=True)
class Case:
    """One fuzz datagram and whether the receiver must refuse (and count) it."""

    kind: str
    data: bytes
    must_drop: bool
    what: str = ""  # message and field, for failure messages


@dataclass(frozen=True)
class Template:
    """A message the target acts on: ``make(rng)`` a valid one; ``used`` the fields whose
    hostile value must be refused; ``enum(rng)`` an out-of-range variant (or None) and
    whether it must be refused."""

    make: Callable[[random.Random], Any]
    used: frozenset[str] = frozenset()
    enum: Callable[[random.Random], tuple[Any, bool]] | None = None


@dataclass
class Fuzzer:
    """Cases from ``seed`` for a receiver speaking dialect module ``d``."""

    d: Any
    templates: Sequence[Template]
    seed: int = 0
    sysid: int = 245
    compid: int = 190
    v1_share: float = 0.5  # share of frames packed as MAVLink 1
    weights: dict[str, float] = field(default_factory=lambda: {
        "random": 1, "truncated": 1, "bad_crc": 1, "bad_length": 1, "bit_flip": 1,
        "unknown_id": 1, "hostile": 4, "enum": 1, "benign": 0.5})

    def __post_init__(self) -> None:
        self.rng = random.Random(self.seed)
        self.mav = self.d.MAVLink(None, self.sysid, self.compid)
        self._kinds = list(self.weights)
        self._w = [self.weights[k] for k in self._kinds]
        self._has_v2 = hasattr(self.d, "PROTOCOL_MARKER_V2") and \
            getattr(self.d, "WIRE_PROTOCOL_VERSION", "2.0") != "1.0"

    def cases(self, n: int) -> list[Case]:
        return [self.case() for _ in range(n)]

    def case(self) -> Case:
        kind = self.rng.choices(self._kinds, self._w)[0]
        return getattr(self, f"_{kind}")()

    # -- frames -------------------------------------------------------------------------
    def pack(self, msg: Any) -> bytes:
        """``msg`` as MAVLink 1 or 2; from ``msg.fuzz_src`` (sysid, compid) if it has one."""
        v1 = not self._has_v2 or self.rng.random() < self.v1_share
        src = getattr(msg, "fuzz_src", None)
        mav = self.mav if src is None else self.d.MAVLink(None, *src)
        return bytes(msg.pack(mav, force_mavlink1=v1))

    def _valid_frame(self) -> bytes:
        return self.pack(self.rng.choice(self.templates).make(self.rng))

    def _random(self) -> Case:
        n = self.rng.randint(1, 300)
        data = bytes(self.rng.getrandbits(8) for _ in range(n))
        if self.rng.random() < 0.5:  # start like a frame, so the parser reads further
            data = bytes([self.rng.choice((0xFE, 0xFD))]) + data
        return Case("random", data, True)

    def _truncated(self) -> Case:
        frame = self._valid_frame()
        return Case("truncated", frame[: self.rng.randint(1, len(frame) - 1)], True)

    def _bad_crc(self) -> Case:
        frame = bytearray(self._valid_frame())
        frame[-1 - self.rng.randint(0, 1)] ^= self.rng.randint(1, 255)
        return Case("bad_crc", bytes(frame), True)

    def _bad_length(self) -> Case:
        frame = bytearray(self._valid_frame())
        frame[1] = (frame[1] + self.rng.choice((-3, -2, -1, 1, 2, 7, 100))) % 256
        return Case("bad_length", bytes(frame), True)

    def _bit_flip(self) -> Case:
        frame = bytearray(self._valid_frame())
        i = self.rng.randrange(len(frame))
        frame[i] ^= 1 << self.rng.randrange(8)
        return Case("bit_flip", bytes(frame), True)

    def _unknown_id(self) -> Case:
        """A frame with a correct-looking CRC and a message id the dialect lacks."""
        known = set(getattr(self.d, "mavlink_map", {}))
        v2 = self._has_v2 and self.rng.random() >= self.v1_share
        while True:
            msg_id = self.rng.randrange(1 << 24 if v2 else 256)
            if msg_id not in known:
                break
        payload = bytes(self.rng.getrandbits(8) for _ in range(self.rng.randint(1, 40)))
        if v2:
            hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, self.sysid,
                              self.compid, msg_id & 0xFFFF, msg_id >> 16)
        else:
            hdr = struct.pack("<BBBBBB", 0xFE, len(payload), 0, self.sysid, self.compid, msg_id)
        crc = self.d.x25crc(hdr[1:] + payload + bytes([self.rng.getrandbits(8)])).crc
        return Case("unknown_id", hdr + payload + struct.pack("<H", crc), True)

    # -- valid frames with hostile content ----------------------------------------------
    def _hostile(self) -> Case:
        tpl = self.rng.choice(self.templates)
        msg = tpl.make(self.rng)
        floats = [(i, n) for i, (n, t) in enumerate(zip(msg.fieldnames, msg.fieldtypes,
                                                        strict=True)) if t in ("float", "double")]
        if not floats:
            return Case("benign", self.pack(msg), False, msg.get_type())
        i, name = self.rng.choice(floats)
        value = self.rng.choice(HOSTILE_FLOATS)
        current = getattr(msg, name)
        if isinstance(current, list):  # an array field: one element hostile
            j = self.rng.randrange(len(current))
            current = list(current)
            current[j] = value
            setattr(msg, name, current)
            label = f"{name}[{j}]"
            used = label in tpl.used or name in tpl.used
        else:
            setattr(msg, name, value)
            label, used = name, name in tpl.used
        if math.isnan(value) and msg.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
            used = False  # MAVLink: a NaN command parameter means "unset / use the default"
        return Case("hostile", self.pack(msg), used, f"{msg.get_type()}.{label}={value!r}")

    def _enum(self) -> Case:
        tpls = [t for t in self.templates if t.enum is not None]
        if not tpls:
            return self._hostile()
        tpl = self.rng.choice(tpls)
        assert tpl.enum is not None
        msg, must = tpl.enum(self.rng)
        return Case("enum", self.pack(msg), must, msg.get_type())

    def _benign(self) -> Case:
        msg = self.rng.choice(self.templates).make(self.rng)
        return Case("benign", self.pack(msg), False, msg.get_type())


# -- sending ----------------------------------------------------------------------------------


class RawSocket(asyncio.DatagramProtocol):
    """An asyncio UDP socket that sends raw bytes and collects what comes back."""

    def __init__(self) -> None:
        self.transport: asyncio.DatagramTransport | None = None
        self.received: list[bytes] = []

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.received.append(data)

    def error_received(self, exc: Exception) -> None:
        return None

    def sendto(self, data: bytes, addr: tuple[str, int]) -> None:
        assert self.transport is not None
        self.transport.sendto(data, addr)

    @property
    def port(self) -> int:
        assert self.transport is not None
        return int(self.transport.get_extra_info("sockname")[1])

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()


async def raw_socket(port: int = 0) -> RawSocket:
    loop = asyncio.get_running_loop()
    sock = RawSocket()
    await loop.create_datagram_endpoint(lambda: sock, local_addr=("127.0.0.1", port))
    return sock


@dataclass
class Tally:
    """What one fuzz run did: datagrams sent by kind, and how the receiver took them."""

    sent: Counter[str] = field(default_factory=Counter)
    dropped: Counter[str] = field(default_factory=Counter)  # a drop counter moved
    accepted: Counter[str] = field(default_factory=Counter)  # no drop counter moved
    missed: list[Case] = field(default_factory=list)  # must_drop, yet nothing counted it

    def line(self) -> str:
        kinds = sorted(self.sent)
        return " ".join(f"{k}={self.sent[k]}/{self.dropped[k]}/{self.accepted[k]}"
                        for k in kinds) + " (sent/dropped/accepted)"


async def send_paced(
    cases: Sequence[Case], send: Callable[[bytes], None], seen: Callable[[], int],
    drops: Callable[[], int], *, check: Callable[[Case], None] | None = None,
    keepalive: Callable[[], bytes] | None = None, keepalive_s: float = 0.05,
    clock: Callable[[], float] | None = None, timeout_s: float = 10.0,
) -> Tally:
    """Send each case, wait until ``seen()`` (the receiver's datagram count) moves, and
    attribute the change of ``drops()`` to it; ``check(case)`` runs after each. Every
    ``keepalive_s`` of ``clock()`` (the receiver's vehicle time; default the wall clock) a
    ``keepalive()`` datagram goes first (not tallied)."""
    tally = Tally()
    loop = asyncio.get_running_loop()
    now = clock or loop.time
    t_keep = -math.inf

    async def one(data: bytes) -> None:
        n0 = seen()
        send(data)
        t_end = loop.time() + timeout_s
        while seen() == n0:
            if loop.time() > t_end:
                raise TimeoutError(f"receiver did not see datagram {tally.sent.total()}")
            await asyncio.sleep(0)

    for case in cases:
        if keepalive is not None and now() - t_keep >= keepalive_s:
            t_keep = now()
            await one(keepalive())
        before = drops()
        await one(case.data)
        tally.sent[case.kind] += 1
        if drops() > before:
            tally.dropped[case.kind] += 1
        else:
            tally.accepted[case.kind] += 1
            if case.must_drop:
                tally.missed.append(case)
        if check is not None:
            check(case)
    return tally


async def flood(send: Callable[[bytes], None], data: Sequence[bytes], *,
                burst: int = 500) -> int:
    """Send ``data`` in bursts of ``burst`` without waiting for the receiver; the count."""
    for i, d in enumerate(data):
        send(d)
        if (i + 1) % burst == 0:
            await asyncio.sleep(0)
    return len(data)
