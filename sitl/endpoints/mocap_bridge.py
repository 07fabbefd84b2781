"""Motion-capture / pad feed for the real ROSflight firmware SIL (rf_sil), over UDP.

The lab's setup in the paper: a motion-capture system tracks the vehicle and the (towed) pad
and a bridge hands both to the companion. Here rf_sil's ground-truth datagrams
(``T t x y z vx vy vz qw qx qy qz``, NED, 100 Hz, on ``truth_bind``) stand in for the
tracker. Each frame, with the noise of :class:`~sitl.world.sensors.SensorConfig`
(``mocap_pos_noise_m``, ``mocap_vel_noise_mps``), its latency (``latency_s``) and
dropouts (``dropout_prob``), becomes

* the vehicle's LOCAL_POSITION_NED, and
* the pad centre from :class:`~sitl.world.pad.PadTrack` (static, line or waypoints, timed
  from :meth:`MocapBridge.start_pad`) as LANDING_TARGET in MAV_FRAME_LOCAL_NED,

sent (MAVLink 2, common dialect, system ``system_id``) to ``mocap_url`` — the link's mocap
port. From the noiseless truth it also keeps the **outcome record**: a touchdown (height at
most ``landed_height_m`` after having been above ``airborne_height_m``) is scored against the
pad with :func:`~sitl.world.pad.landing_outcome` and appended to :attr:`outcomes`.
rf_sil's world has no pad geometry: the pad is a flat marker (``height_m`` 0).
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from aerolearn.core.config import check_range
from aerolearn.core.types import LandingOutcome
from aerolearn.links.mavlink_target import MAV_FRAME_LOCAL_NED, UdpMavlink, parse_udp_url
from sitl.world.pad import PadConfig, PadTrack, landing_outcome
from sitl.world.sensors import NormalStream, SensorConfig


def _flat_pad() -> PadConfig:
    return PadConfig(height_m=0.0)


@dataclass(frozen=True)
class MocapBridgeConfig:
    """Where truth comes from and mocap goes to, the pad, and the tracker's imperfections."""

    truth_bind: str = "127.0.0.1:16541"
    mocap_url: str = "udpout:127.0.0.1:14530"
    allow_remote: bool = False
    system_id: int = 42
    pad: PadConfig = field(default_factory=_flat_pad)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    latency_s: float = 0.01
    dropout_prob: float = 0.0
    airborne_height_m: float = 0.3
    landed_height_m: float = 0.16  # rf_sil's quad rests with its CG at 0.12 m
    seed: int = 0

    def __post_init__(self) -> None:
        parse_udp_url(f"udpin:{self.truth_bind}", key="truth_bind",
                      allow_remote=self.allow_remote)
        parse_udp_url(self.mocap_url, key="mocap_url", allow_remote=self.allow_remote)
        check_range("system_id", self.system_id, 1, 254)
        check_range("latency_s", self.latency_s, 0.0, 1.0)
        check_range("dropout_prob", self.dropout_prob, 0.0, 1.0)
        check_range("landed_height_m", self.landed_height_m, 0.0, self.airborne_height_m)


@dataclass(frozen=True, slots=True)
class Truth:
    """One rf_sil truth frame (NED)."""

    t_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_mps: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]

    @property
    def height_m(self) -> float:
        return -self.pos_ned_m[2]


def parse_truth(data: bytes) -> Truth | None:
    """``T t x y z vx vy vz qw qx qy qz`` → :class:`Truth`; None for anything else."""
    parts = data.split()
    if len(parts) != 12 or parts[0] != b"T":
        return None
    try:
        v = [float(p) for p in parts[1:]]
    except ValueError:
        return None
    if not all(math.isfinite(x) for x in v):
        return None
    return Truth(v[0], (v[1], v[2], v[3]), (v[4], v[5], v[6]), (v[7], v[8], v[9], v[10]))


