"""``aerolearn replay`` (issue 12 item 5) on the lockstep session of ``flown_session``:
episodes 0 and 1 are demonstrations (human authority throughout), episode 2 was flown by
policy v1 (policy authority throughout).

What the daemon records on a policy tick is the MC-dropout mean of 1000 passes over a
per-episode mask bank, so the replay reproduces it statistically (MC mode, bound
6σ√(2/T) per tick and axis), not bit for bit; dropout off gives the deterministic pass,
which differs from the MC mean by the network's dropout bias (see
aerolearn/experiments/replay.py)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from aerolearn.cli import main
from aerolearn.core.types import Source
from aerolearn.daemon.settings import load_settings
from aerolearn.data.dataset import episode_files, read_episode
from aerolearn.experiments.replay import mc_bound, replay_columns, rms_table
from aerolearn.learning.checkpoint import Checkpoint, PolicyStore

T = 1000  # the daemon's [policy] mc_samples in configs/sitl.toml


def _load(root: Path, episode: int) -> tuple[object, Checkpoint]:
    cfg = load_settings("configs/sitl.toml")
    assert cfg.policy.mc_samples == T
    cols = read_episode(episode_files(root / "dataset")[episode])
    ckpt = PolicyStore(root / "policies", cfg.policy, cfg.features).load(1)
    return cols, ckpt


def test_mc_replay_reproduces_the_recorded_policy_mean(flown_session: Path) -> None:
    cols, ckpt = _load(flown_session, 2)
    r = replay_columns(cols, ckpt, mc_samples=T, seed=3)
    assert r.recorded_versions == (1,) and (r.source == Source.POLICY).all()
    bound = mc_bound(r)
    assert bound is not None and np.isfinite(bound).all() and (bound > 0).all()
    diff = np.abs(r.action - r.recorded_mean)
    assert (diff <= bound).all(), float((diff / bound).max())
    # The executed command of a policy tick is that mean after the envelope: the same
    # bound holds against it wherever the envelope passed the mean through unchanged.
    unclamped = np.isclose(r.command, r.recorded_mean, rtol=0, atol=1e-7).all(axis=1)
    assert unclamped.sum() > len(unclamped) // 2
    assert (np.abs(r.action - r.command)[unclamped] <= bound[unclamped]).all()
    # The replayed uncertainty estimates the same quantity (relative MC error ~√(2/T)).
    assert r.uncertainty is not None
    rel = np.abs(r.uncertainty - r.recorded_uncertainty) / r.recorded_uncertainty
    assert float(np.median(rel)) < 6 * np.sqrt(2 / T)


def test_the_bound_catches_a_replay_of_other_observations(flown_session: Path) -> None:
    """The same policy fed the episode's states in reverse order: far outside the bound,
    so the test above can fail."""
    cols, ckpt = _load(flown_session, 2)
    rev = replace(cols, state=cols.state[::-1].copy())
    r = replay_columns(rev, ckpt, mc_samples=T, seed=3)
    bound = mc_bound(r)
    assert bound is not None
    assert (np.abs(r.action - r.recorded_mean) > bound).mean() > 0.5


def test_dropout_off_is_the_deterministic_pass(flown_session: Path) -> None:
    cols, ckpt = _load(flown_session, 2)
    a = replay_columns(cols, ckpt)
    b = replay_columns(cols, ckpt)
    np.testing.assert_array_equal(a.action, b.action)
    np.testing.assert_array_equal(a.action, ckpt.model.predict(cols.state.astype(np.float64)))
    assert a.uncertainty is None and a.std is None
    # Dropout bias, not MC noise: larger than the MC bound somewhere, yet inside the
    # policy's own MC spread (measured ≤ 1.04 σ on this session; asserted 2 σ).
    gap = np.abs(a.action - a.recorded_mean)
    assert (gap > 6 * a.recorded_std * np.sqrt(2 / T)).any()
    assert (gap <= 2 * a.recorded_std).all(), float((gap / a.recorded_std).max())


def test_rms_split_by_authority(flown_session: Path) -> None:
    cols, ckpt = _load(flown_session, 0)
    r = replay_columns(cols, ckpt)
    rows = {label: (n, v) for label, n, v in rms_table(r)}
    assert rows["vs command, human ticks"][0] == len(cols)  # a demo: all human
    assert "vs command, policy ticks" not in rows
    n, v = rows["vs command, human ticks"]
    want = np.sqrt(np.mean((r.action - cols.action.astype(np.float64)) ** 2, axis=0))
    np.testing.assert_allclose(v, want)
    assert rows["vs recorded policy mean"][0] == 0  # no policy existed during the demos


def test_cli_replay_report_and_plot(flown_session: Path, tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    png = tmp_path / "replay.png"
    assert main(["replay", "2", "--data-dir", str(flown_session), "--mc-samples", str(T),
                 "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    ticks = len(read_episode(episode_files(flown_session / "dataset")[2]))
    assert f"episode 2 (autonomous, {ticks} ticks, policy live: v1) replayed through v1" in out
    assert f"{4 * ticks} of {4 * ticks} tick-axes" in out
    assert "human ticks" not in out and "uncertainty replayed" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["replay", "0", "--data-dir", str(flown_session), "--policy",
                 str(flown_session / "policies"), "--version", "1"]) == 0
    out = capsys.readouterr().out
    assert "vs command, human ticks" in out and "dropout off" in out
