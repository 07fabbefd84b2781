"""The ground-station view in a real headless Chromium against a running daemon.

A realtime-paced SITL session (seed 0: 1 demonstration → training → 1 rollout → 1
intervention) with ``[view] enabled``: paced by the wall clock, as the page is, so a loaded
machine that starves the browser cannot fly the policy's episodes past it between two
samples (lockstep did, once, on CI: 2 policy samples). The page is opened by
``tools/browser/view_page.mjs`` (puppeteer-core driving @sparticuz/chromium, installed by
``make setup`` from tools/browser/package-lock.json)
and sampled inside animation frames, right after the page has drawn. What the header and the
outcomes table show is compared with the daemon's record (Parquet dataset, episodes.jsonl);
a PNG is taken mid-flight (``AEROLEARN_VIEW_SCREENSHOT=docs/view.png`` keeps a copy).
"""

from __future__ import annotations

import asyncio
import json
import os
import shutil
import struct
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from aerolearn.core.types import Source
from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.settings import AppConfig, load_settings
from aerolearn.daemon.view import ViewServer
from aerolearn.daemon.view_state import SOURCE_NAMES, ViewConfig
from aerolearn.data.dataset import load_dataset
from aerolearn.experiments.session import run_phases, static_protocol

BROWSER_DIR = Path(__file__).resolve().parents[3] / "tools" / "browser"
SCRIPT = BROWSER_DIR / "view_page.mjs"
NODE = shutil.which("node")
HAVE_BROWSER = NODE is not None and (BROWSER_DIR / "node_modules/@sparticuz/chromium").is_dir()

pytestmark = pytest.mark.skipif(
    not HAVE_BROWSER, reason="needs node and tools/browser/node_modules (make setup runs npm ci)")


@dataclass
class Browsed:
    lines: list[dict[str, Any]] = field(default_factory=list)
    stderr: str = ""
    returncode: int | None = None
    shot: Path | None = None
    records: dict[int, Any] = field(default_factory=dict)
    record: dict[tuple[int, int], tuple[float, int, int, bool]] = field(default_factory=dict)

    @property
    def samples(self) -> list[dict[str, Any]]:
        return [ln for ln in self.lines if "shown" in ln]


def _cfg() -> AppConfig:
    cfg = load_settings("configs/sitl.toml")
    return replace(
        cfg,
        link=replace(cfg.link, pacing="realtime",
                     sim=replace(cfg.link.sim, max_episode_s=10.0)),
        session=replace(cfg.session, demos=1, rollouts=1, intervention_episodes=1,
                        final_rollouts=False, live_status=False),
        trainer=replace(cfg.trainer, initial_epochs=3, intervention_epochs=2),
        policy=replace(cfg.policy, mc_samples=200),
        view=ViewConfig(enabled=True, port=0, rate_hz=50.0),
    )


async def _browse(root: Path, wait: Callable[..., Any]) -> Browsed:
    cfg = _cfg()
    b = Browsed(shot=root / "view.png")
    async with open_daemon(cfg, root) as d:
        view = d.view
        assert isinstance(view, ViewServer)
        assert NODE is not None
        proc = await asyncio.create_subprocess_exec(
            NODE, str(SCRIPT), f"http://127.0.0.1:{view.port}/", "--screenshot", str(b.shot),
            "--after", "1", "--timeout-s", "150",
            stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
        try:
            async def session(dd: Any) -> int:
                await wait(lambda: len(view.clients) == 1 or proc.returncode is not None,
                           60.0, "the browser's page connected")
                results = await run_phases(dd, static_protocol(cfg), seed=0)
                flown = sum(len(r.episodes) for r in results)
                await wait(lambda: not view.slot.pending, 20.0, "last tick sent")
                await wait(lambda: len(dd.recorder.episode_records()) == flown, 20.0,
                           "episodes stored")  # the view sends them before closing
                return flown

            assert await d.run(session) == 3
            b.records = d.recorder.episode_records()
        finally:
            try:
                async with asyncio.timeout(30.0):
                    out, err = await proc.communicate()
            except TimeoutError:
                proc.kill()
                out, err = await proc.communicate()
    b.returncode, b.stderr = proc.returncode, err.decode()
    b.lines = [json.loads(line) for line in out.decode().splitlines()]
    for cols in load_dataset(root / "dataset"):
        for i in range(len(cols.t_s)):
            b.record[(int(cols.episode_index[i]), int(cols.frame_index[i]))] = (
                float(cols.uncertainty[i]), int(cols.source[i]), int(cols.cue_leds[i]),
                bool(cols.cue_buzzer[i]))
    return b


@pytest.fixture(scope="module")
def browsed(tmp_path_factory: pytest.TempPathFactory, wait: Callable[..., Any]) -> Browsed:
    return asyncio.run(_browse(tmp_path_factory.mktemp("browser"), wait))


def test_chromium_ran_the_page_without_an_error(browsed: Browsed) -> None:
    assert browsed.returncode == 0, browsed.stderr
    assert "HeadlessChrome" in browsed.lines[0]["user_agent"]
    assert [ln for ln in browsed.lines if "error" in ln] == []
    assert {"open": True} in browsed.lines and browsed.lines[-1].get("closed") is True


def test_the_header_shows_the_recorded_uncertainty_authority_and_cues(
        browsed: Browsed, js_exp: Callable[[float | None], str]) -> None:
    samples = browsed.samples
    assert len(samples) >= 10
    assert {s["shown"]["authority"] for s in samples} >= {"human", "policy"}
    assert sum(s["readout"]["u"] is not None for s in samples) >= 3  # a measured policy
    for s in samples:
        r, shown = s["readout"], s["shown"]
        rec_u, rec_src, leds, buzzer = browsed.record[(r["episode"], r["frame"])]
        if r["u"] is None:
            assert np.isnan(rec_u)
        else:
            assert np.float32(r["u"]) == np.float32(rec_u)
        assert shown["uncertainty"] == js_exp(r["u"])
        assert shown["authority"] == SOURCE_NAMES[Source(rec_src)]
        assert (shown["leds"], shown["buzzer"]) == (leds, buzzer)
        assert shown["n_leds"] == r["n_leds"] and shown["episode"] == str(r["episode"])


def test_the_outcomes_table_shows_every_stored_episode(browsed: Browsed) -> None:
    rows = {int(r[0]): r for r in browsed.lines[-1]["outcomes"]}
    assert set(rows) == set(browsed.records) == {0, 1, 2}
    yes = {True: "yes", False: "no"}
    for i, rec in browsed.records.items():
        ep, _kind, landed, on_pad, r_cm, _ticks, _s, reason = rows[i]
        want = rec.outcome
        assert (landed, on_pad, reason) == (yes[want.landed], yes[want.on_pad], want.reason)
        assert float(r_cm) == pytest.approx(100 * want.r_m, abs=0.051)


def test_a_screenshot_is_taken_mid_flight(browsed: Browsed) -> None:
    shots = [ln for ln in browsed.lines if "shot" in ln]
    assert len(shots) == 1 and shots[0]["readout"]["u"] is not None
    assert browsed.shot is not None
    png = browsed.shot.read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", png[16:24])
    assert width == 1440 and height >= 520  # the whole page
    keep = os.environ.get("AEROLEARN_VIEW_SCREENSHOT")
    if keep:
        shutil.copyfile(browsed.shot, keep)