class MocapBridge(asyncio.DatagramProtocol):
    """Truth datagrams in, mocap + pad out, outcomes recorded; ``open()`` / ``close()``."""

    def __init__(self, cfg: MocapBridgeConfig) -> None:
        from pymavlink.dialects.v20 import common as mavlink2

        self.cfg, self.m2 = cfg, mavlink2
        self.track = PadTrack(cfg.pad)
        self.noise = NormalStream(np.random.default_rng(cfg.seed))
        url = parse_udp_url(cfg.mocap_url, key="mocap_url", allow_remote=cfg.allow_remote)
        self.out = UdpMavlink(mavlink2.MAVLink(None, cfg.system_id, 1), url, lambda m: None)
        self.latest: Truth | None = None
        self.outcomes: list[LandingOutcome] = []
        self.frames = self.dropped = self.malformed = 0
        self._t_pad0: float | None = None
        self._airborne_since: float | None = None
        self._transport: asyncio.DatagramTransport | None = None

    async def open(self) -> None:
        await self.out.open()
        host, port = self.cfg.truth_bind.rsplit(":", 1)
        loop = asyncio.get_running_loop()
        self._transport, _ = await loop.create_datagram_endpoint(
            lambda: self, local_addr=(host, int(port)))

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        self.out.close()

    def start_pad(self) -> None:
        """Start the pad's motion (time zero of its track) at the newest truth frame."""
        self._t_pad0 = self.latest.t_s if self.latest is not None else None

    def pad_ne(self, t_s: float) -> tuple[float, float]:
        """Pad centre (north, east) at truth time ``t_s``."""
        t0 = t_s if self._t_pad0 is None else self._t_pad0
        n, e, _, _ = self.track.state(max(0.0, t_s - t0))
        return n, e

    # -- truth in -----------------------------------------------------------------------
    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        truth = parse_truth(data)
        if truth is None:
            self.malformed += 1
            return
        self.latest, self.frames = truth, self.frames + 1
        self._score(truth)
        noise = self.noise.take(6)
        if self.noise.uniform() < self.cfg.dropout_prob:
            self.dropped += 1
            return
        frame = self._measure(truth, noise)
        if self.cfg.latency_s > 0.0:
            asyncio.get_running_loop().call_later(self.cfg.latency_s, self._send, *frame)
        else:
            self._send(*frame)

    def _measure(self, truth: Truth, noise: list[float]) -> tuple[Any, ...]:
        sp, sv = self.cfg.sensors.mocap_pos_noise_m, self.cfg.sensors.mocap_vel_noise_mps
        pos = tuple(p + sp * n for p, n in zip(truth.pos_ned_m, noise[:3], strict=True))
        vel = tuple(v + sv * n for v, n in zip(truth.vel_ned_mps, noise[3:], strict=True))
        return truth.t_s, pos, vel, self.pad_ne(truth.t_s)

    def _send(self, t_s: float, pos: tuple[float, ...], vel: tuple[float, ...],
              pad: tuple[float, float]) -> None:
        m2, ms = self.m2, int(t_s * 1000) & 0xFFFFFFFF
        self.out.send(m2.MAVLink_local_position_ned_message(ms, *pos, *vel))
        self.out.send(m2.MAVLink_landing_target_message(
            int(t_s * 1e6), 0, MAV_FRAME_LOCAL_NED, 0.0, 0.0, 0.0, 0.0, 0.0, pad[0], pad[1],
            -self.cfg.pad.height_m, [1.0, 0.0, 0.0, 0.0],
            m2.LANDING_TARGET_TYPE_VISION_OTHER, 1))

    # -- outcome ------------------------------------------------------------------------
    def _score(self, truth: Truth) -> None:
        c, h = self.cfg, truth.height_m
        if h > c.airborne_height_m and self._airborne_since is None:
            self._airborne_since = truth.t_s
        elif h <= c.landed_height_m and self._airborne_since is not None:
            pn, pe = self.pad_ne(truth.t_s)
            rel = (truth.pos_ned_m[0] - pn, truth.pos_ned_m[1] - pe)
            speed = math.sqrt(sum(v * v for v in truth.vel_ned_mps))
            self.outcomes.append(landing_outcome(c.pad, "touchdown", rel, speed,
                                                 truth.t_s - self._airborne_since))
            self._airborne_since = None
