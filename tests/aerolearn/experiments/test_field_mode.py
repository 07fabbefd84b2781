"""Field mode (`aerolearn fly`) driven from a real SDL virtual gamepad, in-process SITL.

The daemon reads the pad through its own pygame backend; the test moves the virtual
pad's sticks, trigger and buttons (tests/aerolearn/gamepads/virtual_gamepad.py) through
start demo → fly → touchdown → (trainer: v1) → start autonomous → trigger take-over →
release → abort → discard, then checks the dataset (what is kept, what is gone, the
source of every tick) against the authority the arbiter gave tick by tick, and that a
restart continues the dataset and the policy — and waits for a pad before arming.
"""

from __future__ import annotations

import asyncio
import importlib.util
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from aerolearn.core.types import EpisodeKind, Source
from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.arbiter import Authority
from aerolearn.daemon.field_machine import FieldConfig
from aerolearn.daemon.service import Daemon
from aerolearn.daemon.settings import AppConfig, load_settings
from aerolearn.data.dataset import episode_files, read_episode, read_episodes_jsonl
from aerolearn.experiments.field_session import FieldSession
from aerolearn.gamepads import GamepadConfig

ROOT = Path(__file__).resolve().parents[3]


def _load_virtual_gamepad() -> Any:
    name = "virtual_gamepad"
    if name not in sys.modules:
        path = ROOT / "tests" / "aerolearn" / "gamepads" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(name, path)
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    return sys.modules[name]


vg = _load_virtual_gamepad()


def field_cfg(data_dir: Path) -> AppConfig:
    """configs/sitl.toml (lockstep in-process SITL) with the pygame gamepad, field mode
    defaults and short trainings."""
    cfg = load_settings(ROOT / "configs" / "sitl.toml")
    return replace(
        cfg,
        run=replace(cfg.run, data_dir=str(data_dir)),
        gamepad=GamepadConfig(type="pygame", shape=cfg.gamepad.shape),
        trainer=replace(cfg.trainer, initial_epochs=5, intervention_epochs=5),
        fly=FieldConfig(abort="hold", wait_message_s=0.5),
    )


async def until(cond: Callable[[], Any], what: str, timeout_s: float = 60.0) -> Any:
    """Wait (wall clock, bounded) until ``cond()`` is truthy; the daemon runs meanwhile."""
    deadline = time.monotonic() + timeout_s
    while not (value := cond()):
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        await asyncio.sleep(0.001)
    return value


async def press(pad: Any, fs: FieldSession, name: str, done: Callable[[], Any],
                timeout_s: float = 60.0) -> None:
    """Press ``name`` until the session reacts (``done``), then release it."""
    pad.hold(name)
    try:
        await until(done, f"the session to react to {name}", timeout_s)
    finally:
        pad.hold(name, False)


def frames(d: Daemon) -> int:
    """Ticks recorded so far in the open episode (0 when none is open)."""
    return d.recorder.next_frame_index if d.recorder.current_episode is not None else 0


def runs(values: list[Any]) -> list[Any]:
    """Consecutive duplicates collapsed: the timeline's segments."""
    return [v for i, v in enumerate(values) if i == 0 or values[i - 1] != v]


async def operator(d: Daemon, fs: FieldSession, pad: Any, setup_s: float = 60.0) -> None:
    """The operator's sequence on the virtual pad (``setup_s``: bound on a take-off)."""
    await until(lambda: fs.state.pad_connected, "the gamepad to be seen")
    await press(pad, fs, "demo", lambda: d.recorder.current_episode is not None, setup_s)
    await until(lambda: frames(d) >= 120, "a hover under the human's sticks")
    pad.sticks(forward=0.3, up=-1.0)  # fly forward and down to the floor
    await until(lambda: len(fs.record.episodes) == 1, "the demonstration's touchdown",
                setup_s)
    pad.sticks()
    await press(pad, fs, "keep", lambda: fs.record.kept)
    await until(lambda: fs.state.has_policy, "the background trainer's first policy")

    await press(pad, fs, "autonomous", lambda: d.recorder.current_episode is not None,
                setup_s)
    await until(lambda: frames(d) >= 40, "the policy flying")
    pad.trigger(True)
    pad.sticks(up=1.0)  # the take-over: climb
    start = frames(d)
    await until(lambda: frames(d) >= start + 40, "the take-over")
    pad.trigger(False)
    pad.sticks()
    start = frames(d)
    await until(lambda: frames(d) >= start + 30, "the policy flying again")
    await press(pad, fs, "abort", lambda: len(fs.record.episodes) == 2)
    await press(pad, fs, "discard", lambda: fs.record.discarded)
    await asyncio.to_thread(d.recorder.flush, 10.0)


