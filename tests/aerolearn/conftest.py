"""A small recorded SITL session shared by the flight-log and replay tests.

The whole daemon in lockstep (seed 0, ~5 s): two simulated demonstrations, a 5-epoch
training run (policy v1), then one autonomous episode the policy flies. The folder holds
``dataset/`` (Parquet episodes, their MCAP flight logs) and ``policies/``, as ``aerolearn
run`` leaves them.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import pytest

from aerolearn.core.types import EpisodeKind
from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.settings import load_settings
from aerolearn.experiments.session import Phase, PhaseResult, run_phases
from sitl.world.pad import PadConfig
from sitl.world.starts import paper_starts


def terminal_screen(data: str, cols: int | None = None) -> list[str]:
    """What a terminal shows after ``data`` (CR, newline, erase-to-end ``ESC[K``; other
    control characters ignored): ``cols`` columns with autowrap, or unbounded; trailing
    blanks dropped."""
    rows: list[list[str]] = [[]]
    r = c = 0
    i = 0
    while i < len(data):
        ch = data[i]
        if data.startswith("\x1b[K", i):
            del rows[r][c:]
            i += 3
            continue
        if ch == "\r":
            c = 0
        elif ch == "\n":
            r, c = r + 1, 0
            if r == len(rows):
                rows.append([])
        elif ch >= " ":
            if cols is not None and c == cols:  # autowrap
                r, c = r + 1, 0
                if r == len(rows):
                    rows.append([])
            row = rows[r]
            if len(row) <= c:
                row.extend(" " * (c - len(row) + 1))
            row[c] = ch
            c += 1
        i += 1
    return ["".join(row).rstrip() for row in rows]


@pytest.fixture(scope="session")
def screen() -> Callable[..., list[str]]:
    """:func:`terminal_screen`, for the console and status-line tests."""
    return terminal_screen


@pytest.fixture(scope="session")
def flown_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Data dir of a 3-episode lockstep session (episodes 0, 1 demos; 2 flown by v1)."""
    root = tmp_path_factory.mktemp("flown")
    cfg = load_settings("configs/sitl.toml")
    cfg = replace(cfg, session=replace(cfg.session, live_status=False))
    st = paper_starts(seed=cfg.session.starts_seed)
    pad = PadConfig(motion="static")
    phases = [Phase("demo", EpisodeKind.DEMONSTRATION, tuple(st.demos[:2]), "demonstrate",
                    controller="human", pad=pad, train_epochs=5),
              Phase("rollout", EpisodeKind.AUTONOMOUS, tuple(st.rollouts[:1]), "off", pad=pad)]

    async def go() -> list[PhaseResult] | None:
        async with open_daemon(cfg, root) as d:
            return await d.run(lambda dd: run_phases(dd, phases, seed=0))

    results = asyncio.run(go())
    assert results is not None and all("live" in t for t in results[0].trainings)
    return root
