"""The ground-station view against a running daemon (lockstep SITL, seed 0).

One short session (1 demonstration → training → 1 rollout → 1 intervention episode) with
``[view] enabled`` on a free port; while it flies, a WebSocket client (``websockets``) and,
where Node.js is installed, the page itself (``view_client.mjs``: the page fetched from the
daemon, both its scripts run in Node with a stand-in DOM) watch it. Afterwards what they
received is compared with the daemon's record: the Parquet dataset and episodes.jsonl.
"""

from __future__ import annotations

import asyncio
import json
import math
import shutil
import socket
import subprocess
import urllib.error
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed

from aerolearn.core.errors import ConfigError
from aerolearn.core.types import CueState, EpisodeKind, Sample, Source, StartPose
from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.episode import EpisodeSpec, unflown_outcome
from aerolearn.daemon.settings import AppConfig, load_settings, settings_from_mapping
from aerolearn.daemon.telemetry import Snapshot
from aerolearn.daemon.view import ViewServer, page_html
from aerolearn.daemon.view_state import SOURCE_NAMES, ViewConfig, ViewFrame
from aerolearn.data.dataset import load_dataset
from aerolearn.data.recorder import Recorder
from aerolearn.experiments.session import run_phases, static_protocol


def _node_with_websocket() -> str | None:
    """``node`` if it is installed and has a WebSocket client (``--experimental-websocket``,
    or built in), else None."""
    node = shutil.which("node")
    if node is None:
        return None
    probe = subprocess.run([node, "--experimental-websocket", "-e",
                            "process.exit(typeof WebSocket === 'function' ? 0 : 1)"],
                           capture_output=True, timeout=30)
    return node if probe.returncode == 0 else None


NODE = _node_with_websocket()
CLIENT_JS = Path(__file__).with_name("view_client.mjs")


@dataclass
class Watched:
    """What the clients saw and what the daemon recorded."""

    msgs: list[dict[str, Any]] = field(default_factory=list)
    node_lines: list[dict[str, Any]] = field(default_factory=list)
    http: dict[str, tuple[int, str, bytes]] = field(default_factory=dict)
    records: dict[int, Any] = field(default_factory=dict)
    late_hello: dict[str, Any] = field(default_factory=dict)  # of a page opened at the end
    record: dict[tuple[int, int], tuple[float, float, int, int, bool]] = field(
        default_factory=dict)  # (episode, frame) → t_s, uncertainty, source, leds, buzzer

    @property
    def ticks(self) -> list[dict[str, Any]]:
        return [m for m in self.msgs if m["type"] == "tick"]


_SAMPLE = Sample(t_s=0.0, episode_index=0, frame_index=0, kind=EpisodeKind.AUTONOMOUS,
                 source=Source.POLICY, state=(0.0, 0.0, 0.0), action=(0.0, 0.0, 0.0, 0.0))
_SNAP = Snapshot(None, None, math.nan, math.inf, math.inf, True, True)
_SPEC = EpisodeSpec(EpisodeKind.AUTONOMOUS, StartPose(0.0, 0.0, 1.0), seed=0, phase="t")


def _cfg() -> AppConfig:
    cfg = load_settings("configs/sitl.toml")
    return replace(
        cfg,
        link=replace(cfg.link, sim=replace(cfg.link.sim, max_episode_s=10.0)),
        session=replace(cfg.session, demos=1, rollouts=1, intervention_episodes=1,
                        final_rollouts=False, live_status=False),
        trainer=replace(cfg.trainer, initial_epochs=3, intervention_epochs=2),
        policy=replace(cfg.policy, mc_samples=200),
        view=ViewConfig(enabled=True, port=0, rate_hz=50.0),
    )


def _get(url: str) -> tuple[int, str, bytes]:
    try:
        with urllib.request.urlopen(url, timeout=5.0) as r:
            return r.status, r.headers.get("Content-Type", ""), r.read()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.headers.get("Content-Type", ""), exc.read()


