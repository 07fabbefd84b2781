"""The daemon on a real link with the pad camera beside it (configs/px4-sih.toml).

Against the project's PX4-like emulation (1x, taking off from the floor as PX4 does) with
an SIH-like truth port and the pad camera component: the composition root builds the
simulated pilot on the MAVSDK link from the camera's truth, the pilot flies a
demonstration, and the recorded outcome is the camera's touchdown from truth — checked
against the emulation's own simulator outcome.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from aerolearn.core.config import load_toml
from aerolearn.core.errors import ConfigError
from aerolearn.core.types import EpisodeKind, Source, StartPose
from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.service import EpisodeSpec
from aerolearn.daemon.settings import AppConfig, settings_from_mapping
from aerolearn.gamepads.sim_pilot import SimPilotGamepad
from aerolearn.links.truth_link import PadTruthLink
from sitl.endpoints.mavlink_vehicle import MavlinkVehicle, MavlinkVehicleConfig
from sitl.endpoints.px4_emulation import LogicConfig
from sitl.endpoints.sih_camera import PadCamera, PadCameraConfig
from sitl.endpoints.sih_truth import TouchdownConfig
from sitl.endpoints.truth_port import TruthPort
from sitl.pilot import SimulatedPilot
from sitl.sim import SimConfig, Simulator
from sitl.world.pad import PadConfig

ROOT = Path(__file__).resolve().parents[3]
STATIC = PadConfig(motion="static")


def px4_sih_cfg(data_dir: Path, link_port: int, control_port: int, **truth: Any) -> AppConfig:
    """configs/px4-sih.toml with this test's ports and bounds (a broken link fails fast)."""
    data = load_toml(ROOT / "configs" / "px4-sih.toml")
    data["link"]["url"] = f"udpin://127.0.0.1:{link_port}"
    data["truth"] = {**data["truth"], "url": f"udpout:127.0.0.1:{control_port}", **truth}
    data["run"].update(data_dir=str(data_dir), episode_setup_timeout_s=45.0,
                       max_episode_wall_s=60.0)
    return settings_from_mapping(data, source="configs/px4-sih.toml (test ports)")


def test_sim_pilot_on_a_real_link_needs_a_truth_source(tmp_path: Path) -> None:
    cfg = px4_sih_cfg(tmp_path, 15999, 15998, source="none")

    async def build() -> None:
        async with open_daemon(cfg, tmp_path):
            pass

    import asyncio

    with pytest.raises(ConfigError, match=r"gamepad\.type.*pad_camera"):
        asyncio.run(build())


def test_the_pilot_is_blind_without_fresh_truth() -> None:
    """No truth (camera silent): the pad reads as disconnected, so the arbiter holds."""
    pad = SimPilotGamepad(pilot=SimulatedPilot(), truth=lambda: None)
    pad.set_mode("demonstrate", seed=1)
    state = pad.read(3.0)
    assert not state.connected and not state.trigger and state.t_s == 3.0


async def test_daemon_flies_a_demonstration_on_the_emulation_with_the_pad_camera(
        free_port: Any, run_vehicle: Any, tmp_path: Path, report: Any) -> None:
    port, tport, cport = free_port(), free_port(), free_port()
    cfg = px4_sih_cfg(tmp_path, port, cport)
    vcfg = MavlinkVehicleConfig(mavlink_url=f"udpout:127.0.0.1:{port}", gcs_url="",
                                landing_target_rate_hz=0.0,
                                logic=LogicConfig(start_mode="ground"))
    vehicle = MavlinkVehicle(vcfg, Simulator(SimConfig()), seed=41,
                             start=StartPose(0.0, 0.0, 1.0, 0.0), pad=STATIC)
    cam = PadCamera(PadCameraConfig(
        truth_url=f"udpin:127.0.0.1:{tport}", target_url=f"udpout:127.0.0.1:{port}",
        control_url=f"udpin:127.0.0.1:{cport}", pad=PadConfig(height_m=0.1),
        touchdown=TouchdownConfig(gear_depth_m=0.12)))
    start = StartPose(1.4, -1.5, 1.3, 0.9)
    spec = EpisodeSpec(EpisodeKind.DEMONSTRATION, start, seed=43, phase="demo", pad=STATIC,
                       pilot_mode="demonstrate", controller="human")
    async with run_vehicle(vehicle), run_vehicle(TruthPort(vehicle, f"udpout:127.0.0.1:{tport}")), \
            run_vehicle(cam), open_daemon(cfg, tmp_path) as d:
        assert isinstance(d.link, PadTruthLink) and isinstance(d.gamepad, SimPilotGamepad)
        stats = await d.run(lambda dd: dd.fly_episode(spec))
    assert stats is not None and stats.outcome is not None
    truth = vehicle.logic.outcomes[-1]  # the emulation's simulator: its own touchdown
    out = stats.outcome
    assert d.link.truth_outcomes == 1 and out.reason == "touchdown" and out.landed
    assert truth is not None and truth.landed and out.on_pad == truth.on_pad
    err = float(np.hypot(out.x_m - truth.x_m, out.y_m - truth.y_m))
    assert err < 0.03  # degE7 quantisation + one truth period of motion
    assert cam.counters.episodes == 1
    errors = d.link.estimate_errors  # the emulation's estimate: truth + mocap-class noise
    assert errors.n > 100 and errors.vel_sum / errors.n < 0.1 and errors.yaw_max < 0.05
    cols = d.recorder.buffer.episode_arrays(stats.index)
    assert np.all(cols.source == int(Source.HUMAN)) and len(cols.source) > 100
    finite = np.isfinite(cols.truth_vehicle_pos_ned_m).all(axis=1)
    assert finite.mean() > 0.95  # the record carries the camera's truth
    report("pad camera session: demo landing r_m (truth)", out.r_m)
    report("pad camera session: outcome vs emulation m", err)
