"""A downward pad camera for PX4 SIH: its own MAVLink component, fed by SIH's ground truth.

PX4 never sends LANDING_TARGET; on a vehicle a companion's camera node does. This is that
node for a simulated world beside a real PX4 (SIH) or the project's PX4-like emulation:

* **in**: HIL_STATE_QUATERNION on the truth port (``truth_url``, udpin: SIH sends there),
  converted to local NED about the SIH home (:mod:`sitl.endpoints.sih_truth`);
* **pad**: static, line or waypoint motion (:class:`sitl.world.pad.PadTrack`), its clock
  restarted by each episode's ``begin``; ``height_m`` is the world's (0 in SIH: a marker on
  the floor);
* **camera**: frames at ``sensors.target_hz`` from the newest truth extrapolated to the
  frame time, through the in-process SITL's own camera model
  (:class:`sitl.world.sensors.TargetQueue`: range-dependent noise, dropout, latency), seeded
  per episode;
* **out**: LANDING_TARGET (``MAV_FRAME_BODY_FRD`` with the capture-time attitude, and/or
  ``MAV_FRAME_LOCAL_NED`` — the pad in the truth frame, which differs from PX4's EKF frame by
  the EKF's error) plus a 1 Hz HEARTBEAT, sent as ``system_id``/``component_id`` (default:
  the vehicle's system, MAV_COMP_ID_CAMERA) to the port the daemon's MAVSDK link listens on
  (``target_url``), where MAVSDK's MavlinkDirect plugin hands it to the link;
* **truth channel** (``control_url``, JSON over loopback UDP, :mod:`sih_channel`): the
  daemon's side subscribes, starts episodes and receives every truth sample with the pad
  and the touchdown outcome (:class:`sitl.endpoints.sih_truth.TouchdownDetector`).

    python -m sitl.endpoints.sih_camera --truth udpin:127.0.0.1:19410 \\
        --target udpout:127.0.0.1:14540 --control udpin:127.0.0.1:14591 [--sysid 1]
    aerolearn sitl camera ...   (the same)
"""

from __future__ import annotations

import argparse
import asyncio
import math
import signal
import sys
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from aerolearn.core.config import check_choice, check_range
from aerolearn.core.errors import AerolearnError, ConfigError
from aerolearn.core.types import LandingOutcome, TargetState
from aerolearn.links.mavlink_target import (
    MAV_FRAME_BODY_FRD,
    MAV_FRAME_LOCAL_NED,
    UdpMavlink,
    euler_from_quat,
    heading_to_body_frd,
    heading_to_ned,
    parse_udp_url,
)
from sitl.endpoints.sih_channel import ChannelServer, pad_from_dict
from sitl.endpoints.sih_truth import (
    GeoOrigin,
    TouchdownConfig,
    TouchdownDetector,
    VehicleTruth,
    decode_hil_state,
    extrapolate,
    world_truth,
)
from sitl.state import TruthState
from sitl.world.pad import PadConfig, PadTrack
from sitl.world.sensors import NormalStream, SensorConfig, TargetQueue

EXIT_USAGE = 2


@dataclass(frozen=True)
class PadCameraConfig:
    """Where the camera listens and sends, who it is, and its world (pad, sensor model)."""

    truth_url: str = "udpin:127.0.0.1:19410"
    target_url: str = "udpout:127.0.0.1:14540"
    control_url: str = "udpin:127.0.0.1:14591"  # "" = no truth channel
    allow_remote: bool = False
    system_id: int = 1  # the vehicle's: MAVSDK files a component under its system id
    component_id: int = 100  # MAV_COMP_ID_CAMERA
    frames: Literal["body_frd", "local_ned", "both"] = "body_frd"
    truth_timeout_s: float = 0.5  # no frames from truth older than this
    seed: int = 0
    origin: GeoOrigin = field(default_factory=GeoOrigin)
    pad: PadConfig = field(default_factory=lambda: PadConfig(height_m=0.0))
    sensors: SensorConfig = field(default_factory=SensorConfig)
    touchdown: TouchdownConfig = field(default_factory=TouchdownConfig)

    def __post_init__(self) -> None:
        for key in ("truth_url", "target_url", "control_url"):
            url = getattr(self, key)
            if url or key != "control_url":
                parse_udp_url(url, key=key, allow_remote=self.allow_remote)
        check_range("system_id", self.system_id, 1, 254)
        check_range("component_id", self.component_id, 1, 254)
        check_choice("frames", self.frames, ("body_frd", "local_ned", "both"))
        check_range("truth_timeout_s", self.truth_timeout_s, 0.05, 10.0)


