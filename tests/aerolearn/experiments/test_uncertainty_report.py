"""The uncertainty report: its statistics against independent computations, and end to end."""

from __future__ import annotations

import csv
import math
from itertools import product
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import spearmanr

from aerolearn.cli import main
from aerolearn.cues.levels import CueDebounce, CueThresholds
from aerolearn.experiments.evaluate import ScalarFleet
from aerolearn.experiments.uncertainty_data import _view
from aerolearn.experiments.uncertainty_metrics import (
    auroc,
    auroc_se,
    cue_rates,
    replay_cue,
    roc_points,
    spearman,
    within_spearman,
)
from aerolearn.experiments.uncertainty_report import PREDICTORS
from sitl.pilot.pilot import perceive
from sitl.sim import PadConfig, SimConfig
from sitl.world.starts import ring_starts


def brute_auroc(scores: np.ndarray, bad: np.ndarray) -> float:
    """Every (bad, good) pair: 1 if the bad one scores higher, ½ on a tie."""
    pairs = [(1.0 if b > g else 0.5 if b == g else 0.0)
             for b, g in product(scores[bad], scores[~bad])]
    return float(np.mean(pairs))


@pytest.mark.parametrize("seed", range(5))
def test_auroc_equals_the_pairwise_count(seed: int) -> None:
    rng = np.random.default_rng(seed)
    scores = rng.integers(0, 6, 40).astype(float)  # many ties
    bad = rng.random(40) < 0.3
    assert auroc(scores, bad) == pytest.approx(brute_auroc(scores, bad), abs=1e-12)
    fpr, tpr = roc_points(scores, bad)  # the curve's area is the same number
    assert np.trapezoid(tpr, fpr) == pytest.approx(auroc(scores, bad), abs=1e-12)


def test_auroc_standard_error_matches_a_bootstrap() -> None:
    rng = np.random.default_rng(7)
    bad = np.r_[np.ones(40, bool), np.zeros(160, bool)]
    scores = rng.normal(0, 1, 200) + 0.8 * bad
    boot = []
    for _ in range(400):
        i = np.r_[rng.choice(40, 40), 40 + rng.choice(160, 160)]
        boot.append(auroc(scores[i], bad[i]))
    se = auroc_se(auroc(scores, bad), 40, 160)
    assert se == pytest.approx(float(np.std(boot)), rel=0.25)


def test_auroc_edges() -> None:
    assert auroc([1, 2, 3, 4], [False, False, True, True]) == 1.0
    assert auroc([4, 3, 2, 1], [False, False, True, True]) == 0.0
    assert math.isnan(auroc([1, 2], [False, False]))


@pytest.mark.parametrize("seed", range(4))
def test_spearman_equals_scipy(seed: int) -> None:
    rng = np.random.default_rng(seed)
    a = rng.integers(0, 8, 60).astype(float)
    b = a + rng.normal(0, 3, 60).round()
    assert spearman(a, b) == pytest.approx(spearmanr(a, b).statistic, abs=1e-12)
    groups = np.repeat(np.arange(3), 20)
    expect = np.mean([spearmanr(a[groups == g], b[groups == g]).statistic for g in range(3)])
    assert within_spearman(a, b, groups) == pytest.approx(expect, abs=1e-12)


TH = CueThresholds((1.0, 2.0, 3.0), 5.0)
DEB = CueDebounce(hysteresis_frac=0.0, min_buzzer_on_s=0.0)


