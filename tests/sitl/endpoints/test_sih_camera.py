"""The pad camera component beside a PX4-like autopilot: truth in, LANDING_TARGET out.

Pure parts first (geodesy as SIH encodes it, the touchdown detector), then the component
over UDP loopback against the project's PX4-like emulation with an SIH-like truth port
(:mod:`sitl.endpoints.truth_port`): the real MAVSDK link receives the camera's
LANDING_TARGET through MavlinkDirect, and a MavlinkTargetSource its LOCAL_NED frames; both
must match the simulator's truth within the camera's noise model.
"""

from __future__ import annotations

import asyncio
import math
import statistics
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as m

from aerolearn.core.clock import RealClock
from aerolearn.core.types import StartPose
from aerolearn.links.mavlink_target import (
    MavlinkTargetConfig,
    MavlinkTargetSource,
    VehiclePose,
    body_frd_to_heading,
    euler_from_quat,
    heading_to_body_frd,
)
from aerolearn.links.mavsdk_link import MavsdkLink, MavsdkLinkConfig
from sitl.endpoints.cli import main as sitl_main
from sitl.endpoints.mavlink_vehicle import MavlinkVehicle, MavlinkVehicleConfig
from sitl.endpoints.px4_emulation import LogicConfig
from sitl.endpoints.sih_camera import PadCamera, PadCameraConfig
from sitl.endpoints.sih_truth import (
    GeoOrigin,
    TouchdownConfig,
    TouchdownDetector,
    VehicleTruth,
    decode_hil_state,
    encode_hil_state,
    geodetic_to_ned,
    ned_to_geodetic,
    world_truth,
)
from sitl.endpoints.truth_port import TruthPort
from sitl.sim import SimConfig, Simulator
from sitl.world.pad import PadConfig
from sitl.world.sensors import SensorConfig

ORIGIN = GeoOrigin()
SITL_PAD = PadConfig(height_m=0.1)  # the emulation's simulator has a 10 cm pad box
SITL_GEAR = TouchdownConfig(gear_depth_m=0.12)  # its CG rests 12 cm above the surface


# -- pure ---------------------------------------------------------------------------------

@pytest.mark.parametrize("ned", [(0.0, 0.0, 0.0), (3.2, -1.7, -2.4), (-9.5, 8.0, 0.3)])
def test_geodesy_round_trip_and_degE7_quantisation(ned: tuple[float, float, float]) -> None:
    lat, lon, alt = ned_to_geodetic(ORIGIN, ned)
    back = geodetic_to_ned(ORIGIN, lat, lon, alt)
    assert math.dist(back, ned) < 1e-6
    mav = m.MAVLink(None, 1, 1)
    q = (math.cos(0.4), 0.0, 0.0, math.sin(0.4))  # yaw 0.8 rad
    msg = encode_hil_state(mav, ORIGIN, ned, (0.5, -0.25, 0.1), q, (0.0, 0.0, 0.1))
    v = decode_hil_state(m.MAVLink(None, 2, 1).decode(bytearray(msg.pack(mav))), ORIGIN, 1.0)
    assert abs(v.pos_ned_m[0] - ned[0]) < 0.006 and abs(v.pos_ned_m[1] - ned[1]) < 0.004
    assert abs(v.pos_ned_m[2] - ned[2]) < 0.001
    assert v.vel_ned_mps == pytest.approx((0.5, -0.25, 0.1))
    assert euler_from_quat(v.quat_wxyz)[2] == pytest.approx(0.8, abs=1e-6)


def test_a_sih_rest_sample_is_the_home_on_the_floor() -> None:
    """As measured on ../shared/px4-sitl at rest: (-1, 0, 0, 0), lat/lon a hair off home."""
    msg = m.MAVLink_hil_state_quaternion_message(
        0, [-1.0, 0.0, 6.4e-9, 2.8e-9], 0, 0, 0, 473977432, 85455942, 489399, 0, 0, 0,
        0, 0, 0, 0, 0)
    v = decode_hil_state(msg, ORIGIN, 0.0)
    assert v.quat_wxyz[0] == 1.0 and abs(euler_from_quat(v.quat_wxyz)[2]) < 1e-6
    assert math.hypot(*v.pos_ned_m[:2]) < 0.2 and abs(v.pos_ned_m[2]) < 0.002