@dataclass(slots=True)
class CameraCounters:
    truth: int = 0  # HIL_STATE_QUATERNION received
    frames: int = 0  # frames taken (before dropout)
    sent: int = 0  # LANDING_TARGET messages sent
    no_truth: int = 0  # frame times without fresh truth
    episodes: int = 0


class _Capture:
    """What a frame needs at delivery: the attitude and position when it was taken."""

    __slots__ = ("t_s", "roll", "pitch", "yaw", "pos")

    def __init__(self, t_s: float, roll: float, pitch: float, yaw: float,
                 pos: tuple[float, float, float]) -> None:
        self.t_s, self.roll, self.pitch, self.yaw, self.pos = t_s, roll, pitch, yaw, pos


class PadCamera:
    """The component; :meth:`run` until cancelled. ``clock`` is ``loop.time`` by default."""

    def __init__(self, cfg: PadCameraConfig) -> None:
        from pymavlink.dialects.v20 import common as mavlink2

        self.cfg = cfg
        self.counters = CameraCounters()
        self._m = mavlink2
        def url(u: str) -> Any:
            return parse_udp_url(u, allow_remote=cfg.allow_remote)

        self._truth_ep = UdpMavlink(mavlink2.MAVLink(None, cfg.system_id, cfg.component_id),
                                    url(cfg.truth_url), self._on_truth_message)
        self._out_ep = UdpMavlink(mavlink2.MAVLink(None, cfg.system_id, cfg.component_id),
                                  url(cfg.target_url), lambda msg: None)
        self.channel = ChannelServer(url(cfg.control_url), self._on_begin) \
            if cfg.control_url else None
        self.detector = TouchdownDetector(cfg.touchdown)
        self.episode = 0
        self.pad = cfg.pad
        self._t0 = 0.0
        self._vehicle: VehicleTruth | None = None
        self._captures: deque[_Capture] = deque(maxlen=64)
        self._last_sent = -math.inf
        self._reseed(cfg.seed)

    # -- episode ------------------------------------------------------------------------
    def now(self) -> float:
        return asyncio.get_running_loop().time()

    def begin(self, seed: int, pad: PadConfig | None = None, episode: int | None = None) -> None:
        """A new episode: the pad's clock restarts, fresh camera noise, touchdown re-armed.
        ``pad`` replaces the pad's motion and size; its height stays the world's."""
        self.episode = self.episode + 1 if episode is None else episode
        if pad is not None:
            self.pad = replace(pad, height_m=self.cfg.pad.height_m)
        self._t0 = self.now()
        self._track = PadTrack(self.pad)
        self._reseed(seed)
        self.detector.begin(self._t0)
        self.counters.episodes += 1

    def _on_begin(self, msg: dict[str, Any]) -> None:
        pad = pad_from_dict(msg["pad"]) if msg.get("pad") else None
        self.begin(int(msg.get("seed", 0)), pad, int(msg["episode"]))

    def _reseed(self, seed: int) -> None:
        self._track = PadTrack(self.pad)
        self._queue = TargetQueue(self.cfg.sensors,
                                  NormalStream(np.random.default_rng([seed, 0x70AD])))
        self._captures.clear()

    def pad_state(self, t_s: float) -> tuple[float, float, float, float]:
        return self._track.state(t_s - self._t0)

    # -- truth --------------------------------------------------------------------------
    def latest_truth(self, t_s: float | None = None) -> TruthState | None:
        """The world now (or at ``t_s``): vehicle extrapolated from the newest sample."""
        v = self._vehicle
        if v is None:
            return None
        t = self.now() if t_s is None else t_s
        if t - v.t_s > self.cfg.truth_timeout_s:
            return None
        v = extrapolate(v, t)
        return world_truth(v, self.pad, self.pad_state(v.t_s))

    @property
    def outcome(self) -> LandingOutcome | None:
        return self.detector.outcome

    def _on_truth_message(self, msg: Any) -> None:
        if msg.get_type() != "HIL_STATE_QUATERNION":
            return
        self.counters.truth += 1
        self._vehicle = v = decode_hil_state(msg, self.cfg.origin, self.now())
        truth = world_truth(v, self.pad, self.pad_state(v.t_s))
        self.detector.update(truth, self.pad)
        if self.channel is not None:
            self.channel.publish(self.episode, v, self.pad, self.pad_state(v.t_s),
                                 self.detector.outcome)

    # -- camera -------------------------------------------------------------------------
    def capture(self, t_s: float) -> None:
        """Take a frame at ``t_s`` (from truth extrapolated there), if truth is fresh."""
        v = self._vehicle
        if v is None or t_s - v.t_s > self.cfg.truth_timeout_s:
            self.counters.no_truth += 1
            return
        v = extrapolate(v, t_s)
        roll, pitch, yaw = euler_from_quat(v.quat_wxyz)
        pn, pe, _, _ = self.pad_state(t_s)
        self.counters.frames += 1
        self._queue.capture(t_s, v.pos_ned_m, yaw, (pn, pe, -self.pad.height_m))
        self._captures.append(_Capture(t_s, roll, pitch, yaw, v.pos_ned_m))

    def deliver(self, t_s: float) -> None:
        """Send the newest frame delivered by ``t_s`` (latency passed), once."""
        frame = self._queue.latest(t_s)
        if frame is None or frame.t_s <= self._last_sent:
            return
        self._last_sent = frame.t_s
        cap = next((c for c in reversed(self._captures) if c.t_s == frame.t_s), None)
        if cap is not None:
            for msg in self.landing_targets(frame, cap):
                self._out_ep.send(msg)
                self.counters.sent += 1

    def landing_targets(self, frame: TargetState, cap: _Capture) -> list[Any]:
        """LANDING_TARGET message(s) of one frame in the configured frame(s)."""
        m, out = self._m, []
        rel = frame.pad_rel_heading_m
        t_us = int(frame.t_s * 1e6)
        if self.cfg.frames in ("body_frd", "both"):
            x, y, z = heading_to_body_frd(rel, cap.roll, cap.pitch)
            dist = math.sqrt(x * x + y * y + z * z)
            out.append(self._out_ep.mav.landing_target_encode(
                t_us, 0, MAV_FRAME_BODY_FRD, math.atan2(y, z), math.atan2(x, z), dist,
                0.0, 0.0, x, y, z, (1.0, 0.0, 0.0, 0.0), m.LANDING_TARGET_TYPE_VISION_OTHER, 1))
        if self.cfg.frames in ("local_ned", "both"):
            dn, de, dd = heading_to_ned(rel, cap.yaw)
            p = cap.pos
            out.append(self._out_ep.mav.landing_target_encode(
                t_us, 0, MAV_FRAME_LOCAL_NED, 0.0, 0.0, math.sqrt(dn * dn + de * de + dd * dd),
                0.0, 0.0, p[0] + dn, p[1] + de, p[2] + dd, (1.0, 0.0, 0.0, 0.0),
                m.LANDING_TARGET_TYPE_VISION_OTHER, 1))
        return out

    # -- lifecycle ----------------------------------------------------------------------
    async def run(self) -> None:
        """Open the endpoints; frames at ``target_hz``, heartbeat at 1 Hz, until cancelled."""
        endpoints: list[Any] = [self._truth_ep, self._out_ep]
        if self.channel is not None:
            endpoints.append(self.channel)
        try:
            for ep in endpoints:
                await ep.open()
            self._t0 = self.now()
            await self._frames()
        finally:
            for ep in endpoints:
                ep.close()

    async def _frames(self) -> None:
        loop = asyncio.get_running_loop()
        period, lat = 1.0 / self.cfg.sensors.target_hz, self.cfg.sensors.target_latency_s
        t_next, t_beat = self.now(), 0.0
        while True:
            t = self.now()
            if t >= t_next:
                self.capture(t_next)
                loop.call_at(t_next + lat + 1e-4, self.deliver, t_next + lat + 1e-4)
                t_next = max(t_next + period, t - period)
            if t >= t_beat:
                self._out_ep.send(self._out_ep.mav.heartbeat_encode(
                    self._m.MAV_TYPE_CAMERA, self._m.MAV_AUTOPILOT_INVALID, 0, 0,
                    self._m.MAV_STATE_ACTIVE))
                t_beat = t + 1.0
            await asyncio.sleep(max(0.0, t_next - self.now()))