async def _watch(root: Path, wait: Callable[..., Any]) -> Watched:
    cfg = _cfg()
    w = Watched()
    async with open_daemon(cfg, root) as d:
        view = d.view
        assert isinstance(view, ViewServer)
        base = f"http://127.0.0.1:{view.port}/"

        async def client() -> None:
            async with connect(base.replace("http", "ws") + "ws") as ws:
                with pytest.raises(ConnectionClosed):
                    while True:
                        w.msgs.append(json.loads(await ws.recv()))

        node = None
        if NODE:
            node = await asyncio.create_subprocess_exec(
                NODE, "--experimental-websocket", str(CLIENT_JS), base,
                stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.DEVNULL)
        task = asyncio.create_task(client())

        async def session(dd: Any) -> int:
            await wait(lambda: len(view.clients) == (2 if node else 1), 20.0, "clients connected")
            for path in ("", "state", "nope"):
                w.http[path] = await asyncio.to_thread(_get, base + path)
            results = await run_phases(dd, static_protocol(cfg), seed=0)
            flown = sum(len(r.episodes) for r in results)
            await wait(lambda: not view.slot.pending, 20.0, "last tick sent")
            await wait(lambda: len(dd.recorder.episode_records()) == flown, 20.0, "episodes stored")
            await wait(lambda: sum(m["type"] == "outcome" for m in w.msgs) == flown, 20.0,
                       "outcomes sent")
            async with connect(base.replace("http", "ws") + "ws", max_size=None) as late:
                w.late_hello = json.loads(await late.recv())
            return flown

        flown = await d.run(session)
        assert flown == 3
        w.records = d.recorder.episode_records()
        async with asyncio.timeout(10.0):
            await task
            if node is not None:
                out, _ = await node.communicate()
                w.node_lines = [json.loads(line) for line in out.decode().splitlines()]
    for cols in load_dataset(root / "dataset"):
        for i in range(len(cols.t_s)):
            w.record[(int(cols.episode_index[i]), int(cols.frame_index[i]))] = (
                float(cols.t_s[i]), float(cols.uncertainty[i]), int(cols.source[i]),
                int(cols.cue_leds[i]), bool(cols.cue_buzzer[i]))
    return w


@pytest.fixture(scope="module")
def watched(tmp_path_factory: pytest.TempPathFactory, wait: Callable[..., Any]) -> Watched:
    return asyncio.run(_watch(tmp_path_factory.mktemp("view"), wait))


def _same_u(sent: float | None, recorded: float) -> bool:
    """The view sends the float64 uncertainty; the dataset stores it as float32."""
    if sent is None:
        return bool(np.isnan(recorded))
    return bool(np.float32(sent) == np.float32(recorded))


def test_live_ticks_match_the_recorded_samples(watched: Watched) -> None:
    ticks = watched.ticks
    assert len(ticks) >= 20
    assert {t["source"] for t in ticks} >= {"human", "policy"}
    assert sum(t["u"] is not None for t in ticks) >= 10  # a policy flew and was measured
    for t in ticks:
        rec_t, rec_u, rec_src, leds, buzzer = watched.record[(t["episode"], t["frame"])]
        assert t["t_s"] == rec_t
        assert _same_u(t["u"], rec_u), (t["episode"], t["frame"], t["u"], rec_u)
        assert t["source"] == SOURCE_NAMES[Source(rec_src)]
        assert (t["leds"], t["buzzer"]) == (leds, buzzer)
        assert t["thr"]["buzzer"] >= t["thr"]["leds"][-1]


def test_authority_changes_are_every_change_in_the_record(watched: Watched) -> None:
    """Sent at 50 Hz on the wall clock while the lockstep daemon ticks far faster: the
    timeline still holds every tick where authority changed, at that tick's time."""
    sent = [tuple(a) for t in watched.ticks for a in t["auth"]]
    recorded = []
    prev: tuple[int, int] | None = None
    for (ep, _), (t_s, _, src, _, _) in sorted(watched.record.items()):
        if prev != (ep, src):
            recorded.append((t_s, SOURCE_NAMES[Source(src)], ep))
        prev = (ep, src)
    assert len(recorded) >= 3
    assert sent == recorded


def test_outcomes_match_the_stored_episodes(watched: Watched) -> None:
    outcomes = {m["episode"]: m for m in watched.msgs if m["type"] == "outcome"}
    assert set(outcomes) == set(watched.records) == {0, 1, 2}
    for i, rec in watched.records.items():
        o, want = outcomes[i], rec.outcome
        assert (o["landed"], o["on_pad"], o["reason"]) == (want.landed, want.on_pad, want.reason)
        assert o["r_m"] == pytest.approx(want.r_m, abs=1e-3)
        assert o["ticks"] == rec.length


def test_page_and_state_are_served_and_the_page_reads_the_sent_fields(
    watched: Watched,
) -> None:
    status, ctype, body = watched.http[""]
    assert (status, ctype) == (200, "text/html; charset=utf-8")
    assert body == page_html()
    page = body.decode()
    assert "http://" not in page and "https://" not in page  # nothing from a CDN
    tick = watched.ticks[0]
    for key in ("t_s", "ep_t_s", "episode", "frame", "kind", "phase", "source", "reason",
                "u", "leds", "n_leds", "buzzer", "version", "veh", "thr", "auth", "age",
                "truth"):
        assert key in tick, key
        assert f"t.{key}" in page or f"last.{key}" in page, f"the page never reads {key}"
    status, ctype, state = watched.http["state"]
    assert status == 200 and ctype == "application/json"
    assert watched.http["nope"][0] == 404


