"""The reduced paper protocol end to end: every output exists and agrees with the stored
episodes, recomputed here independently from the dataset files."""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from aerolearn.core.types import Source
from aerolearn.daemon.settings import load_settings
from aerolearn.data.dataset import read_episodes_jsonl
from aerolearn.experiments.experiment import CONDITION, quick_config, run_experiment


@pytest.fixture(scope="module")
def experiment(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("paper")
    cfg = quick_config(load_settings("configs/sitl.toml"))
    run_experiment(cfg, out, seeds=1)
    return out


def _results(out: Path) -> dict[tuple[str, str, str], dict[str, str]]:
    with (out / "results.csv").open() as fh:
        return {(r["seed"], r["pad"], r["condition"]): r for r in csv.DictReader(fh)}


def test_every_output_exists(experiment: Path) -> None:
    seed = experiment / "seed_000"
    for p in ("done.json", "episodes.csv", "dataset/meta/info.json", "dataset/meta/episodes.jsonl"):
        assert (seed / p).exists(), p
    assert list((seed / "policies").glob("v*"))
    assert (experiment / "results.md").read_text().count("|") > 50
    for png in ("landing_static.png", "trajectories_uncertainty.png", "moving_pad.png"):
        data = (experiment / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, png


def test_table_matches_the_stored_episodes(experiment: Path) -> None:
    root = experiment / "seed_000" / "dataset"
    records, dropped = read_episodes_jsonl(root / "meta" / "episodes.jsonl")
    assert dropped == 0 and records
    by_condition: dict[tuple[str, str], list[float]] = {}
    for rec in records:
        phase = re.search(r"phase=(\S+)", rec.meta.note).group(1)  # type: ignore[union-attr]
        pad = "static" if rec.meta.pad_summary == "static" else "moving"
        o = rec.outcome
        assert o is not None
        if o.landed:
            by_condition.setdefault((CONDITION[phase], pad), []).append(100 * o.r_m)
    rows = _results(experiment)
    checked = 0
    for (cond, pad), rs in by_condition.items():
        row = rows[("0", pad, cond)]
        assert math.isclose(float(row["mu_r_cm"]), float(np.mean(rs)), rel_tol=1e-6), cond
        checked += 1
    assert checked >= 6
    for key in (("0", "static", "Rollout"), ("0", "static", "R.A.I."), ("0", "static", "PID")):
        assert math.isfinite(float(rows[key]["mu_r_cm"]))


def test_uncertainty_column_matches_the_ticks(experiment: Path) -> None:
    seed = experiment / "seed_000"
    with (seed / "episodes.csv").open() as fh:
        eps = [r for r in csv.DictReader(fh) if r["condition"] == "Rollout"]
    assert eps
    for e in eps:
        t = pq.read_table(
            seed / "dataset" / "data" / f"episode_{int(e['episode_index']):06d}.parquet"
        )
        u = np.asarray(t.column("policy.uncertainty").to_numpy(zero_copy_only=False), float)
        src = np.asarray(t.column("source").to_numpy())
        u = u[(src != int(Source.HUMAN)) & np.isfinite(u)]
        assert math.isclose(float(e["mean_uncertainty"]), float(u.mean()), rel_tol=1e-4)


def test_resume_skips_finished_seeds(experiment: Path) -> None:
    done = experiment / "seed_000" / "done.json"
    before = done.stat().st_mtime_ns
    cfg = quick_config(load_settings("configs/sitl.toml"))
    assert run_experiment(cfg, experiment, seeds=1) == []
    assert done.stat().st_mtime_ns == before
