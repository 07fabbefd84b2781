"""``experiment paper`` resumes an interrupted seed per episode, not from scratch."""

from __future__ import annotations

import csv
import re
from dataclasses import replace
from pathlib import Path

import pytest

from aerolearn.daemon.settings import load_settings
from aerolearn.data.dataset import episode_files, read_episodes_jsonl
from aerolearn.experiments.experiment import n_episodes, quick_config, run_experiment


def test_an_interrupted_seed_flies_only_its_missing_episodes(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = quick_config(load_settings("configs/sitl.toml"))
    cfg = replace(cfg, session=replace(cfg.session, demos=2, rollouts=1,
                                       intervention_episodes=0, moving_interventions=1))
    total = n_episodes(cfg)
    run_experiment(cfg, tmp_path, seeds=1)
    seed = tmp_path / "seed_000"
    data = seed / "dataset"
    # As if the run had been killed just before its last episode ended:
    (seed / "done.json").unlink()
    last = max(episode_files(data))
    episode_files(data)[last].unlink()
    jsonl = data / "meta" / "episodes.jsonl"
    jsonl.write_text("".join(jsonl.read_text().splitlines(keepends=True)[:-1]))
    capsys.readouterr()

    (summary,) = run_experiment(cfg, tmp_path, seeds=1)
    said = capsys.readouterr().out
    assert f"resuming: {total - 1} of {total} planned episodes" in said, said
    assert not list(tmp_path.glob("seed_000.interrupted-*"))  # nothing moved aside
    assert summary.episodes == total and (seed / "done.json").exists()
    records, _ = read_episodes_jsonl(jsonl)
    seeds = [re.search(r"seed=(\d+)", r.meta.note).group(1)  # type: ignore[union-attr]
             for r in records]
    assert len(seeds) == total == len(set(seeds))  # one episode per plan step, none twice
    with (seed / "episodes.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == total and {int(r["episode_index"]) for r in rows} == {
        r.episode_index for r in records}