# -- command line -------------------------------------------------------------------------

def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="aerolearn sitl camera", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--truth", default="udpin:127.0.0.1:19410", help="SIH truth port URL")
    p.add_argument("--target", default="udpout:127.0.0.1:14540",
                   help="where LANDING_TARGET goes: the daemon's MAVSDK port")
    p.add_argument("--control", default="udpin:127.0.0.1:14591",
                   help="truth channel for the daemon (JSON), or none")
    p.add_argument("--sysid", type=int, default=1, help="MAVLink system id (the vehicle's)")
    p.add_argument("--compid", type=int, default=100, help="MAVLink component id")
    p.add_argument("--frames", default="body_frd", help="body_frd | local_ned | both")
    p.add_argument("--pad-height", type=float, default=0.0, help="pad top above the floor, m")
    p.add_argument("--gear-depth", type=float, default=0.0,
                   help="CG height of the vehicle at rest, m (SIH: 0)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--allow-remote", action="store_true")
    p.add_argument("--duration", type=float, default=0.0, help="stop after this many s")
    return p


_OPTION = {"truth_url": "--truth", "target_url": "--target", "control_url": "--control",
           "system_id": "--sysid", "component_id": "--compid", "frames": "--frames",
           "height_m": "--pad-height", "gear_depth_m": "--gear-depth"}