@pytest.mark.slow
async def test_field_mode_from_a_virtual_gamepad(tmp_path: Path) -> None:
    try:
        pad = vg.VirtualGamepad()
    except vg.VirtualPadUnavailable as exc:
        pytest.fail(f"pygame's SDL has no virtual joystick: {exc}")  # it does, here
    cfg = field_cfg(tmp_path)
    timeline: list[tuple[int, int, Authority]] = []
    pad.attach()
    try:
        async with open_daemon(cfg) as d:
            fs = FieldSession(d, cfg, out=print)  # shown if the test fails
            d.on_tick = lambda dd, s: timeline.append(
                (s.episode_index, int(s.source), dd.last_decision.authority))

            async def session(dd: Daemon) -> None:
                drive = asyncio.create_task(operator(dd, fs, pad))
                flying = asyncio.create_task(fs.run(dd))
                done, _ = await asyncio.wait({drive, flying},
                                             return_when=asyncio.FIRST_COMPLETED)
                flying.cancel()
                drive.result()  # its assertion errors, if any

            async with asyncio.timeout(240):
                await d.run(session)
    finally:
        pad.detach()

    demo, auto = fs.record.episodes
    assert (demo.spec.kind, auto.spec.kind) == (EpisodeKind.DEMONSTRATION, EpisodeKind.AUTONOMOUS)
    assert demo.outcome is not None and demo.outcome.landed  # flown to the floor by hand
    assert auto.outcome is not None and auto.outcome.reason.startswith("abort (hold): operator")
    assert auto.interventions == 1 and fs.record.discarded == [auto.index]
    assert fs.record.kept == [demo.index]  # the autonomous one was never kept
    assert [t.accepted for t in fs.record.trainings] == [True]  # nothing from the discarded
    assert d.policy.version == 1

    root = tmp_path / "dataset"
    assert list(episode_files(root)) == [demo.index]
    listed, _ = read_episodes_jsonl(root / "meta" / "episodes.jsonl")
    assert [r.episode_index for r in listed] == [demo.index]
    gone = [json.loads(x) for x in (root / "deleted" / "discarded.jsonl").read_text().splitlines()]
    assert [(g["episode_index"], g["kind"]) for g in gone] == [(auto.index, "AUTONOMOUS")]

    demo_cols = read_episode(episode_files(root)[demo.index])
    auto_cols = read_episode(root / "deleted" / gone[0]["file"])
    for cols, ep in ((demo_cols, demo), (auto_cols, auto)):  # dataset == arbiter, tick by tick
        ticks = [(s, a) for i, s, a in timeline if i == ep.index]
        assert cols.source.tolist() == [s for s, _ in ticks]
        assert len(cols) == ep.ticks
    assert set(demo_cols.source.tolist()) == {Source.HUMAN}
    assert (demo_cols.human_action[:, 2] > 0.45).sum() > 20  # the stick's descent, recorded
    auto_auth = runs([a for i, _, a in timeline if i == auto.index])
    assert auto_auth == [Authority.AUTO, Authority.HUMAN, Authority.AUTO]
    auto_src = runs(auto_cols.source.tolist())
    assert Source.HUMAN in auto_src and auto_src.count(Source.HUMAN) == 1
    human = auto_cols.source == Source.HUMAN
    assert 35 <= human.sum() <= 45  # the 40 ticks the trigger was held (± reaction)
    assert np.allclose(auto_cols.human_action[human][2:, 2], -0.5, atol=0.01)  # full climb
    h = int(np.flatnonzero(human)[0])
    assert Source.POLICY in auto_cols.source[:h].tolist()  # the policy flew before ...
    assert Source.POLICY in auto_cols.source[h + human.sum():].tolist()  # ... and after

    # The restart continues the dataset (without the discarded episode) and the policy,
    # and does not arm before a gamepad is connected.
    pad2 = vg.VirtualGamepad()
    lines: list[str] = []
    async with open_daemon(cfg) as d2:
        fs2 = FieldSession(d2, cfg, out=lambda line: (lines.append(line), print(line)))

        async def second(dd: Daemon) -> None:
            flying = asyncio.create_task(fs2.run(dd))
            try:
                await until(lambda: any("waiting for a gamepad" in x for x in lines),
                            "the no-gamepad message")
                assert dd.recorder.current_episode is None and not fs2.record.episodes
                pad2.attach()
                await press(pad2, fs2, "demo", lambda: dd.recorder.current_episode is not None)
                await until(lambda: frames(dd) >= 10, "the second session's first ticks")
                await press(pad2, fs2, "abort", lambda: fs2.record.episodes)
            finally:
                pad2.detach()
                flying.cancel()

        async with asyncio.timeout(120):
            await d2.run(second)
    assert lines[0] == (f"aerolearn fly: continuing {root}: 1 episodes, {demo.human_ticks} "
                        "human samples; flying stored policy v1")
    assert "gamepad connected" in lines
    (again,) = fs2.record.episodes
    assert again.index == auto.index + 1 and again.policy_version == 1
    assert [e.episode_index for e in d2.recorder.buffer.episodes()] == [demo.index, again.index]


