"""``aerolearn evaluate --scenario``: the scenario suite's own flight, from N starts."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
import pytest

from aerolearn.cli import main
from aerolearn.control import BASELINES
from aerolearn.daemon.settings import AppConfig, load_settings
from aerolearn.experiments.evaluate import (
    HEADER,
    Summary,
    baseline_actor,
    baseline_actors,
    summarise,
)
from aerolearn.experiments.scenario_run import (
    evaluate_scenario,
    fly_controller,
    make_fleet,
    scenario_starts,
)
from aerolearn.experiments.scenarios import REPO, Scenario, find_scenario, load_suite
from aerolearn.learning.checkpoint import Checkpoint, DataSummary, PolicyStore, TrainMetrics
from aerolearn.learning.policy import Model, PolicyConfig
from aerolearn.learning.training import fit
from sitl.world.starts import ring_starts

N, SEED = 4, 3


@pytest.fixture(scope="module")
def cfg() -> AppConfig:
    return load_settings("configs/sitl.toml")


def scenario(cfg: AppConfig, suite: str, name: str) -> Scenario:
    return find_scenario(load_suite(suite, cfg.link.sim, REPO), name)


def without_wall(s: Summary) -> tuple[object, ...]:
    return dataclasses.astuple(dataclasses.replace(s, wall_s=0.0))


def test_the_scenario_path_is_the_suites_flight(cfg: AppConfig) -> None:
    """PID on the smoke suite's payload + degraded camera scenario: the same outcomes as
    the suite runner's fleet and loop on the same starts (the scenario's start ring)."""
    sc = scenario(cfg, "smoke", "payload_camera")
    (got,) = evaluate_scenario(baseline_actors(["pid"]), sc, cfg, n=N, seed=SEED)
    starts = ring_starts(SEED, N, sc.starts.r_min_m, sc.starts.r_max_m, sc.starts.alt_min_m,
                         sc.starts.alt_max_m, pad_ne_m=sc.pad.start_ne_m)
    assert starts == scenario_starts(sc, SEED, N)
    fleet = make_fleet(sc, starts, SEED, cfg.telemetry.stale_s)
    seen, truth = fleet.observe().pad_rel_heading_m, fleet.inner.observe().pad_rel_heading_m
    assert 0.0 < np.abs(seen - truth).max() < 0.2  # the pad through the camera's noise
    outcomes, _ = fly_controller(fleet, baseline_actor(BASELINES["pid"], N), cfg)
    assert all(o is not None for o in outcomes)
    assert without_wall(got) == without_wall(summarise("pid", outcomes, 0.0))
    assert got.name == "pid" and got.n == N


@pytest.mark.parametrize(("suite", "name"), [("smoke", "pad_fast_heading"),
                                             ("default", "wind_gusts")])
def test_the_scenario_changes_the_flight(cfg: AppConfig, suite: str, name: str) -> None:
    """Same starts, same controller: a moving pad or gusty wind lands elsewhere, at other
    times, than the nominal scenario."""
    nominal, sc = scenario(cfg, "default", "nominal"), scenario(cfg, suite, name)
    assert scenario_starts(nominal, SEED, N) == scenario_starts(sc, SEED, N)
    (a,) = evaluate_scenario(baseline_actors(["lqr"]), nominal, cfg, n=N, seed=SEED)
    (b,) = evaluate_scenario(baseline_actors(["lqr"]), sc, cfg, n=N, seed=SEED)
    assert a.on_pad == N and a.reasons == {"touchdown": N}, a
    assert repr(without_wall(a)) != repr(without_wall(b)), (a, b)
    if name == "pad_fast_heading":
        fleet = make_fleet(sc, scenario_starts(sc, SEED, N), SEED, cfg.telemetry.stale_s)
        pad_vel = fleet.observe().pad_vel_ned_mps
        assert pad_vel is not None
        np.testing.assert_allclose(pad_vel[0], [0.5 * np.cos(2.0), 0.5 * np.sin(2.0)])


def _store(cfg: AppConfig, folder: Path) -> None:
    """A small policy (v1) over the config's features, fitted to a seek-then-descend law."""
    rng = np.random.default_rng(0)
    x = np.stack([rng.uniform(-3, 3, 3000), rng.uniform(-3, 3, 3000),
                  rng.uniform(0.05, 2.5, 3000)], axis=1)
    near = np.hypot(x[:, 0], x[:, 1]) < 0.3
    y = np.stack([np.clip(0.8 * x[:, 0], -1, 1), np.clip(0.8 * x[:, 1], -1, 1),
                  np.where(near, np.minimum(0.5, 0.4 * x[:, 2] + 0.1), 0.0),
                  np.zeros(len(x))], axis=1)
    pcfg = PolicyConfig()
    res = fit(None, x, y, config=pcfg, epochs=5, lr=1e-3, seed=0)
    assert res.weights is not None and res.normaliser is not None
    ck = Checkpoint(Model(pcfg, res.weights, res.normaliser), cfg.features, 1, time.time(),
                    DataSummary(3000, 2700, 300, 0), TrainMetrics(epochs=5))
    PolicyStore(folder, cfg.policy, cfg.features).save(ck)


def test_the_cli_prints_the_scenario_table(cfg: AppConfig, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    _store(cfg, tmp_path / "policies")
    rc = main(["evaluate", str(tmp_path / "policies"), "--scenario", "pad_fast_heading",
               "--suite", "smoke", "--n", "3", "--baselines", "pid"])
    out = capsys.readouterr().out
    assert rc == 0, out
    lines = out.splitlines()
    assert "scenario pad_fast_heading of suite smoke" in lines[0]
    assert "\n".join(lines[1:3]) == HEADER
    assert [ln.split(" | ")[0:2] for ln in lines[3:]] == [["| policy v1", "3"], ["| pid", "3"]]


def test_an_unknown_scenario_names_the_suites(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["evaluate", str(tmp_path / "none"), "--scenario", "gusty", "--suite", "smoke"])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err and len(err.splitlines()) == 1, err
    for part in ("[--scenario]", "'gusty'", "smoke", "pad_fast_heading, payload_camera"):
        assert part in err, (part, err)
