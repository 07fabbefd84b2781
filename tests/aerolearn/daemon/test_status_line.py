"""The session status line on a (fake) terminal, fed by a real lockstep daemon: it shows
phase n/N, episode time, authority and why, the calibrated uncertainty bar, LEDs, pad
distance, altitude, link age, gamepad, trainer and counters; a log record emitted while
it is drawn lands whole on its own line above it. Not on a terminal: plain lines only,
none per tick."""

from __future__ import annotations

import io
import logging
import math
import re
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import pytest

from aerolearn.core.console import console_for
from aerolearn.core.types import (
    CueState,
    EpisodeKind,
    GamepadState,
    HoldReason,
    Sample,
    Source,
    StartPose,
)
from aerolearn.cues.levels import CueThresholds
from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.service import Daemon, EpisodeSpec
from aerolearn.daemon.settings import load_settings
from aerolearn.daemon.status import LiveStatus, StatusView, render_status, uncertainty_bar
from aerolearn.gamepads.scripted import ScriptedGamepad
from sitl.world.pad import PadConfig

Screen = Callable[..., list[str]]
START = StartPose(north_m=2.0, east_m=1.0, altitude_m=1.5, yaw_rad=0.3)


class TTY(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_status_line_shows_every_field_and_logs_go_above_it(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, screen: Screen) -> None:
    monkeypatch.setenv("COLUMNS", "250")  # the console cuts the line at the terminal's width
    cfg = load_settings("configs/sitl.toml")
    cfg = replace(cfg, run=replace(cfg.run, data_dir=str(tmp_path)),
                  link=replace(cfg.link, sim=replace(cfg.link.sim, max_episode_s=2.0)))
    pad = ScriptedGamepad(script=[(0.0, GamepadState(t_s=0.0)),
                                  (1.0, GamepadState(t_s=0.0, connected=False))])
    tty = TTY()
    handler = logging.StreamHandler(tty)
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    root.addHandler(handler)
    live = LiveStatus(tty, rate_hz=1e9)
    lines_at: dict[str, str] = {}

    def on_tick(d: Daemon, s: Sample) -> None:
        live.on_tick(d, s)
        shown = console_for(tty).live_text()
        if s.frame_index == 20:
            lines_at["flying"] = shown
            logging.getLogger("aerolearn.test").warning("mid-line warning")
        if s.source == Source.FAILSAFE:
            lines_at["hold"] = shown

    try:
        async_spec = EpisodeSpec(EpisodeKind.AUTONOMOUS, START, seed=1, phase="rollout",
                                 pad=PadConfig(), controller="pid")

        async def go() -> None:
            async with open_daemon(cfg, gamepad=pad) as d:
                d.on_tick = on_tick
                live.set_phase("rollout", 2, 5)
                await d.run(lambda dd: dd.fly_episode(async_spec))

        import asyncio

        asyncio.run(go())
        shown = screen(tty.getvalue())
        console_for(tty).close()
        restored = handler in root.handlers
    finally:
        console_for(tty).close()
        root.removeHandler(handler)
    flying, hold = lines_at["flying"], lines_at["hold"]
    assert flying.startswith("rollout 2/5 ep 0 t=   0.4s POLICY | unc ")
    m = re.search(r"pad (\d+\.\d\d)m alt (\d+\.\d\d)m link (\d+)ms padobs (\d+)ms "
                  r"gamepad ok \| no policy \| P 21 H 0 HOLD 0 miss 0 clamp (\d+)", flying)
    assert m, flying
    assert 0.5 < float(m[1]) < 3.0 and 1.0 < float(m[2]) < 2.0  # ~2.2 m off, 1.5 m up
    assert "unc    --   [  no estimate   ]  LED ... " in flying  # no policy: no estimate
    assert " HOLD:gamepad_lost |" in hold and "gamepad LOST" in hold
    assert re.search(r"t=   1\.\ds HOLD:gamepad_lost", hold), hold
    assert "LED *** BUZZ !!" in hold  # the gamepad-lost alert: every LED and the buzzer
    warn = "WARNING aerolearn.test: mid-line warning"
    assert warn in shown  # whole, on its own row ...
    assert shown.index(warn) < len(shown) - 1 and shown[-1].startswith("rollout 2/5 ep 0")
    assert not any(warn in row and row != warn for row in shown)  # ... never inside the live line
    assert restored  # the stream handler given back when the console closed


def test_bar_has_a_fixed_calibrated_scale() -> None:
    th = CueThresholds((0.25, 0.5, 0.75), 1.0)
    assert uncertainty_bar(0.0, th, 16) == "[....|...|...|...] "
    assert uncertainty_bar(0.5, th, 16) == "[####|###|...|...] "
    assert uncertainty_bar(1.0, th, 16) == "[####|###|###|###] "
    assert uncertainty_bar(3.0, th, 16).endswith("]>")  # past the buzzer threshold
    assert "no estimate" in uncertainty_bar(math.nan, th, 16)
    half = CueThresholds((1.0, 2.0, 3.0), 4.0)  # same cue, same bar whatever the units
    assert uncertainty_bar(2.0, half, 16) == uncertainty_bar(0.5, th, 16)


def test_render_names_the_hold_reason() -> None:
    s = Sample(t_s=3.0, episode_index=4, frame_index=0, kind=EpisodeKind.AUTONOMOUS,
               source=Source.FAILSAFE, state=(0.0, 0.0, 1.0), action=(0.0,) * 4,
               hold_reason=HoldReason.STALE_PAD, telemetry_age_s=0.02, pad_obs_age_s=math.inf,
               gamepad_connected=True, authority=1)
    text = render_status(StatusView(sample=s, cue=CueState(), phase="intervene",
                                    phase_n=1, phase_total=4, episode_time_s=1.25,
                                    trainer="training (v3 live)"))
    assert text.startswith("intervene 1/4 ep 4 t=   1.2s HOLD:stale_pad | ")
    assert "link 20ms padobs none gamepad ok | training (v3 live) |" in text
    flying = replace(s, source=Source.POLICY, hold_reason=HoldReason.NONE, uncertainty=0.5)
    text = render_status(StatusView(sample=flying, cue=CueState(leds=2, buzzer=False),
                                    thresholds=CueThresholds((0.25, 0.5, 0.75), 1.0)))
    assert " POLICY | unc 5.0e-01 [####|###|...|...]  LED **. " in text


def test_not_a_terminal_plain_lines_and_no_per_tick_spam() -> None:
    cue = CueState(leds=1, uncertainty=0.1)

    def sample(i: int) -> Sample:
        return Sample(t_s=0.02 * i, episode_index=0, frame_index=i,
                      kind=EpisodeKind.AUTONOMOUS, source=Source.POLICY,
                      state=(0.0, 0.0, 1.0), action=(0.0,) * 4)

    pipe = io.StringIO()
    live = LiveStatus(pipe)  # default: a plain line at most every 10 s
    for i in range(500):
        live.tick(sample(i), cue, "rollout")
    assert pipe.getvalue() == ""
    pipe = io.StringIO()
    live = LiveStatus(pipe, plain_period_s=1e-9)
    for i in range(3):
        live.tick(sample(i), cue, "rollout")
    out = pipe.getvalue()
    assert "\r" not in out and "\x1b" not in out
    assert [ln.split(" |")[0] for ln in out.splitlines()] == [
        "rollout ep 0 t=    -- POLICY", "rollout ep 0 t=    -- POLICY"]


LAST_RESORT_CHILD = r"""
import io, logging, sys
class TTY(io.StringIO):
    def isatty(self): return True
real, sys.stderr = sys.stderr, TTY()
from aerolearn.core.console import console_for
con = console_for()  # stderr's, with no logging configured at all
con.set_live("status", "LIVE")
logging.getLogger("aerolearn.link").warning("no handler configured")
con.set_live("status", "LIVE2")
text = sys.stderr.getvalue()
con.close()
after = logging.lastResort
sys.stderr = real
print(repr(text))
print(type(after).__name__)
"""


def test_last_resort_logging_goes_above_the_live_line_too(screen: Screen) -> None:
    """With no logging configured at all, Python's last-resort handler writes warnings to
    stderr: through the live line, unless the console adopted it as well."""
    import ast
    import os
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[3]
    res = subprocess.run([sys.executable, "-c", LAST_RESORT_CHILD], capture_output=True,
                         text=True, env={**os.environ, "PYTHONPATH": str(root)}, timeout=60)
    assert res.returncode == 0, res.stderr
    text, after = res.stdout.splitlines()
    assert screen(ast.literal_eval(text)) == ["no handler configured", "LIVE2"]
    assert after == "_StderrHandler"  # given back on close


def test_one_bar_on_screen_with_the_terminal_cue_sink() -> None:
    from aerolearn.cues import CueConfig
    from aerolearn.cues.terminal_cues import TerminalCueSink

    tty = TTY()
    con = console_for(tty)
    try:
        sink = TerminalCueSink(CueConfig(type="terminal", terminal_rate_hz=100.0), stream=tty)
        cue = CueState(leds=2, uncertainty=0.3)
        sink.show(cue)
        assert con.live_text().count("LED") == 1  # the sink alone
        live = LiveStatus(tty, rate_hz=1e9)
        s = Sample(t_s=0.0, episode_index=0, frame_index=0, kind=EpisodeKind.AUTONOMOUS,
                   source=Source.POLICY, state=(0.0, 0.0, 1.0), action=(0.0,) * 4)
        live.tick(s, cue, "rollout")
        sink.show(replace(cue, leds=3))
        text = con.live_text()
        assert text.startswith("rollout ep 0") and text.count("LED") == 1
    finally:
        con.close()
