"""[session] baselines: the classical controllers flown after the static session."""

from __future__ import annotations

from dataclasses import replace

import pytest

from aerolearn.core.errors import ConfigError
from aerolearn.core.types import EpisodeKind
from aerolearn.daemon.settings import SessionConfig, load_settings
from aerolearn.experiments.session import static_protocol


def test_baseline_phases_fly_the_rollout_starts() -> None:
    cfg = load_settings("configs/sitl.toml")
    cfg = replace(cfg, session=replace(cfg.session, baselines=("pid", "mrac")))
    phases = static_protocol(cfg)
    by = {p.name: p for p in phases}
    assert [p.name for p in phases][-2:] == ["pid", "mrac"]
    for name in ("pid", "mrac"):
        assert by[name].kind is EpisodeKind.BASELINE and by[name].controller == name
        assert by[name].starts == by["rollout"].starts and by[name].train_epochs == 0


def test_unknown_baselines_are_refused_naming_the_key() -> None:
    with pytest.raises(ConfigError) as err:
        SessionConfig(baselines=("pid", "nope"))
    assert err.value.key == "baselines" and "nope" in str(err.value)
    assert load_settings("configs/px4-sih.toml").session.baselines == ("pid", "lqr", "mrac")
