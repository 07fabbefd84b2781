"""``dataset export --lerobot``: the v3.0 layout read back with pyarrow, and — where an
interpreter with ``lerobot`` is at hand — loaded with LeRobot's own ``LeRobotDataset``.

lerobot cannot share the project's venv (lerobot 0.4.x pins torch < 2.11; this project
pins torch 2.13), so the loader runs in the interpreter that ``AEROLEARN_LEROBOT_PYTHON``
names, or in-process when lerobot is importable here."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest

from aerolearn.cli import main
from aerolearn.core.types import EpisodeKind, GamepadState, Sample, Source, StartPose
from aerolearn.data.buffer import SampleColumns
from aerolearn.data.dataset import DatasetWriter, EpisodeMeta, build_record, load_dataset

NAMES = ("pad_rel_x_m", "pad_rel_y_m", "altitude_m")
# (source index, kind, frames, frames the human flew: all for a demo, a window otherwise)
EPISODES = ((0, EpisodeKind.DEMONSTRATION, 40), (1, EpisodeKind.DEMONSTRATION, 35),
            (3, EpisodeKind.AUTONOMOUS, 50), (4, EpisodeKind.AUTONOMOUS, 30))


def _human(kind: EpisodeKind, f: int, ep: int) -> bool:
    return kind == EpisodeKind.DEMONSTRATION or (ep == 3 and 10 <= f < 22)


def make_dataset(root: Path) -> None:
    """A small recorded dataset: demonstrations, an intervention, a hands-off rollout, and
    a gap in the episode numbers (episode 2 deleted)."""
    w = DatasetWriter(root, NAMES, 50.0)
    start = 0
    for ep, kind, n in EPISODES:
        samples = []
        for f in range(n):
            human = _human(kind, f, ep)
            samples.append(Sample(
                t_s=100.0 * ep + 0.02 * f, episode_index=ep, frame_index=f, kind=kind,
                source=Source.HUMAN if human else Source.POLICY,
                state=(2.0 - 0.05 * f, 0.5 * np.sin(f), 3.0 - 0.04 * f),
                action=(0.1 * ep + 0.01 * f, -0.02 * f, 0.3, 0.0),
                human_action=(0.1 * ep + 0.01 * f, -0.02 * f, 0.3, 0.0) if human
                else (0.0,) * 4, uncertainty=0.001 * f))
        cols = SampleColumns.from_samples(samples, len(NAMES))
        rec = build_record(cols, ep, kind, EpisodeMeta(), None, interrupted=False,
                           dataset_from_index=start)
        w.write_episode(cols, rec)
        start += n


@pytest.fixture
def exported(tmp_path: Path) -> tuple[Path, Path]:
    src, out = tmp_path / "dataset", tmp_path / "lerobot"
    make_dataset(src)
    assert main(["dataset", "export", "--lerobot", str(out), str(src)]) == 0
    return src, out


def test_layout_and_values(exported: tuple[Path, Path]) -> None:
    src, out = exported
    info = json.loads((out / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 50
    assert isinstance(info["fps"], int)
    assert info["total_episodes"] == 4 and info["total_frames"] == 155
    for p in ("meta/tasks.parquet", "meta/episodes/chunk-000/file-000.parquet",
              "meta/stats.json", "data/chunk-000/file-000.parquet"):
        assert (out / p).is_file(), p
    data = pq.read_table(out / "data/chunk-000/file-000.parquet").to_pydict()
    source = load_dataset(src)
    assert data["episode_index"] == [i for i, c in enumerate(source) for _ in range(len(c))]
    np.testing.assert_array_equal(np.array(data["action"], np.float32),
                                  np.concatenate([c.action for c in source]))
    flag = np.array(data["complementary_info.is_intervention"])
    assert flag.sum() == 12  # the 12 human ticks of the autonomous episode 3 only
    assert data["index"] == list(range(155)) and data["timestamp"][1] == pytest.approx(0.02)
    eps = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pydict()
    assert eps["aerolearn/episode_index"] == [0, 1, 3, 4]
    assert eps["dataset_to_index"] == [40, 75, 125, 155]
    stats = json.loads((out / "meta/stats.json").read_text())
    assert stats["action"]["count"] == [155] and len(stats["observation.state"]["mean"]) == 3


LOADER = r"""
import json, sys
from lerobot.datasets.lerobot_dataset import LeRobotDataset
ds = LeRobotDataset("local/aerolearn", root=sys.argv[1])
rows = [ds[i] for i in range(len(ds))]
print(json.dumps({
    "num_episodes": ds.num_episodes, "num_frames": ds.num_frames, "fps": ds.fps,
    "episode_index": [int(r["episode_index"]) for r in rows],
    "action": [r["action"].tolist() for r in rows],
    "is_intervention": [float(r["complementary_info.is_intervention"]) for r in rows],
    "task": rows[0]["task"],
}))
"""


def _lerobot_python() -> str | None:
    named = os.environ.get("AEROLEARN_LEROBOT_PYTHON")
    if named:
        return named
    return sys.executable if importlib.util.find_spec("lerobot") is not None else None


def _load_with_lerobot(out: Path, tmp_path: Path) -> dict[str, object] | None:
    """What LeRobot's own loader reads from ``out``; None where lerobot is not at hand."""
    python = _lerobot_python()
    if python is None:
        return None
    env = {**os.environ, "HF_HOME": str(tmp_path / "hf"), "HF_HUB_OFFLINE": "1",
           "HF_DATASETS_CACHE": str(tmp_path / "hf_datasets")}
    env.pop("PYTHONPATH", None)  # lerobot's own venv, not this project's
    res = subprocess.run([python, "-c", LOADER, str(out)], capture_output=True, text=True,
                         env=env, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    return dict(json.loads(res.stdout.strip().splitlines()[-1]))


def _check_against_source(got: dict[str, Any], src: Path) -> None:
    source = load_dataset(src)
    assert got["num_episodes"] == len(source) and got["fps"] == 50
    assert got["num_frames"] == sum(len(c) for c in source)
    counts = np.bincount(got["episode_index"])
    assert counts.tolist() == [len(c) for c in source]
    np.testing.assert_allclose(np.array(got["action"]),
                               np.concatenate([c.action for c in source]), rtol=0, atol=0)
    want = np.concatenate([(c.source == Source.HUMAN) & (c.kind != EpisodeKind.DEMONSTRATION)
                           for c in source])
    assert np.array(got["is_intervention"]).astype(bool).tolist() == want.tolist()
    assert got["task"] == "land on the pad"


NO_LEROBOT = "lerobot not importable (set AEROLEARN_LEROBOT_PYTHON to a venv with it)"


def test_lerobot_loader_opens_it(exported: tuple[Path, Path], tmp_path: Path) -> None:
    src, out = exported
    got = _load_with_lerobot(out, tmp_path)
    if got is None:
        pytest.skip(NO_LEROBOT)
    _check_against_source(got, src)


async def test_export_of_a_daemon_recorded_session(tmp_path: Path) -> None:
    """Two autonomous episodes flown by the real daemon on the lockstep SITL; the operator
    takes over (trigger) from t = 1 s to 2 s of the first. The export flags exactly those
    human ticks; where lerobot is at hand its loader reads the same."""
    from dataclasses import replace

    from aerolearn.daemon.app import open_daemon
    from aerolearn.daemon.service import EpisodeSpec
    from aerolearn.daemon.settings import load_settings
    from aerolearn.gamepads.scripted import ScriptedGamepad
    from sitl.world.pad import PadConfig

    cfg = load_settings("configs/sitl.toml")
    cfg = replace(cfg, link=replace(cfg.link, sim=replace(cfg.link.sim, max_episode_s=2.5)),
                  run=replace(cfg.run, data_dir=str(tmp_path)))
    pad = ScriptedGamepad(script=[(0.0, GamepadState(t_s=0.0)),
                                  (1.0, GamepadState(t_s=0.0, forward=0.4, trigger=True)),
                                  (2.0, GamepadState(t_s=0.0))])
    start = StartPose(north_m=2.0, east_m=1.0, altitude_m=1.5, yaw_rad=0.3)

    async def session(d: Any) -> None:
        for seed in (1, 2):
            await d.fly_episode(EpisodeSpec(EpisodeKind.AUTONOMOUS, start, seed=seed,
                                            phase="t", pad=PadConfig(), controller="pid"))

    async with open_daemon(cfg, gamepad=pad) as d:
        await d.run(session)
    src, out = tmp_path / "dataset", tmp_path / "lerobot"
    assert main(["dataset", "export", "--lerobot", str(out), str(src)]) == 0
    source = load_dataset(src)
    human = [int((c.source == Source.HUMAN).sum()) for c in source]
    assert len(source) == 2 and human[0] >= 40 and human[1] == 0
    data = pq.read_table(out / "data/chunk-000/file-000.parquet").to_pydict()
    assert sum(data["complementary_info.is_intervention"]) == human[0]
    got = _load_with_lerobot(out, tmp_path)
    if got is not None:
        _check_against_source(got, src)


@pytest.mark.parametrize(("case", "needle"), [
    ("exists", "--lerobot"), ("not_dataset", "not a dataset folder"), ("empty", "no episodes"),
])
def test_bad_input_one_line_exit_2(case: str, needle: str, tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    src, out = tmp_path / "dataset", tmp_path / "out"
    if case == "exists":
        make_dataset(src)
        out.mkdir()
    elif case == "empty":
        DatasetWriter(src, NAMES, 50.0).write_meta()
    rc = main(["dataset", "export", "--lerobot", str(out), str(src)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and needle in err[0], err
    assert not (tmp_path / ".out.partial").exists()
