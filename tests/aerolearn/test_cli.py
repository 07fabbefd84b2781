"""The command line: bad configuration is refused with the key named, never a traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from aerolearn.errors import ConfigError
from aerolearn.settings import load_settings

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
    assert "[trainer.lr]" in proc.stderr and "> 0" in proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout


def test_shipped_configs_load() -> None:
    for path in sorted(Path("configs").glob("*.toml")):
        if path.name == "vehicle.toml":
            continue
        cfg = load_settings(path)
        assert cfg.link is not None, path
