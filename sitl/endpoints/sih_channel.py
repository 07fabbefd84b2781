"""The pad camera's truth channel: JSON datagrams on loopback UDP, both ends.

Why a channel at all: the simulated world (pad, truth, touchdown) lives in the camera
process beside PX4; the daemon needs it for two things a real vehicle does not have — the
simulated pilot watching the vehicle, and the landing outcome for the record. One small
datagram per truth sample (25 Hz from SIH) carries both; nothing else is shared.

Protocol (one JSON object per datagram):

* daemon → camera ``{"op": "hello"}`` — subscribe (re-sent every second; a subscriber
  silent for 5 s is dropped);
* daemon → camera ``{"op": "begin", "session": S, "episode": K, "seed": N, "pad": {...}}``
  — an episode starts now (re-sent until a truth datagram carries ``S``/``K``; the camera
  acts on each (S, K) once);
* camera → daemon ``{"type": "truth", "session": S, "episode": K, "pos": [...], "vel":
  [...], "quat": [...], "omega": [...], "pad": [n, e, vn, ve], "pad_cfg": {...},
  "outcome": {...} | null}`` — the newest vehicle truth (local NED), the pad, and the
  episode's touchdown outcome once there is one.

:class:`ChannelServer` is the camera's end, :class:`PadTruthClient` the daemon's: it stamps
each sample with the daemon's clock on arrival and extrapolates it to the tick.
"""

from __future__ import annotations

import asyncio
import json
import math
import secrets
import time
from collections.abc import Callable
from dataclasses import asdict, fields
from typing import Any

from aerolearn.core.clock import Clock
from aerolearn.core.errors import LinkError
from aerolearn.core.types import LandingOutcome
from aerolearn.links.mavlink_target import UdpUrl
from sitl.endpoints.sih_truth import VehicleTruth, extrapolate, world_truth
from sitl.state import TruthState
from sitl.world.pad import PadConfig

SUBSCRIBER_TTL_S = 5.0
HELLO_PERIOD_S = 1.0
_PAD_FIELDS = {f.name for f in fields(PadConfig)}


def pad_to_dict(pad: PadConfig) -> dict[str, Any]:
    return asdict(pad)


def pad_from_dict(d: dict[str, Any]) -> PadConfig:
    """A PadConfig from its JSON form (lists back to tuples; unknown keys refused)."""
    unknown = set(d) - _PAD_FIELDS
    if unknown:
        raise ValueError(f"unknown pad keys {sorted(unknown)}")
    kw = dict(d)
    if "start_ne_m" in kw:
        kw["start_ne_m"] = tuple(kw["start_ne_m"])
    if "waypoints_ne_m" in kw:
        kw["waypoints_ne_m"] = tuple(tuple(w) for w in kw["waypoints_ne_m"])
    return PadConfig(**kw)


class _Datagrams(asyncio.DatagramProtocol):
    def __init__(self, on_json: Callable[[dict[str, Any], tuple[str, int]], None]) -> None:
        self.on_json = on_json
        self.transport: asyncio.DatagramTransport | None = None
        self.bad = 0

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            msg = json.loads(data)
            if not isinstance(msg, dict):
                raise ValueError("not an object")
            self.on_json(msg, addr)
        except (ValueError, KeyError, TypeError):
            self.bad += 1

    def error_received(self, exc: Exception) -> None:
        return None

    def send(self, msg: dict[str, Any], addr: tuple[str, int]) -> None:
        if self.transport is not None and not self.transport.is_closing():
            self.transport.sendto(json.dumps(msg, separators=(",", ":")).encode(), addr)


class ChannelServer:
    """The camera's end: subscribers, ``begin`` requests, truth published to all."""

    def __init__(self, url: UdpUrl, on_begin: Callable[[dict[str, Any]], None]) -> None:
        if url.mode != "udpin":
            raise LinkError("truth channel", f"the camera binds its control port: udpin, "
                            f"got {url.mode}")
        self.url = url
        self.on_begin = on_begin
        self.subscribers: dict[tuple[str, int], float] = {}
        self.session = ""
        self._proto = _Datagrams(self._on_json)
        self._done: set[tuple[str, int]] = set()

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            await loop.create_datagram_endpoint(lambda: self._proto, local_addr=self.url.addr)
        except OSError as exc:
            raise LinkError("truth channel", f"cannot bind {self.url.host}:{self.url.port}: "
                            f"{exc}") from exc

    def close(self) -> None:
        if self._proto.transport is not None:
            self._proto.transport.close()

    def _on_json(self, msg: dict[str, Any], addr: tuple[str, int]) -> None:
        self.subscribers[addr] = time.monotonic()
        if msg.get("op") == "begin":
            key = (str(msg["session"]), int(msg["episode"]))
            if key not in self._done:
                self._done.add(key)
                self.session = key[0]
                self.on_begin(msg)

    def publish(self, episode: int, v: VehicleTruth, pad: PadConfig,
                pad_state: tuple[float, float, float, float],
                outcome: LandingOutcome | None) -> None:
        now = time.monotonic()
        for addr, seen in list(self.subscribers.items()):
            if now - seen > SUBSCRIBER_TTL_S:
                del self.subscribers[addr]
        if not self.subscribers:
            return
        msg = {"type": "truth", "session": self.session, "episode": episode,
               "pos": v.pos_ned_m, "vel": v.vel_ned_mps, "quat": v.quat_wxyz,
               "omega": v.omega_frd_rad_s, "pad": pad_state, "pad_cfg": pad_to_dict(pad),
               "outcome": asdict(outcome) if outcome is not None else None}
        for addr in self.subscribers:
            self._proto.send(msg, addr)