@pytest.mark.skipif(NODE is None, reason="needs Node.js with WebSocket to run the page's scripts")
def test_page_shows_the_recorded_uncertainty_and_authority(
        watched: Watched, js_exp: Callable[[float | None], str]) -> None:
    """The page's own JavaScript (fetched from the daemon, connected by its own code; a
    stand-in DOM since no browser runs here): after each message its header shows the
    uncertainty, authority, LEDs and buzzer the daemon recorded for that tick."""
    lines = watched.node_lines
    assert lines and lines[0] == {"open": True} and lines[-1]["closed"]
    ticks = [ln for ln in lines[1:-1] if ln["type"] == "tick"]
    assert len(ticks) == len(watched.ticks)
    for ln in ticks:
        r, shown = ln["readout"], ln["shown"]
        _, rec_u, rec_src, leds, buzzer = watched.record[(r["episode"], r["frame"])]
        assert _same_u(r["u"], rec_u)
        assert shown["uncertainty"] == r["uText"] == js_exp(r["u"])
        assert shown["authority"] == r["source"] == SOURCE_NAMES[Source(rec_src)]
        assert (shown["leds"], shown["buzzer"]) == (leds, buzzer)
        assert shown["episode"] == str(r["episode"])
    segments = lines[-1]["segments"]
    changes = [tuple(a) for t in watched.ticks for a in t["auth"]]
    assert [(s["t0"], s["src"], s["ep"]) for s in segments] == changes
    assert {o["episode"] for o in lines[-1]["outcomes"]} == set(watched.records)
    assert lines[-2]["shown"]["outcomes"] == len(watched.records)  # rows in the table


def test_a_page_opened_late_gets_the_history_and_every_outcome(watched: Watched) -> None:
    hello = watched.late_hello
    assert hello["type"] == "hello" and hello["pad_size_m"] == _cfg().run.pad_size_m
    history = hello["history"]
    assert history and history == watched.ticks[-len(history):]
    assert hello["outcomes"] == [m for m in watched.msgs if m["type"] == "outcome"]


async def test_a_client_that_does_not_read_is_dropped_and_a_reader_is_kept(
    tmp_path: Path, wait: Callable[..., Any],
) -> None:
    """A page that stops reading (a laptop gone to sleep) is dropped once more than
    ``max_buffer_kib`` waits for it; the page that reads gets every message. A frame the
    view cannot encode is counted, never raised into the daemon."""
    cfg = replace(_cfg(), view=ViewConfig(enabled=True, port=0, max_buffer_kib=64))
    payload = "x" * 128 * 1024
    got: list[int] = []

    async def session(d: Any) -> int:
        url = f"ws://127.0.0.1:{d.view.port}/ws"
        small = socket.socket()  # a small receive window: the kernel cannot hide the stall
        small.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        small.connect(("127.0.0.1", d.view.port))
        async with connect(url, max_size=None, compression=None) as reader, \
                connect(url, max_size=None, max_queue=1, sock=small,
                        compression=None) as _stalled:

            async def read() -> None:
                await reader.recv()  # hello
                while True:
                    got.append(len(await reader.recv()))

            task = asyncio.create_task(read())
            await wait(lambda: len(d.view.clients) == 2, 20.0, "clients connected")
            sent = 0
            while d.view.dropped == 0 and sent < 400:  # 50 MB: far beyond socket buffers
                d.view.broadcast(payload)
                sent += 1
                await wait(lambda n=sent: len(got) == n, 20.0, "the reader keeps up")  # type: ignore[misc]
            task.cancel()
            # a frame the view cannot encode: counted and logged, the daemon goes on
            d.view.offer(ViewFrame(replace(_SAMPLE, source=99), _SNAP, "", CueState(),
                                   d.thresholds, _SPEC, 0.0))
            await wait(lambda: d.view.failures == 1, 20.0, "the failure counted")
            return sent

    async with open_daemon(cfg, tmp_path) as d:
        sent = await d.run(session)
        assert d.view is not None and d.view.dropped == 1 and not d.stopped
    assert sent < 400 and got == [len(payload)] * sent


def test_an_episode_never_flown_is_listed_with_its_reason(tmp_path: Path) -> None:
    """Arm refused: no tick, no data file, but the operator sees the attempt and why."""
    view = ViewServer(ViewConfig(enabled=True, port=0))
    try:
        with Recorder.open(tmp_path, 3) as rec:
            rec.begin_episode(EpisodeKind.AUTONOMOUS)
            rec.end_episode(unflown_outcome("setup failed: arm refused", 0.5))
            assert rec.flush()
            first = view.new_outcomes(rec)
            assert view.new_outcomes(rec) == []  # each outcome is sent once
    finally:
        view.close()
    assert [(o["episode"], o["ticks"], o["landed"], o["r_m"], o["reason"]) for o in first] == [
        (0, 0, False, None, "setup failed: arm refused")]


def test_view_refuses_a_remote_host_unless_allowed_and_a_busy_port() -> None:
    with pytest.raises(ConfigError) as exc:
        settings_from_mapping({"view": {"enabled": True, "host": "0.0.0.0"}})
    assert exc.value.key == "view.host" and "allow_remote" in str(exc.value)
    assert ViewConfig(host="0.0.0.0", allow_remote=True).host == "0.0.0.0"
    first = ViewServer(ViewConfig(enabled=True, port=0))
    try:
        with pytest.raises(ConfigError) as busy:
            ViewServer(ViewConfig(enabled=True, port=first.port))
        assert busy.value.key == "view.port"
    finally:
        first.close()
