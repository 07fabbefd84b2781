"""A restarted session continues its plan: no demonstration is flown twice, a training the
stop cut short is redone, and the skipped episodes' figures come back from the dataset."""

from __future__ import annotations

import asyncio
import io
import re
from dataclasses import replace
from pathlib import Path
from typing import Any

from aerolearn.daemon.app import open_daemon
from aerolearn.daemon.settings import load_settings
from aerolearn.data.dataset import read_episodes_jsonl
from aerolearn.experiments.session import Phase, run_phases, static_protocol

CFG = load_settings("configs/sitl.toml")
CFG = replace(
    CFG,
    session=replace(CFG.session, demos=2, rollouts=1, intervention_episodes=0,
                    final_rollouts=False, live_status=False),
    trainer=replace(CFG.trainer, initial_epochs=2),
    policy=replace(CFG.policy, mc_samples=100),
    link=replace(CFG.link, sim=replace(CFG.link.sim, max_episode_s=25.0)),
)


def _session(root: Path, stop_after: int | None) -> tuple[Any, list[Any], str]:
    """One daemon lifetime on ``root``; ``request_stop`` after ``stop_after`` episodes."""
    flown: list[Any] = []
    out = io.StringIO()

    async def go() -> Any:
        async with open_daemon(CFG, root) as d:
            def progress(phase: Phase, i: int, stats: Any) -> None:
                flown.append(stats)
                if stop_after is not None and len(flown) == stop_after:
                    d.request_stop()  # as SIGTERM would
            return await d.run(lambda dd: run_phases(dd, static_protocol(CFG), seed=3,
                                                     progress=progress, out=out))

    return asyncio.run(go()), flown, out.getvalue()


def test_a_restart_continues_the_plan_instead_of_flying_it_again(tmp_path: Path) -> None:
    # First lifetime: stopped after both demonstrations, before the training that follows.
    res, first, _ = _session(tmp_path, stop_after=2)
    assert res is None and len(first) == 2
    assert not list((tmp_path / "policies").glob("v*"))  # the training never ran

    res, second, said = _session(tmp_path, stop_after=None)
    assert res is not None
    assert re.search(r"resuming: 2 of 3 planned episodes already in the dataset", said), said
    assert said.count("\n") == 1  # one line
    assert [s.spec.phase for s in second] == ["rollout"]  # the demonstrations not re-flown
    demo = res[0]
    assert demo.trainings and "live" in demo.trainings[0]  # the cut-short training redone
    assert second[0].policy_version >= 1  # the rollout flew the policy trained on resume
    for old, back in zip(first, demo.episodes, strict=True):  # figures from the dataset
        assert (back.index, back.ticks, back.human_ticks, back.outcome) == (
            old.index, old.ticks, old.human_ticks, old.outcome)
        assert back.spec == old.spec
    records, _ = read_episodes_jsonl(tmp_path / "dataset" / "meta" / "episodes.jsonl")
    seeds = [re.search(r"seed=(\d+)", r.meta.note).group(1)  # type: ignore[union-attr]
             for r in records]
    assert len(seeds) == 3 and len(set(seeds)) == 3  # no episode recorded twice

    res, third, said = _session(tmp_path, stop_after=None)  # all done: nothing to fly
    assert res is not None and not third and "3 of 3" in said
    assert not res[0].trainings  # the policy is newer than the demos: no training again
    assert len(read_episodes_jsonl(tmp_path / "dataset" / "meta" / "episodes.jsonl")[0]) == 3
