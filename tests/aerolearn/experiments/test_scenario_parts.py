"""The scenario suite's parts: TOML loading and its checks, the batched camera model, the
settled / added payload and the ground-effect gain of the SITL."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from aerolearn.core.errors import ConfigError
from aerolearn.core.types import StartPose
from aerolearn.experiments.camera import CameraFleet
from aerolearn.experiments.evaluate import BatchedFleet
from aerolearn.experiments.scenarios import REPO, load_suite
from sitl.batched import BatchedSim
from sitl.physics import dynamics as D
from sitl.physics.aero import body_wrench, ground_effect_ratio
from sitl.physics.params import load_vehicle, resolve_path
from sitl.sim import PadConfig, SensorConfig, SimConfig, WindConfig

CALM = SimConfig(wind=WindConfig(mean_speed_mps=0.0, gust_std_mps=0.0,
                                 gust_std_vertical_mps=0.0))


def _suite(tmp: Path, text: str) -> Path:
    p = tmp / "s.toml"
    p.write_text(text)
    return p


def test_shipped_suites_load_and_override_the_base() -> None:
    base = SimConfig(max_episode_s=25.0)
    suite = load_suite("default", base, REPO)
    by = {s.name: s for s in suite.scenarios}
    assert len(by) >= 10 and suite.settings.starts == 30
    assert by["pad_fast_heading"].pad.speed_mps == 0.5
    assert by["pad_turning"].pad.motion == "waypoints"
    assert by["wind_gusts"].sim.wind.gust_std_mps == 0.8
    assert by["wind_gusts"].sim.wind.update_hz == base.wind.update_hz  # merged, not replaced
    assert by["camera_degraded"].sim.sensors.target_dropout_prob == 0.3
    assert by["ground_effect_strong"].sim.ground_effect_gain == 2.5
    assert by["payload_at_start"].payload.when == "at_start"
    assert by["starts_far_high"].starts.alt_min_m == 2.5
    assert all(s.sim.max_episode_s == 25.0 for s in suite.scenarios)  # the base shows through
    assert len(load_suite("smoke", base, REPO).scenarios) == 2


@pytest.mark.parametrize(("text", "key"), [
    ("[scenario.a]\nwind = { gust_sd = 1.0 }\n", "[scenario.a.wind.gust_sd]"),
    ("[scenario.b]\nspeed = 1.0\n", "[scenario.b.speed]"),
    ("[scenario.c]\npad = { motion = 'circle' }\n", "[scenario.c.pad.motion]"),
    ("[scenario.d]\nsensors = { mocap_pos_noise_m = 0.1 }\n",
     "[scenario.d.sensors.mocap_pos_noise_m]"),
    ("[scenario.e]\npayload = { mass_kg = 5.0 }\n", "[scenario.e.payload.mass_kg]"),
    ("[scenario.f]\nstarts = { r_min_m = 3.0, r_max_m = 2.0 }\n", "[scenario.f.starts.r_max_m]"),
    ("[scenario.g]\nground_effect_gain = 9.0\n", "[scenario.g.ground_effect_gain]"),
    ("[suite]\nstarts = 0\n[scenario.h]\n", "[suite.starts]"),
    ("[suite]\ncontrollers = ['pid', 'dqn']\n[scenario.i]\n", "[suite.controllers[1]]"),
    ("[suite]\n", "[scenario]"),
    ("[scenarios.j]\n", "[scenarios]"),
])
def test_bad_suites_name_the_scenario_and_key(tmp_path: Path, text: str, key: str) -> None:
    with pytest.raises(ConfigError) as exc:
        load_suite(str(_suite(tmp_path, text)), SimConfig(), REPO)
    assert str(exc.value).startswith(f"{tmp_path / 's.toml'}: {key}"), str(exc.value)


def test_an_unknown_suite_names_the_known_ones() -> None:
    with pytest.raises(ConfigError, match=r"\[--suite\] no suite 'nope'.*default.*smoke"):
        load_suite("nope", SimConfig(), REPO)


def test_fingerprint_follows_the_scenario(tmp_path: Path) -> None:
    a = load_suite(str(_suite(tmp_path, "[scenario.a]\n")), SimConfig(), REPO).scenarios[0]
    b = load_suite(str(_suite(tmp_path, "[scenario.a]\nwind = { mean_speed_mps = 1.0 }\n")),
                   SimConfig(), REPO).scenarios[0]
    assert a.fingerprint({}) == a.fingerprint({}) != b.fingerprint({})
    assert a.fingerprint({"starts_n": 3}) != a.fingerprint({"starts_n": 4})


# ---- camera -------------------------------------------------------------------------------

STARTS = [StartPose(1.0, 0.5, 1.5, 0.3), StartPose(-2.0, 1.0, 2.0, -1.0),
          StartPose(0.5, -2.5, 1.2, 2.0)]


def _camera(**sensors: float) -> CameraFleet:
    return CameraFleet(BatchedFleet(CALM, STARTS, 0, PadConfig()), SensorConfig(**sensors),
                       seed=1, stale_s=0.3)


def _hover(fleet: CameraFleet, seconds: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """(observed, truth) pad offsets per tick while holding position."""
    out = []
    for _ in range(int(seconds * 50)):
        obs = fleet.observe()
        out.append((obs.pad_rel_heading_m, fleet.inner.observe().pad_rel_heading_m))
        fleet.command(np.zeros((fleet.n, 4)))
        fleet.step(0.02)
    return out


def test_camera_noise_follows_the_range_model() -> None:
    fleet = _camera(target_noise_m=0.02, target_noise_per_m=0.01, target_dropout_prob=0.0,
                    target_latency_s=0.0)
    pairs = _hover(fleet, 20.0)
    err = np.array([o - t for o, t in pairs])  # (ticks, vehicles, 3)
    rng = np.linalg.norm(pairs[0][1], axis=1)
    sigma = 0.02 + 0.01 * rng
    measured = err.std(axis=(0, 2))  # frames repeat between 30 Hz captures: same σ
    assert measured == pytest.approx(sigma, rel=0.15)
    assert abs(err.mean()) < 0.01


def test_camera_dropouts_lose_about_their_share_of_frames() -> None:
    fleet = _camera(target_noise_m=0.01, target_dropout_prob=0.5)
    seen = np.array([o for o, _ in _hover(fleet, 4.0)])  # (ticks, vehicles, 3)
    arrivals = (np.abs(np.diff(seen, axis=0)) > 0).any(axis=2).sum(axis=0)
    assert ((arrivals > 0.3 * 120) & (arrivals < 0.7 * 120)).all(), arrivals  # of 120 frames
    assert fleet.stale_ticks.sum() < 0.05 * fleet.ticks.sum()  # rarely 9 losses in a row


def test_camera_latency_shows_the_pad_where_it_was() -> None:
    fleet = _camera(target_noise_m=0.0, target_noise_per_m=0.0, target_dropout_prob=0.0,
                    target_latency_s=0.1)
    seen, truth = [], []
    for _ in range(150):
        obs = fleet.observe()
        seen.append(obs.pad_rel_heading_m)
        truth.append(fleet.inner.observe().pad_rel_heading_m)
        fleet.command(np.tile([0.6, 0.0, 0.0, 0.0], (fleet.n, 1)))
        fleet.step(0.02)
    for k in range(100, 150):  # flying at ~0.6 m/s: 1.2 cm per tick
        assert np.linalg.norm(seen[k] - truth[k], axis=1).min() > 0.05
        lag = [np.linalg.norm(seen[k] - truth[k - j], axis=1).max() for j in range(4, 9)]
        assert min(lag) < 0.01  # a frame of 100-133 ms ago (5-6.7 ticks)


def test_a_blind_camera_holds_the_vehicles() -> None:
    fleet = _camera(target_dropout_prob=1.0)
    z0 = fleet.inner.observe().altitude_m.copy()
    for _ in range(100):  # 2 s of "descend at 0.5 m/s": held once the start frame is stale
        fleet.observe()
        fleet.command(np.tile([0.0, 0.0, 0.5, 0.0], (fleet.n, 1)))
        fleet.step(0.02)
    sunk = z0 - fleet.inner.observe().altitude_m
    assert (fleet.stale_ticks > 80).all()
    assert (sunk < 0.25).all()  # 0.3 s of descent at most, then held (2 s would sink 1 m)


# ---- payload and ground effect ------------------------------------------------------------

def _sink_m(payload: str) -> float:
    sim = BatchedSim(CALM, n=1)
    start = [StartPose(0.0, 3.0, 2.0, 0.0)]
    if payload == "settled":
        sim.reset(seed=0, starts=start, payload=(0.25, (0.0, 0.0, 0.0)))
    else:
        sim.reset(seed=0, starts=start)
        if payload == "at_start":
            sim.set_payload(0.25, (0.0, 0.0, 0.0))
    z = []
    for _ in range(100):
        sim.set_velocity_setpoints(np.zeros((1, 4)))
        sim.step(0.02)
        z.append(-sim.state[0, 2])
    return 2.0 - min(z)


def test_a_settled_payload_holds_height_an_added_one_sinks() -> None:
    assert _sink_m("none") < 0.005
    assert _sink_m("settled") < 0.01
    assert _sink_m("at_start") > 0.05


def test_ground_effect_gain_scales_the_model() -> None:
    vp = load_vehicle(resolve_path("configs/vehicle.toml"))
    r = vp.rotor_radius_m
    assert ground_effect_ratio(D.SCALAR, r, r, 1.0) == pytest.approx(16.0 / 15.0, rel=1e-12)
    assert ground_effect_ratio(D.SCALAR, r, r, 2.0) == pytest.approx(1.0 / (1 - 2 / 16))
    pad = (0.0, 5.0, 0.5, 0.1)  # elsewhere: the floor under every rotor
    thrust = {}
    for gain in (0.0, 1.0, 2.5):
        pl = D.make_plant(vp, 0.002, ground_effect_gain=gain)
        q = (1.0, 0.0, 0.0, 0.0)
        s = (0.0, 0.0, -0.15, 0.0, 0.0, 0.0, *q, 0.0, 0.0, 0.0, 500.0, 500.0, 500.0, 500.0)
        thrust[gain] = -body_wrench(D.SCALAR, pl, s, D.rotation(*q), (0.0, 0.0, 0.0), pad)[2]
    free = 4 * vp.thrust_coeff_n_s2 * 500.0**2
    assert thrust[0.0] == pytest.approx(free, rel=1e-12)
    assert free < thrust[1.0] < thrust[2.5]
    gain1 = (thrust[1.0] / free - 1.0)  # the IGE excess grows with k / (1 - k x²)
    assert thrust[2.5] / free - 1.0 > 2.4 * gain1
    assert not math.isclose(thrust[1.0], thrust[2.5])
