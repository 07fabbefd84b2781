"""The daemon end to end on the in-process SITL: safety behaviour of the tick path."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

from aerolearn.core.types import EpisodeKind, GamepadState, Source, StartPose
from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.service import EpisodeSpec
from aerolearn.daemon.settings import AppConfig, load_settings
from aerolearn.gamepads.scripted import ScriptedGamepad
from sitl.world.pad import PadConfig

START = StartPose(north_m=2.0, east_m=1.0, altitude_m=1.5, yaw_rad=0.3)


def _cfg(tmp_path: Path, max_episode_s: float = 6.0) -> AppConfig:
    cfg = load_settings("configs/sitl.toml")
    link = replace(cfg.link, sim=replace(cfg.link.sim, max_episode_s=max_episode_s))
    return replace(cfg, link=link, run=replace(cfg.run, data_dir=str(tmp_path)))


async def test_gamepad_lost_under_human_authority_holds_and_never_hands_over(
    tmp_path: Path,
) -> None:
    """Human takes over at t=1 s, the pad vanishes at t=2 s: hold + alert to the end, never
    a silent hand-over to the automatic controller."""
    live = GamepadState(t_s=0.0, forward=0.6, trigger=True)
    script = [
        (0.0, GamepadState(t_s=0.0)),
        (1.0, live),
        (2.0, GamepadState(t_s=0.0, connected=False)),
    ]
    pad = ScriptedGamepad(script=script)
    samples = []
    async with open_daemon(_cfg(tmp_path), gamepad=pad) as d:
        d.on_tick = lambda daemon, s: samples.append((s, daemon.cue))
        spec = EpisodeSpec(
            EpisodeKind.AUTONOMOUS, START, seed=1, phase="t", pad=PadConfig(), controller="pid"
        )
        stats = await d.run(lambda dd: dd.fly_episode(spec))
    assert stats.outcome is not None
    before = [s for s, _ in samples if s.t_s < 1.0]
    human = [s for s, _ in samples if 1.0 <= s.t_s < 2.0]
    after = [(s, c) for s, c in samples if s.t_s >= 2.0]
    assert before and all(s.source == Source.POLICY for s in before)  # the baseline flies
    assert human and all(s.source == Source.HUMAN for s in human)
    assert all(math.isclose(s.action[0], human[-1].action[0]) for s in human[5:])
    assert after and all(s.source == Source.FAILSAFE for s, _ in after)
    assert all(s.action == (0.0, 0.0, 0.0, 0.0) for s, _ in after)
    assert all(c.alert and c.buzzer for _, c in after[1:])


async def test_stale_pad_estimate_holds(tmp_path: Path) -> None:
    """No pad measurement at all (camera dead): the automatic controller never flies."""
    cfg = _cfg(tmp_path, max_episode_s=2.0)
    sensors = replace(cfg.link.sim.sensors, target_dropout_prob=1.0)
    cfg = replace(cfg, link=replace(cfg.link, sim=replace(cfg.link.sim, sensors=sensors)))
    samples = []
    async with open_daemon(cfg) as d:
        d.on_tick = lambda daemon, s: samples.append((s, daemon.cue))
        spec = EpisodeSpec(
            EpisodeKind.AUTONOMOUS, START, seed=1, phase="t", pad=PadConfig(), controller="pid"
        )
        await d.run(lambda dd: dd.fly_episode(spec))
    assert samples
    assert all(s.source == Source.FAILSAFE for s, _ in samples)
    assert all(c.alert for _, c in samples[1:])


async def test_flight_runs_on_a_frozen_heap_and_fifo_loop_both_undone_after(
    tmp_path: Path,
) -> None:
    """[run] gc_freeze and realtime_priority: in force on the tick, given back at exit."""
    import gc
    import os

    cfg = _cfg(tmp_path, max_episode_s=1.0)
    cfg = replace(cfg, run=replace(cfg.run, realtime_priority=5))
    seen: list[tuple[int, int]] = []
    async with open_daemon(cfg) as d:
        d.on_tick = lambda daemon, s: seen.append((gc.get_freeze_count(),
                                                   os.sched_getscheduler(0)))
        spec = EpisodeSpec(
            EpisodeKind.AUTONOMOUS, START, seed=1, phase="t", pad=PadConfig(), controller="pid"
        )
        await d.run(lambda dd: dd.fly_episode(spec))
    assert seen and all(frozen > 0 for frozen, _ in seen)
    fifo = getattr(os, "SCHED_FIFO", -1)
    reset = getattr(os, "SCHED_RESET_ON_FORK", 0)
    policies = {policy & ~reset for _, policy in seen}
    assert policies in ({fifo}, {os.SCHED_OTHER})  # FIFO where permitted (root/CAP_SYS_NICE)
    assert gc.get_freeze_count() == 0 and os.sched_getscheduler(0) == os.SCHED_OTHER