def test_replay_cue_follows_the_supervisors_rule() -> None:
    t = np.arange(0.0, 6.0, 0.1)
    quiet = replay_cue(t, np.full(len(t), 0.5), TH, DEB)
    assert not quiet.asked and not quiet.on.any()
    buzz = np.where(np.isclose(t, 3.0), 6.0, 0.5)
    rep = replay_cue(t, buzz, TH, DEB)
    assert rep.asked and rep.first_ask_s == pytest.approx(3.0) and rep.on.sum() == 1
    leds = np.where((t >= 1.0) & (t < 1.8), 3.5, 0.5)  # three LEDs for 0.8 s < 1 s
    assert not replay_cue(t, leds, TH, DEB).asked
    leds = np.where((t >= 1.0) & (t < 2.2), 3.5, 0.5)  # ... for 1.2 s
    rep = replay_cue(t, leds, TH, DEB)
    assert rep.asked and rep.first_ask_s == pytest.approx(2.0)
    early = np.where(t < 1.5, 6.0, 0.5)  # the start transient only
    assert replay_cue(t, early, TH, DEB).asked
    assert not replay_cue(t, early, TH, DEB, ignore_before_s=2.0).asked


def test_cue_rates_by_hand() -> None:
    asked = np.array([True, False, True, False])
    bad = np.array([True, True, False, False])
    on = np.array([True, False, True, True])
    large = np.array([True, True, False, False])
    r = cue_rates(asked, bad, on, large)
    assert (r.false_alarm, r.miss, r.on_share, r.large_error_covered) == (0.5, 0.5, 0.75, 0.5)


def test_demonstrators_view_is_the_pilots_noiseless_perception() -> None:
    cfg = SimConfig(max_episode_s=5.0)
    fleet = ScalarFleet(cfg, ring_starts(2, 3), 0, PadConfig(motion="static"))
    for _ in range(30):
        fleet.command(np.tile([0.3, -0.2, 0.1, 0.05], (3, 1)))
        fleet.step(0.02)
    obs = fleet.observe()
    for i, sim in enumerate(fleet.sims):
        ref, got = perceive(sim.truth(), [0.0] * 8), _view(obs, i)
        for k in ref.__dataclass_fields__:
            assert getattr(got, k) == pytest.approx(getattr(ref, k), abs=1e-9), k


def test_report_end_to_end(uncertainty_session: Path, tmp_path: Path) -> None:
    out = tmp_path / "report"
    code = main(["experiment", "uncertainty", "--data-dir", str(uncertainty_session),
                 "--out", str(out),
                 "--n", "6", "--samples", "20", "--every", "10", "--members", "2",
                 "--ensemble-epochs", "1", "--max-episode-s", "8",
                 "--cal-n", "3"])
    assert code == 0
    assert (out / "roc.png").stat().st_size > 0
    with (out / "metrics.csv").open() as fh:
        metrics = list(csv.DictReader(fh))
    with (out / "episodes.csv").open() as fh:
        episodes = list(csv.DictReader(fh))
    policies = sorted({m["policy"] for m in metrics})
    assert len(policies) == 2 and policies[0].startswith("R.A.I.")
    assert sorted(m["predictor"] for m in metrics) == sorted(PREDICTORS * 2)
    for m in metrics:  # AUROC in the table = brute-force count over the episodes written
        eps = [e for e in episodes if e["policy"] == m["policy"]]
        assert len(eps) == int(m["episodes"]) == 6
        bad = np.array([e["bad"] == "1" for e in eps])
        assert int(m["bad"]) == bad.sum()
        for fn in ("max", "mean"):
            s = np.array([float(e[f"{m['predictor']}_{fn}"]) for e in eps])
            want = brute_auroc(s, bad) if 0 < bad.sum() < len(bad) else math.nan
            got = float(m[f"auroc_{fn}"])
            assert (math.isnan(want) and math.isnan(got)) or got == pytest.approx(want, abs=1e-5)
        assert 0.0 <= float(m["cue_on_heldout"]) <= 1.0  # held-out calibration ran
        rho = float(m["spearman_tick"])
        assert math.isnan(rho) or -1.0 <= rho <= 1.0
    assert "| demo v1 | mc_bank |" in (out / "report.md").read_text()


def test_report_names_a_bad_option(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                         ) -> None:
    code = main(["experiment", "uncertainty", "--data-dir", str(tmp_path / "nope")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "--data-dir" in err and len(err.splitlines()) == 1
    code = main(["experiment", "uncertainty", "--data-dir", str(tmp_path), "--n", "1"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "--n" in err and len(err.splitlines()) == 1
