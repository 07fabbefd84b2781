"""The scenario suite end to end on the smoke suite (2 scenarios, 1 seed, the reduced paper
protocol, 3 starts): every output exists, and the tables agree with the stored episodes,
recomputed here independently; resume skips finished (seed, scenario) pairs."""

from __future__ import annotations

import json
import math
import statistics
from pathlib import Path

import pytest

from aerolearn.daemon.settings import load_settings
from aerolearn.experiments.experiment import quick_config
from aerolearn.experiments.results import read_rows
from aerolearn.experiments.scenario_report import HEADER
from aerolearn.experiments.scenario_run import run_scenarios, run_seed_scenarios
from aerolearn.experiments.scenarios import REPO, load_suite


@pytest.fixture(scope="module")
def smoke(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object, object]:
    out = tmp_path_factory.mktemp("scenarios")
    cfg = quick_config(load_settings("configs/sitl.toml"))
    suite = load_suite("smoke", cfg.link.sim, REPO)  # type: ignore[attr-defined]
    run_scenarios(cfg, out, 1, suite)
    return out, cfg, suite


def _episodes(out: Path, name: str) -> list[dict[str, object]]:
    return json.loads((out / "scenarios" / "seed_000" / f"{name}.json").read_text())["episodes"]


def test_every_output_exists(smoke: tuple[Path, object, object]) -> None:
    out, _, suite = smoke
    folder = out / "scenarios"
    assert (out / "seed_000" / "done.json").exists()  # the paper seed the policies come from
    for sc in suite.scenarios:  # type: ignore[attr-defined]
        for ext in ("md", "json"):
            assert (folder / f"{sc.name}.{ext}").exists()
        eps = _episodes(out, sc.name)
        assert len(eps) == 3 * 5  # 3 starts x (demo, R.A.I., PID, LQR, MRAC)
    data = (folder / "scenarios.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert (folder / "summary.md").read_text().count(HEADER.splitlines()[0]) == 2


def test_policies_are_the_seeds_demo_and_rai_versions(smoke: tuple[Path, object, object]) -> None:
    out, _, _ = smoke
    rows = read_rows(out / "seed_000" / "episodes.csv")
    stored = json.loads((out / "scenarios" / "seed_000" / "payload_camera.json").read_text())
    assert stored["demo_version"] == max(r.policy_version for r in rows if r.phase == "rollout")
    assert stored["rai_version"] == max(r.policy_version for r in rows if r.phase == "rai")


def test_episodes_are_consistent(smoke: tuple[Path, object, object]) -> None:
    out, _, suite = smoke
    for sc in suite.scenarios:  # type: ignore[attr-defined]
        for e in _episodes(out, sc.name):
            if e["landed"]:
                assert e["r_cm"] == pytest.approx(math.hypot(e["x_cm"], e["y_cm"]))
            assert e["success"] == (e["on_pad"] and e["r_cm"] <= 15.0)
            assert (e["asked"] is None) == (e["controller"] not in ("demo", "rai"))


def _sd(v: list[float]) -> float:
    return statistics.stdev(v) if len(v) > 1 else (0.0 if v else math.nan)


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-9)


def test_tables_match_the_stored_episodes(smoke: tuple[Path, object, object]) -> None:
    out, _, suite = smoke
    checked = 0
    for sc in suite.scenarios:  # type: ignore[attr-defined]
        eps = _episodes(out, sc.name)
        table = json.loads((out / "scenarios" / f"{sc.name}.json").read_text())
        md = (out / "scenarios" / f"{sc.name}.md").read_text()
        assert [r["controller"] for r in table["rows"]] == ["demo", "rai", "pid", "lqr", "mrac"]
        for row in table["rows"]:
            mine = [e for e in eps if e["controller"] == row["controller"]]
            pad = [e["r_cm"] for e in mine if e["on_pad"]]
            td = [e["touchdown_mps"] for e in mine if e["on_pad"]]
            ok = sum(bool(e["success"]) for e in mine)
            assert (row["episodes"], row["success"], row["on_pad"]) == (len(mine), ok, len(pad))
            assert _same(row["success_rate"], ok / len(mine))
            assert _same(row["mean_r_cm"], statistics.fmean(pad) if pad else math.nan)
            assert _same(row["std_r_cm"], _sd(pad))
            assert _same(row["touchdown_mps"], statistics.fmean(td) if td else math.nan)
            asks = [e["asked"] for e in mine if e["asked"] is not None]
            assert row["asked"] == (sum(asks) if asks else None)
            ends = [e["reason"] for e in mine]
            assert row["endings"] == {k: ends.count(k) for k in set(ends)}
            assert f"| {ok}/{len(mine)} (" in md
            if pad:
                assert f"{statistics.fmean(pad):.1f} / {_sd(pad):.1f}" in md
            checked += 1
    assert checked == 10


def test_resume_flies_nothing_twice(smoke: tuple[Path, object, object]) -> None:
    out, cfg, suite = smoke
    before = {p: p.stat().st_mtime_ns for p in (out / "scenarios").glob("seed_000/*.json")}
    assert run_seed_scenarios(out, 0, suite, cfg, log=lambda s: None) == 0  # type: ignore[arg-type]
    assert before == {p: p.stat().st_mtime_ns for p in (out / "scenarios").glob("seed_000/*.json")}
