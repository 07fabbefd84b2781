"""Figures of an experiment, drawn from a small synthetic experiment directory."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import struct
from pathlib import Path

import numpy as np
import pytest
from matplotlib.collections import LineCollection
from matplotlib.container import ErrorbarContainer

from aerolearn.core.errors import AerolearnError
from aerolearn.core.types import EpisodeKind, Source
from aerolearn.data.buffer import SampleColumns
from aerolearn.data.dataset import DatasetWriter, EpisodeMeta, build_record, episode_path
from aerolearn.experiments import plot_data, plots
from aerolearn.experiments.results import EpisodeRow

STATE_NAMES = ("a_m", "b_m")
HUMAN_UNCERTAINTY = 9.0  # far above every policy value: would show if human ticks were coloured
N = 40
DT = 0.02
# (phase, condition, pad, sources): sources "policy", "human", "mixed", "baseline", "none"
PHASES: tuple[tuple[str, str, str, str], ...] = (
    ("demo", "Demo", "static", "human"), ("rollout", "Rollout", "static", "policy"),
    ("rollout", "Rollout", "static", "none"), ("intervene", "Interventions", "static", "mixed"),
    ("rai", "R.A.I.", "static", "policy"), ("rai", "R.A.I.", "static", "policy"),
    ("pid", "PID", "static", "baseline"),
    ("moving_pid", "PID", "moving", "baseline"),
    ("moving_before", "Policy (stationary)", "moving", "policy"),
    ("moving_after", "Policy (adapted)", "moving", "policy"),
)


def _columns(ep: int, how: str, moving: bool, seed: int) -> SampleColumns:
    c = SampleColumns.empty(N, len(STATE_NAMES))
    for f in dataclasses.fields(c):
        getattr(c, f.name)[...] = 0
    t = np.arange(N) * DT
    c.t_s[:], c.episode_index[:], c.frame_index[:] = t, ep, np.arange(N)
    src = {"policy": Source.POLICY, "none": Source.FAILSAFE, "human": Source.HUMAN,
           "mixed": Source.POLICY, "baseline": Source.BASELINE}[how]
    c.source[:] = src
    c.uncertainty[:] = np.nan
    if how in ("policy", "mixed"):
        c.uncertainty[:] = 0.004 + 0.001 * ep + 1e-4 * seed + 1e-5 * np.arange(N)
    if how == "mixed":
        c.source[10:25] = Source.HUMAN
        c.uncertainty[10:25] = HUMAN_UNCERTAINTY
    c.truth_pad_pos_ned_m[:, 0] = 0.25 * t if moving else 0.0
    c.truth_pad_pos_ned_m[:, 2] = -0.1
    start = np.array([1.0 + 0.1 * ep, -1.5, -2.0])
    end = c.truth_pad_pos_ned_m[-1] + np.array([0.02 * ep, -0.01 * ep, -0.12])
    c.truth_vehicle_pos_ned_m[:] = start + np.linspace(0, 1, N)[:, None] * (end - start)
    return c


def _row(seed: int, ep: int, phase: str, condition: str, pad: str,
         uncertainty: float) -> EpisodeRow:
    landed = phase != "moving_pid"
    x, y = (0.0, 0.0) if not landed else (2.0 * ep + seed, -1.0 * ep)
    return EpisodeRow(
        seed=seed, phase=phase, condition=condition, pad=pad, episode_index=ep,
        controller="x", start_north_m=1.0, start_east_m=-1.5, start_alt_m=2.0, landed=landed,
        on_pad=landed, x_cm=x if landed else math.nan, y_cm=y if landed else math.nan,
        r_cm=math.hypot(x, y) if landed else math.nan, touchdown_mps=0.2, duration_s=N * DT,
        reason="touchdown" if landed else "timeout", mean_uncertainty=uncertainty,
        interventions=int(phase == "intervene"), intervention_s=0.3, policy_version=1)


def _write_seed(out: Path, seed: int) -> Path:
    root = out / f"seed_{seed:03d}"
    writer = DatasetWriter(root / "dataset", STATE_NAMES, 1 / DT)
    rows = []
    for ep, (phase, condition, pad, how) in enumerate(PHASES):
        cols = _columns(ep, how, pad == "moving", seed)
        rec = build_record(cols, ep, EpisodeKind.AUTONOMOUS, EpisodeMeta(), None,
                           interrupted=False, dataset_from_index=ep * N)
        writer.write_episode(cols, rec)
        pol = cols.uncertainty[cols.source != Source.HUMAN]
        pol = pol[np.isfinite(pol)]
        rows.append(_row(seed, ep, phase, condition, pad,
                         float(pol.mean()) if pol.size else math.nan))
    with (root / "episodes.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(dataclasses.asdict(rows[0])))
        w.writeheader()
        w.writerows(dataclasses.asdict(r) for r in rows)
    (root / "done.json").write_text(json.dumps({"seed": seed}))
    return root


@pytest.fixture
def experiment(tmp_path: Path) -> Path:
    _write_seed(tmp_path, 0)
    _write_seed(tmp_path, 1)
    (tmp_path / "seed_002").mkdir()  # unfinished seed: no done.json, ignored
    return tmp_path


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR"
    return struct.unpack(">II", head[16:24])


def test_cmd_plot_writes_every_figure_as_a_valid_png(experiment: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    assert plots.cmd_plot(str(experiment)) == 0
    printed = capsys.readouterr().out.split()
    names = ["landing_static.png", "trajectories_uncertainty.png", "moving_pad.png",
             "uncertainty_per_episode.png", "landing_error_by_seed.png"]
    assert printed == [str(experiment / n) for n in names]
    for n in names:
        w, h = _png_size(experiment / n)
        assert 900 <= w <= 4000 and 600 <= h <= 2500, (n, w, h)
        assert (experiment / n).stat().st_size > 20_000
    assert not list(experiment.glob(".*.tmp"))


def test_no_finished_seed_is_a_clear_error(tmp_path: Path) -> None:
    (tmp_path / "seed_000").mkdir()
    with pytest.raises(AerolearnError, match="no finished seed"):
        plots.plot_experiment(tmp_path)


def test_finished_seeds_skips_unfinished_and_aside_folders(experiment: Path) -> None:
    aside = experiment / "seed_000.interrupted-1"
    aside.mkdir()
    (aside / "done.json").write_text("{}")
    assert [r.seed for r in plot_data.finished_seeds(experiment)] == [0, 1]


def _expected_policy_range(seed: int, episodes: list[int]) -> tuple[float, float]:
    vals = []
    for ep in episodes:
        how = PHASES[ep][3]
        if how in ("policy", "mixed"):
            c = _columns(ep, how, False, seed)
            vals.append(c.uncertainty[c.source != Source.HUMAN])
    v = np.concatenate(vals)
    return float(v.min()), float(v.max())


def test_trajectory_colour_scale_is_the_range_of_the_plotted_policy_ticks(experiment: Path) -> None:
    run = plot_data.finished_seeds(experiment)[0]
    panels = [(c, plot_data.load_tracks(run, c, "static"))
              for c in ("Rollout", "Interventions", "R.A.I.")]
    assert [len(ts) for _, ts in panels] == [2, 1, 2]
    lo, hi = _expected_policy_range(0, [1, 2, 3, 4, 5])
    assert plot_data.colour_limits(t for _, ts in panels for t in ts) == pytest.approx((lo, hi))
    fig = plots.trajectories_figure(panels, 0)
    coloured = [c for ax in fig.axes for c in ax.collections
                if isinstance(c, LineCollection) and c.get_array() is not None]
    assert len(coloured) == 4  # the all-failsafe rollout has no coloured ticks
    for c in coloured:
        assert c.get_clim() == pytest.approx((lo, hi))
        assert float(np.max(np.asarray(c.get_array()))) < HUMAN_UNCERTAINTY  # human: grey
    bar = [ax for ax in fig.axes if ax.get_ylabel() == plots.UNCERTAINTY_LABEL]
    assert len(bar) == 1 and bar[0].get_ylim() == pytest.approx((lo, hi))
    starts = [np.asarray(ln.get_xydata())[0] for ln in fig.axes[0].lines
              if ln.get_marker() == "o"]
    assert starts[0] == pytest.approx((-1.5, 1.1))  # episode 1 starts 1.1 m north, 1.5 m west


def test_episodes_without_policy_ticks_leave_a_note_and_no_colour_bar(experiment: Path) -> None:
    run = plot_data.finished_seeds(experiment)[0]
    only_failsafe = [t for t in plot_data.load_tracks(run, "Rollout", "static")
                     if not t.coloured.any()]
    assert len(only_failsafe) == 1 and plot_data.colour_limits(only_failsafe) is None
    fig = plots.trajectories_figure([("Rollout", only_failsafe), ("R.A.I.", [])], 0)
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert "no policy ticks with an uncertainty" in texts
    assert "no R.A.I. episodes stored" in texts
    assert not any(ax.get_ylabel() == plots.UNCERTAINTY_LABEL for ax in fig.axes)
    fig.savefig(experiment / "x.png")  # still renders


def test_missing_moving_conditions_get_a_note(experiment: Path) -> None:
    run = plot_data.finished_seeds(experiment)[0]
    tracks = {c: plot_data.load_tracks(run, c, "moving") for c in ("PID", "Policy (adapted)")}
    assert len(tracks["PID"]) == 1 and len(tracks["Policy (adapted)"]) == 1
    fig = plots.moving_figure(tracks, 0)
    texts = {t.get_text() for ax in fig.axes for t in ax.texts}
    assert {"no MRAC attempts stored", "no LQR attempts stored",
            "no Policy (stationary) attempts stored"} <= texts
    pid = tracks["PID"][0]
    assert pid.pad_ne_m[-1, 0] == pytest.approx(0.25 * (N - 1) * DT, rel=1e-5)  # world frame


def test_unreadable_episode_is_skipped(experiment: Path) -> None:
    episode_path(experiment / "seed_000" / "dataset", 5).write_bytes(b"not parquet")
    run = plot_data.finished_seeds(experiment)[0]
    assert [t.episode_index for t in plot_data.load_tracks(run, "R.A.I.", "static")] == [4]
    assert len(plots.plot_experiment(experiment)) == 5


def test_landing_means_are_drawn_east_right_north_up(experiment: Path) -> None:
    runs = plot_data.finished_seeds(experiment)
    fig = plots.landing_figure(runs)
    rai = [r for run in runs for r in run.rows if r.condition == "R.A.I."]
    for ax in fig.axes[:2]:
        (bars,) = [b for b in ax.containers if isinstance(b, ErrorbarContainer)
                   and str(b.get_label()).startswith("R.A.I.")]
        x, y = (np.asarray(v) for v in bars.lines[0].get_data())
        assert float(x[0]) == pytest.approx(np.mean([r.y_cm for r in rai]))  # east
        assert float(y[0]) == pytest.approx(np.mean([r.x_cm for r in rai]))  # north
    texts = fig.texts[0].get_text()
    assert "no touchdowns: MRAC, LQR" in texts


def test_seed_error_points_are_per_seed_radial_means(experiment: Path) -> None:
    runs = plot_data.finished_seeds(experiment)
    pts = plot_data.seed_error_points(runs)
    for run in runs:
        rs = [r.r_cm for r in run.rows if r.condition == "Rollout"]
        assert pts["Rollout"][run.seed] == pytest.approx(np.mean(rs))
    assert pts["MRAC"] == {}


def test_uncertainty_positions_keep_session_order_and_drop_non_policy_episodes(
        experiment: Path) -> None:
    pos = plot_data.uncertainty_positions(plot_data.finished_seeds(experiment))
    assert list(pos) == [1, 3, 4, 5, 8, 9]  # demo, failsafe-only rollout, baselines dropped
    assert [x for x, _ in pos.values()] == list(range(6))
    assert [p for _, p in pos.values()] == ["rollout", "intervene", "rai", "rai",
                                            "moving_before", "moving_after"]


def test_tick_paths_give_each_tick_a_polyline_through_it() -> None:
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]])
    p = plot_data.tick_paths(xy)
    assert p.shape == (3, 3, 2)
    np.testing.assert_allclose(p[:, 1], xy)
    np.testing.assert_allclose(p[:-1, 2], p[1:, 0])  # consecutive ticks join up
    np.testing.assert_allclose(p[0, 0], xy[0])
    np.testing.assert_allclose(p[-1, 2], xy[-1])