@pytest.mark.slow
def test_fly_cli_on_the_sitl_config_waits_for_a_gamepad_and_stops_on_sigint(
        tmp_path: Path) -> None:
    """``aerolearn fly --config configs/sitl.toml`` with no gamepad anywhere: the SITL config
    is taken (its simulated pilot swapped for pygame, real-time pacing, both said), nothing
    arms and it says why; SIGINT ends it with exit 130, one closing line, no traceback."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "aerolearn.cli", "fly", "--config", "configs/sitl.toml",
           "--data-dir", str(tmp_path / "data")]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    timer = threading.Timer(120.0, proc.kill)  # bound: a hung daemon fails, never hangs
    timer.start()
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line.rstrip())
            if line.startswith("waiting for a gamepad"):
                proc.send_signal(signal.SIGINT)
        rc = proc.wait(30)
    finally:
        timer.cancel()
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        assert proc.stdout is not None
        proc.stdout.close()
    text = "\n".join(lines)
    assert rc == 130, text
    assert lines[0].startswith("aerolearn fly: configs/sitl.toml — link sim, data in ")
    assert "; gamepad: pygame, the config's sim_pilot has no buttons" in lines[0]
    assert "; SITL paced in real time" in lines[0]
    assert "gamepad lost" not in text  # never had one
    assert "aerolearn fly: new dataset in" in text and "no policy yet" in text
    assert any(x.startswith("waiting for a gamepad: nothing arms until one is connected")
               for x in lines)
    assert lines[-1].startswith("aerolearn fly: stopped; 0 episodes flown"), text
    assert "Traceback" not in text


def start_camera(sih: Any, control_port: int) -> subprocess.Popen[bytes]:
    """The pad camera beside PX4 SIH (as tools/run_px4.py starts it)."""
    cmd = [sys.executable, "-m", "sitl.endpoints.sih_camera",
           "--truth", f"udpin:127.0.0.1:{sih.truth_port}",
           "--target", f"udpout:127.0.0.1:{sih.offboard_port}",
           "--control", f"udpin:127.0.0.1:{control_port}", "--sysid", str(sih.sysid)]
    return subprocess.Popen(cmd, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)},
                            stdout=subprocess.DEVNULL)


@pytest.mark.slow
async def test_field_mode_on_px4_sih_from_a_virtual_gamepad(
        tmp_path: Path, px4_sih: Any, free_port: Callable[[], int]) -> None:
    """The same operator sequence against a real PX4 (SIH physics, wall time, bounded):
    take-offs, the demonstration flown to the floor by the virtual sticks (touchdown from
    the pad camera's truth), v1 trained, an autonomous episode with a trigger take-over,
    aborted to PX4's Hold in the air, discarded. Skips where ../shared/px4-sitl is absent."""
    sih = px4_sih(COM_OBL_RC_ACT=4)
    control = free_port()
    camera = start_camera(sih, control)
    cfg = load_settings(ROOT / "configs" / "px4-sih.toml")
    cfg = replace(
        cfg, run=replace(cfg.run, data_dir=str(tmp_path)),
        link=replace(cfg.link, url=sih.url),
        truth=replace(cfg.truth, url=f"udpout:127.0.0.1:{control}"),
        gamepad=GamepadConfig(type="pygame", shape=cfg.gamepad.shape),
        trainer=replace(cfg.trainer, initial_epochs=5, intervention_epochs=5),
        fly=FieldConfig(abort="hold"))
    timeline: list[tuple[int, int, Authority]] = []
    pad = vg.VirtualGamepad()
    pad.attach()
    try:
        async with open_daemon(cfg) as d:
            fs = FieldSession(d, cfg, out=print)
            d.on_tick = lambda dd, s: timeline.append(
                (s.episode_index, int(s.source), dd.last_decision.authority))

            async def session(dd: Daemon) -> None:
                flying = asyncio.create_task(fs.run(dd))
                try:
                    await operator(dd, fs, pad, setup_s=150.0)
                finally:
                    flying.cancel()

            async with asyncio.timeout(420):
                await d.run(session)
    finally:
        pad.detach()
        camera.terminate()
        camera.wait(10)
    demo, auto = fs.record.episodes
    assert demo.outcome is not None and demo.outcome.landed, demo.outcome
    assert auto.outcome is not None and auto.outcome.reason.startswith("abort (hold): operator")
    assert auto.interventions >= 1 and fs.record.discarded == [auto.index]
    assert [t.accepted for t in fs.record.trainings] == [True] and d.policy.version == 1
    root = tmp_path / "dataset"
    assert list(episode_files(root)) == [demo.index]
    (gone,) = [json.loads(x) for x in
               (root / "deleted" / "discarded.jsonl").read_text().splitlines()]
    auto_cols = read_episode(root / "deleted" / gone["file"])
    assert auto_cols.source.tolist() == [s for i, s, _ in timeline if i == auto.index]
    assert set(read_episode(episode_files(root)[demo.index]).source.tolist()) == {Source.HUMAN}
    human = auto_cols.source == Source.HUMAN
    assert 30 <= human.sum() <= 60
    auth = runs([a for i, _, a in timeline if i == auto.index])
    assert auth == [Authority.AUTO, Authority.HUMAN, Authority.AUTO], auth