def build(args: argparse.Namespace) -> PadCamera:
    return PadCamera(PadCameraConfig(
        truth_url=args.truth, target_url=args.target,
        control_url="" if args.control in ("", "none") else args.control,
        allow_remote=args.allow_remote, system_id=args.sysid, component_id=args.compid,
        frames=args.frames, seed=args.seed, pad=PadConfig(height_m=args.pad_height),
        touchdown=TouchdownConfig(gear_depth_m=args.gear_depth)))


async def serve(camera: PadCamera, duration_s: float = 0.0) -> None:
    """Run until SIGINT/SIGTERM or ``duration_s``."""
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    task = asyncio.create_task(camera.run(), name="pad-camera")
    try:
        async with asyncio.timeout(duration_s if duration_s > 0 else None):
            done, _ = await asyncio.wait({task, asyncio.ensure_future(stop.wait())},
                                         return_when=asyncio.FIRST_COMPLETED)
            if task in done:
                task.result()
    except TimeoutError:
        pass
    finally:
        task.cancel()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        camera = build(args)
    except ConfigError as exc:
        print(f"aerolearn sitl camera: [{_OPTION.get(exc.key, exc.key)}] {exc.detail}",
              file=sys.stderr)
        return EXIT_USAGE
    c = camera.cfg
    print(f"aerolearn sitl camera: truth {c.truth_url} -> LANDING_TARGET ({c.frames}) "
          f"{c.target_url} as {c.system_id}/{c.component_id}; truth channel "
          f"{c.control_url or 'none'}", flush=True)
    try:
        asyncio.run(serve(camera, args.duration))
    except AerolearnError as exc:
        print(f"aerolearn sitl camera: {exc}", file=sys.stderr)
        return EXIT_USAGE
    k = camera.counters
    print(f"aerolearn sitl camera: {k.truth} truth samples, {k.frames} frames, {k.sent} sent, "
          f"{k.episodes} episodes", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