class PadTruthClient:
    """The daemon's end: the newest world truth, episode starts, the touchdown outcome."""

    def __init__(self, url: UdpUrl, clock: Clock, *, stale_s: float = 0.5,
                 max_extrapolate_s: float = 0.2) -> None:
        self.url = url
        self.clock = clock
        self.stale_s = stale_s
        self.max_extrapolate_s = max_extrapolate_s
        self.session = secrets.token_hex(4)
        self.episode = 0
        self.samples = 0
        self._proto = _Datagrams(self._on_json)
        self._vehicle: VehicleTruth | None = None
        self._pad: PadConfig = PadConfig()
        self._pad_state = (0.0, 0.0, 0.0, 0.0)
        self._acked = 0  # newest episode the camera has confirmed
        self._outcome: LandingOutcome | None = None
        self._hello: asyncio.TimerHandle | None = None

    async def open(self, timeout_s: float = 5.0) -> None:
        """Bind, subscribe, and wait (bounded) for the first truth sample."""
        loop = asyncio.get_running_loop()
        await loop.create_datagram_endpoint(lambda: self._proto, local_addr=("127.0.0.1", 0))
        self._say_hello()
        try:
            async with asyncio.timeout(timeout_s):
                while self._vehicle is None:
                    await asyncio.sleep(0.02)
        except TimeoutError:
            self.close()
            raise LinkError("truth channel", f"no truth from the pad camera at "
                            f"{self.url.host}:{self.url.port} within {timeout_s} s") from None

    def close(self) -> None:
        if self._hello is not None:
            self._hello.cancel()
            self._hello = None
        if self._proto.transport is not None:
            self._proto.transport.close()

    def _say_hello(self) -> None:
        self._proto.send({"op": "hello"}, self.url.addr)
        self._hello = asyncio.get_running_loop().call_later(HELLO_PERIOD_S, self._say_hello)

    async def begin(self, seed: int, pad: PadConfig | None, timeout_s: float = 2.0) -> None:
        """Start an episode at the camera now (pad clock, noise seed, touchdown re-armed)."""
        self.episode += 1
        msg: dict[str, Any] = {"op": "begin", "session": self.session, "episode": self.episode,
                               "seed": seed, "pad": pad_to_dict(pad) if pad else None}
        self._outcome = None
        try:
            async with asyncio.timeout(timeout_s):
                while self._acked != self.episode:
                    self._proto.send(msg, self.url.addr)
                    await asyncio.sleep(0.1)
        except TimeoutError:
            raise LinkError("truth channel", f"the pad camera did not confirm episode "
                            f"{self.episode} within {timeout_s} s") from None

    def _on_json(self, msg: dict[str, Any], addr: tuple[str, int]) -> None:
        if msg.get("type") != "truth":
            return
        t = self.clock.now()
        self._vehicle = VehicleTruth(t, _vec3(msg["pos"]), _vec3(msg["vel"]),
                                     (*map(float, msg["quat"]),),  # type: ignore[arg-type]
                                     _vec3(msg["omega"]))
        self._pad_state = tuple(map(float, msg["pad"]))  # type: ignore[assignment]
        self._pad = pad_from_dict(msg["pad_cfg"])
        self.samples += 1
        if msg.get("session") == self.session:
            self._acked = int(msg["episode"])
            out = msg.get("outcome")
            if self._acked == self.episode and out is not None:
                self._outcome = LandingOutcome(**out)

    # -- for the daemon -----------------------------------------------------------------
    @property
    def outcome(self) -> LandingOutcome | None:
        """The touchdown of the current episode, measured from truth, once it happened."""
        return self._outcome if self._acked == self.episode else None

    def truth(self) -> TruthState | None:
        """The world at the daemon's now (vehicle and pad moved on by their velocities);
        None without a sample in the last ``stale_s``."""
        v = self._vehicle
        now = self.clock.now()
        if v is None or now - v.t_s > self.stale_s:
            return None
        dt = min(self.max_extrapolate_s, max(0.0, now - v.t_s))
        pn, pe, pvn, pve = self._pad_state
        pad = (pn + pvn * dt, pe + pve * dt, pvn, pve)
        return world_truth(extrapolate(v, now, self.max_extrapolate_s), self._pad, pad)


def _vec3(v: Any) -> tuple[float, float, float]:
    x, y, z = (float(c) for c in v)
    if not all(math.isfinite(c) for c in (x, y, z)):
        raise ValueError("non-finite")
    return (x, y, z)