def _sample(t: float, n: float, e: float, h: float, vd: float) -> Any:
    v = VehicleTruth(t, (n, e, -h), (0.1, 0.0, vd), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    return world_truth(v, PadConfig(height_m=0.0), (0.0, 0.0, 0.0, 0.0))


def test_touchdown_is_the_first_contact_after_being_airborne() -> None:
    det = TouchdownDetector(TouchdownConfig())
    det.begin(10.0)
    assert det.update(_sample(10.0, 0.2, 0.1, 0.02, 0.0), PadConfig(height_m=0.0)) is None
    assert not det.armed  # starting on the floor is no landing
    t, h = 10.0, 1.0
    out = None
    while out is None and t < 30:
        t, h = t + 0.04, h - 0.04 * 0.4
        out = det.update(_sample(t, 0.2, 0.1, h, 0.4), PadConfig(height_m=0.0))
    assert out is not None and out.reason == "touchdown" and out.landed and out.on_pad
    assert out.duration_s == pytest.approx(t - 10.0)
    assert 0.2 <= out.x_m <= 0.2 + 0.1 * 0.1 and out.y_m == pytest.approx(0.1)
    assert out.touchdown_speed_mps == pytest.approx(math.hypot(0.1, 0.4))
    assert det.update(_sample(t + 1, 5.0, 5.0, 0.0, 0.0), PadConfig(height_m=0.0)) is None
    det.begin(40.0)
    det.update(_sample(40.0, 2.0, 0.0, 1.0, 3.0), PadConfig(height_m=0.0))
    crash = det.update(_sample(40.04, 2.0, 0.0, 0.0, 3.0), PadConfig(height_m=0.0))
    assert crash is not None and crash.reason == "crash" and not crash.landed
    assert not crash.on_pad and crash.r_m == pytest.approx(2.0, abs=0.02)


def test_bad_camera_options_exit_2_naming_the_option(capsys: Any) -> None:
    assert sitl_main(["camera", "--frames", "sideways"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "[--frames]" in err[0]
    assert sitl_main(["camera", "--target", "udpout:10.0.0.9:14540"]) == 2
    assert "[--target]" in capsys.readouterr().err
    assert sitl_main(["rosflight", "--truth", "udpout:127.0.0.1:19410"]) == 2
    assert "[--truth] only the px4 vehicle" in capsys.readouterr().err


# -- the component against the emulation ----------------------------------------------------

def emulation(port: int, start: StartPose, **logic: Any) -> MavlinkVehicle:
    """The PX4-like vehicle at 1x (the camera and the truth port run on the wall clock),
    sending no LANDING_TARGET of its own: every pad frame the link sees is the camera's."""
    cfg = MavlinkVehicleConfig(mavlink_url=f"udpout:127.0.0.1:{port}", gcs_url="",
                               landing_target_rate_hz=0.0, logic=LogicConfig(**logic))
    return MavlinkVehicle(cfg, Simulator(SimConfig()), seed=21, start=start,
                          pad=PadConfig(motion="static"))


def camera(truth_port: int, target_port: int, control_port: int = 0, **kw: Any) -> PadCamera:
    return PadCamera(PadCameraConfig(
        truth_url=f"udpin:127.0.0.1:{truth_port}", target_url=f"udpout:127.0.0.1:{target_port}",
        control_url=f"udpin:127.0.0.1:{control_port}" if control_port else "",
        pad=SITL_PAD, touchdown=SITL_GEAR, **kw))


def normalised(meas: tuple[float, ...], truth: tuple[float, ...],
               sensors: SensorConfig) -> list[float]:
    """Per-axis residuals in units of the camera model's σ at that range."""
    sig = sensors.target_noise_m + sensors.target_noise_per_m * math.hypot(*truth)
    return [(a - b) / sig for a, b in zip(meas, truth, strict=True)]


async def test_mavsdk_link_receives_the_cameras_pad_within_the_noise_model(
        free_port: Any, run_vehicle: Any, run_link: Any, wait: Any, report: Any) -> None:
    port, tport = free_port(), free_port()
    vehicle = emulation(port, StartPose(1.6, -1.1, 1.4, 0.7), start_mode="air")
    cam = camera(tport, port, seed=4)
    link = MavsdkLink(MavsdkLinkConfig(url=f"udpin://127.0.0.1:{port}"), RealClock())
    residuals: list[float] = []
    async with run_vehicle(vehicle), run_vehicle(TruthPort(vehicle, f"udpout:127.0.0.1:{tport}")), \
            run_vehicle(cam), run_link(link):
        await wait(lambda: link.latest_target() is not None, 10.0, "a LANDING_TARGET")
        seen = None
        while len(residuals) < 3 * 60:
            await asyncio.sleep(0.01)
            tgt = link.latest_target()
            if tgt is None or tgt is seen:
                continue
            seen = tgt
            residuals += normalised(tgt.pad_rel_heading_m, vehicle.sim.truth().pad_rel_heading_m,
                                    cam.cfg.sensors)
        k = cam.counters
    rms = math.sqrt(statistics.fmean(r * r for r in residuals))
    bias = [statistics.fmean(residuals[i::3]) for i in range(3)]
    assert 0.6 < rms < 1.6, rms  # the model's noise is there, and nothing much beyond it
    assert all(abs(b) < 0.5 for b in bias), bias
    assert 0.85 < k.sent / k.frames <= 1.0  # 5 % dropout
    assert link.tel.dropped_targets <= 3  # only before the link had a first position
    report("pad camera: residual RMS / model sigma (MAVSDK, BODY_FRD)", rms)
    report("pad camera: sent / frames", k.sent / k.frames)


async def test_local_ned_frames_reach_a_target_source(
        free_port: Any, run_vehicle: Any, wait: Any) -> None:
    """``frames = "local_ned"``: the absolute pad position, as a mocap system would send it."""
    port, tport, lt_port = free_port(), free_port(), free_port()
    vehicle = emulation(port, StartPose(-1.2, 2.0, 1.8, -2.0), start_mode="air")
    cam = camera(tport, lt_port, frames="local_ned", seed=5)

    def pose() -> VehiclePose:
        t = vehicle.sim.truth()
        r, p, y = euler_from_quat(t.quat_wxyz)
        return VehiclePose(t.pos_ned_m, r, p, y)

    src = MavlinkTargetSource(MavlinkTargetConfig(url=f"udpin:127.0.0.1:{lt_port}",
                                                  source_system_id=1, frame="local_ned"),
                              RealClock(), pose)
    await src.open()
    residuals: list[float] = []
    try:
        async with run_vehicle(vehicle), \
                run_vehicle(TruthPort(vehicle, f"udpout:127.0.0.1:{tport}")), run_vehicle(cam):
            await wait(lambda: src.latest_target() is not None, 10.0, "a LANDING_TARGET")
            seen = None
            while len(residuals) < 3 * 40:
                await asyncio.sleep(0.01)
                tgt = src.latest_target()
                if tgt is not None and tgt is not seen:
                    seen = tgt
                    residuals += normalised(tgt.pad_rel_heading_m,
                                            vehicle.sim.truth().pad_rel_heading_m,
                                            cam.cfg.sensors)
    finally:
        src.close()
    rms = math.sqrt(statistics.fmean(r * r for r in residuals))
    assert 0.6 < rms < 1.6, rms
    assert src.rejected_frame == 0 and src.foreign == 0


# -- the component against real PX4 SIH -----------------------------------------------------

async def test_on_px4_sih_the_cameras_pad_and_the_pad_velocity_match_the_truth(
        request: Any, run_vehicle: Any, run_link: Any, wait: Any, report: Any) -> None:
    """Real PX4 (SIH), one flight (a PX4 start and take-off cost ~30 s): take off, fly to a
    start, hover; then the pad is towed past.

    1. Every LANDING_TARGET the MAVSDK link turns into a pad estimate is compared with
       SIH's truth at the frame's capture time (reception − the camera's latency), in
       units of the camera model's σ. The link levels the body-frame vector with PX4's
       roll/pitch estimate, which is off SIH's by about a degree (≈ 4 cm at 2 m: reported,
       not asserted); the assertion takes that levelling back and redoes it with the truth
       attitude, so it checks the camera and the wire, not PX4's EKF.
    2. What a ``command_frame = "pad"`` policy adds to its output: the daemon's own intake
       (its pad-velocity filter) on PX4's EKF velocity and heading and the camera's frames,
       the pad towed at 0.25 m/s on a diagonal (:func:`_towed_pad_errors`)."""
    try:
        start_px4 = request.getfixturevalue("px4_sih")  # tests/conftest.py: real PX4 SIH
    except pytest.FixtureLookupError:
        pytest.skip("needs the px4_sih fixture (tests/conftest.py) that starts PX4 SIH")
    sih = start_px4(COM_OBL_RC_ACT=4)
    cam = PadCamera(PadCameraConfig(
        truth_url=f"udpin:127.0.0.1:{sih.truth_port}",
        target_url=f"udpout:127.0.0.1:{sih.offboard_port}", control_url="",
        system_id=sih.sysid, seed=6))
    link = MavsdkLink(MavsdkLinkConfig(url=sih.url, health_timeout_s=30.0,
                                       takeoff_timeout_s=40.0, start_timeout_s=40.0),
                      RealClock())
    async with run_vehicle(cam), run_link(link):
        await wait(lambda: cam.latest_truth() is not None, 10.0, "SIH truth")
        await link.start_episode(StartPose(0.6, 0.3, 1.8, 0.4))
        try:
            residuals, raw = await _static_pad_residuals(cam, link)
            rel_err, abs_err, static_err = await _towed_pad_errors(cam, link)
        finally:
            await link.end_episode()
    rms = math.sqrt(statistics.fmean(r * r for r in residuals))
    bias = [statistics.fmean(residuals[i::3]) for i in range(3)]
    assert 0.6 < rms < 1.6, rms
    assert all(abs(b) < 0.5 for b in bias), bias
    report("pad camera on PX4 SIH: residual RMS / model sigma", rms)
    report("pad camera on PX4 SIH: as levelled by PX4's attitude, RMS / sigma",
           math.sqrt(statistics.fmean(r * r for r in raw)))
    report("pad camera on PX4 SIH: forward bias from PX4's pitch / sigma",
           statistics.fmean(raw[0::3]))
    assert len(rel_err) > 100 and all(math.isfinite(e) for e in rel_err)
    rel, static = (math.sqrt(statistics.fmean(e * e for e in errs))
                   for errs in (rel_err, static_err))
    report("pad velocity filter on PX4 SIH: relative-velocity RMS error, pad 0.25 m/s (m/s)",
           rel)
    report("pad velocity filter on PX4 SIH: vs the pad's true world velocity, RMS (m/s)",
           math.sqrt(statistics.fmean(e * e for e in abs_err)))
    report("pad velocity filter on PX4 SIH: a static-pad assumption's RMS error (m/s)", static)
    assert rel < 0.2 and rel < 0.75 * static, (rel, static)


async def _static_pad_residuals(cam: PadCamera, link: MavsdkLink
                                ) -> tuple[list[float], list[float]]:
    """80 frames on the static pad: residuals levelled with the truth attitude, and raw."""
    history: list[tuple[float, Any]] = []
    residuals: list[float] = []
    raw: list[float] = []
    lat = cam.cfg.sensors.target_latency_s
    seen = link.latest_target()
    async with asyncio.timeout(60.0):
        while len(residuals) < 3 * 80:
            await asyncio.sleep(0.005)
            now, truth = cam.now(), cam.latest_truth()
            assert truth is not None
            history.append((now, truth))
            tgt = link.latest_target()
            if tgt is None or tgt is seen or history[0][0] > now - lat - 0.01:
                continue
            seen = tgt
            t_cap = now - lat - 0.003  # polling: on average half a 5 ms period late
            ref = min(history, key=lambda h: abs(h[0] - t_cap))[1]
            roll, pitch, _ = euler_from_quat(ref.quat_wxyz)
            body = heading_to_body_frd(tgt.pad_rel_heading_m, *link.tel.att[:2])
            levelled = body_frd_to_heading(body, roll, pitch)
            residuals += normalised(levelled, ref.pad_rel_heading_m, cam.cfg.sensors)
            raw += normalised(tgt.pad_rel_heading_m, ref.pad_rel_heading_m, cam.cfg.sensors)
    return residuals, raw


async def _towed_pad_errors(cam: PadCamera, link: MavsdkLink
                            ) -> tuple[list[float], list[float], list[float]]:
    """The pad towed past at 0.25 m/s for 8 s; per tick after the filter settles (3 s):
    the error of the relative velocity (estimate − EKF velocity against the truth's pad −
    vehicle velocity), of the estimate against the pad's true velocity, and of assuming a
    static pad (estimate 0).

    PX4 SIH's EKF velocity is off the truth here by up to ~0.5 m/s (the vehicle drifts
    while PX4 reports a hover), and the estimate inherits that: it is the pad's velocity
    *in PX4's velocity frame* (camera relative velocity + EKF velocity). That is the right
    feed-forward, since PX4 tracks a setpoint in the same frame: the bias cancels in the
    motion relative to the pad, which is what the first error measures. The drift changes
    faster than the filter follows (measured RMS 7–14 cm/s over six runs), so the bound is
    20 cm/s and at most 3/4 of the static assumption's (measured 0.26–0.34 m/s)."""
    from aerolearn.daemon.telemetry import Intake

    cam.begin(seed=7, pad=PadConfig(motion="line", speed_mps=0.25, heading_rad=math.radians(30),
                                    start_ne_m=(-0.6, -0.3)))
    intake = Intake()
    rel_err: list[float] = []
    abs_err: list[float] = []
    static_err: list[float] = []
    t0 = cam.now()
    while cam.now() - t0 < 8.0:
        await asyncio.sleep(0.02)
        intake.update_vehicle(link.latest_vehicle())
        intake.update_target(link.latest_target())
        truth, v = cam.latest_truth(), intake.vehicle
        if cam.now() - t0 < 3.0 or truth is None or v is None:
            continue
        en, ee = intake.snapshot(link.clock.now()).pad_vel_ned_est_mps
        pn, pe = truth.pad_vel_ned_mps[:2]
        rn, re_ = pn - truth.vel_ned_mps[0], pe - truth.vel_ned_mps[1]  # true relative
        rel_err.append(math.hypot(en - v.vel_ned_mps[0] - rn, ee - v.vel_ned_mps[1] - re_))
        abs_err.append(math.hypot(en - pn, ee - pe))
        static_err.append(math.hypot(-v.vel_ned_mps[0] - rn, -v.vel_ned_mps[1] - re_))
    return rel_err, abs_err, static_err

class _Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def now(self) -> float:
        return self.t

    async def sleep_until(self, t_s: float) -> None:
        await asyncio.sleep(0)


async def test_truth_channel_begin_outcome_and_staleness(free_port: Any, wait: Any) -> None:
    """Both ends of the JSON channel: a begin is acted on once per (session, episode) though
    re-sent; the outcome belongs to the episode it was measured in; old truth is None."""
    from aerolearn.core.types import LandingOutcome
    from aerolearn.links.mavlink_target import parse_udp_url
    from sitl.endpoints.sih_channel import ChannelServer, PadTruthClient

    port = free_port()
    begins: list[dict[str, Any]] = []
    server = ChannelServer(parse_udp_url(f"udpin:127.0.0.1:{port}"), begins.append)
    await server.open()
    clock = _Clock()
    client = PadTruthClient(parse_udp_url(f"udpout:127.0.0.1:{port}"), clock, stale_s=0.5)
    v = VehicleTruth(0.0, (1.0, 2.0, -1.5), (0.2, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0),
                     (0.0, 0.0, 0.0))
    landed = LandingOutcome(True, True, 0.1, -0.05, 0.112, 0.3, 9.0, "touchdown", True)
    pad = PadConfig(height_m=0.0)

    async def publishing() -> None:
        while True:
            out = landed if begins and server.session == client.session else None
            server.publish(len(begins), v, pad, (0.0, 0.0, 0.0, 0.0), out)
            await asyncio.sleep(0.02)

    task = asyncio.create_task(publishing())
    try:
        opening = asyncio.create_task(client.open(timeout_s=5.0))
        await wait(lambda: bool(server.subscribers), 5.0, "the client's hello")
        await opening
        t = client.truth()
        assert t is not None and t.pos_ned_m == pytest.approx((1.0, 2.0, -1.5))
        assert t.pad_rel_heading_m == pytest.approx((-1.0, -2.0, 1.5))  # pad below, yaw 0
        assert client.outcome is None  # no episode begun by this client yet
        await client.begin(seed=3, pad=PadConfig(motion="line", speed_mps=0.2))
        assert len(begins) == 1 and begins[0]["seed"] == 3
        assert begins[0]["pad"]["motion"] == "line"
        again = {"op": "begin", "session": client.session, "episode": client.episode,
                 "seed": 3, "pad": None}
        server._on_json(again, ("127.0.0.1", 9))  # a re-sent begin: acted on once only
        assert len(begins) == 1
        await wait(lambda: client.outcome is not None, 5.0, "the outcome")
        assert client.outcome == landed
        task.cancel()
        await asyncio.sleep(0.1)
        clock.t += 0.6  # no sample since: the pilot must not see a frozen world
        assert client.truth() is None
    finally:
        task.cancel()
        client.close()
        server.close()
