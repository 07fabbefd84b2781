"""The command line: bad configuration is refused with the key named, never a traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from aerolearn.core.errors import ConfigError
from aerolearn.daemon.settings import load_settings

BAD = {
    "unknown key": ("[trainer]\nepochz = 3\n", "trainer.epochz"),
    "out of range": ("[trainer]\ninitial_epochs = 0\n", "trainer.initial_epochs"),
    "wrong type": ('[run]\ntick_hz = "fast"\n', "run.tick_hz"),
    "bad link": ('[link]\ntype = "carrier-pigeon"\n', "link.type"),
    "bad backend": ('[cues]\ntype = "laser"\n', "cues.type"),
    "nested": (
        '[link]\ntype = "sim"\n[link.sim.pad]\nspeed_mps = -1.0\n',
        "link.sim.pad.speed_mps",
    ),
    "unknown table": ("[trainr]\nlr = 1\n", "trainr"),
    "not toml": ("[run\n", "<file>"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_config_names_the_key(tmp_path: Path, name: str) -> None:
    text, key = BAD[name]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_settings(path)
    assert f"[{key}]" in str(err.value)
    assert str(path) in str(err.value)


def test_bad_config_exits_nonzero_without_traceback(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("[trainer]\nlr = -1.0\n")
    proc = subprocess.run(
        [sys.executable, "-m", "aerolearn.cli", "run", "--config", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "[trainer.lr]" in proc.stderr and "allowed: [1e-07, 1.0]" in proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout


def test_shipped_configs_load() -> None:
    for path in sorted(Path("configs").glob("*.toml")):
        if path.name == "vehicle.toml":
            continue
        cfg = load_settings(path)
        assert cfg.link is not None, path


SMALL = """
[session]
demos = 2
rollouts = 1
intervention_episodes = 0
final_rollouts = false
live_status = false
[trainer]
initial_epochs = 3
[policy]
mc_samples = 200
"""


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "aerolearn.cli", *args],
                          capture_output=True, text=True, timeout=300)


def test_run_then_dataset_info_calibrate_and_offline_train(tmp_path: Path) -> None:
    cfg = tmp_path / "small.toml"
    cfg.write_text(SMALL)
    run = tmp_path / "run"
    proc = _cli("run", "--config", str(cfg), "--data-dir", str(run))
    assert proc.returncode == 0, proc.stderr
    assert "rollout" in proc.stdout and "on pad" in proc.stdout

    info = _cli("dataset", "info", str(run / "dataset"))
    assert info.returncode == 0, info.stderr
    assert "episodes: 3 (demonstration 2, autonomous 1" in info.stdout

    cal = _cli("calibrate", str(run / "dataset"), "--policies", str(run / "policies"),
               "--config", str(cfg))
    assert cal.returncode == 0, cal.stderr
    assert "led_thresholds = [" in cal.stdout and "buzzer_threshold = " in cal.stdout

    out = tmp_path / "offline"
    tr = _cli("train", str(run / "dataset"), "--out", str(out), "--config", str(cfg),
              "--epochs", "2")
    assert tr.returncode == 0, tr.stderr
    assert (out / "v000001").is_dir() and "v1 live" in tr.stdout

    bad = _cli("dataset", "info", str(tmp_path / "nowhere"))
    assert bad.returncode == 2 and "not a dataset folder" in bad.stderr
