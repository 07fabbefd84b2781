"""``aerolearn experiment uncertainty --ray``: one Ray task per policy on a local Ray with
2 CPUs gives the serial report — the scores bit for bit, ``metrics.csv``, ``episodes.csv``
and ``report.md`` byte for byte; the flags; one-line refusals."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from aerolearn.cli import main
from aerolearn.experiments import ray_engine, uncertainty_ray, uncertainty_report
from aerolearn.experiments.uncertainty_report import PREDICTORS, Scored

pytest.importorskip("ray", reason="the [ray] extra is not installed")  # CI installs it (dev)

SMALL = ["--n", "6", "--samples", "20", "--every", "10", "--members", "2",
         "--ensemble-epochs", "1", "--max-episode-s", "8", "--cal-n", "3"]
TEXT = ("metrics.csv", "episodes.csv", "report.md")


def _same(a: Scored, b: Scored) -> bool:
    ra, rb = a.rollouts, b.rollouts
    return ((a.policy, a.predictor, a.thresholds, a.heldout, ra.reason)
            == (b.policy, b.predictor, b.thresholds, b.heldout, rb.reason)
            and all(np.array_equal(x, y, equal_nan=True) for x, y in (
                (a.u, b.u), (ra.bad, rb.bad), (ra.r_cm, rb.r_cm), (ra.episode, rb.episode),
                (ra.t_s, rb.t_s), (ra.x, rb.x), (ra.action, rb.action),
                (ra.demo_action, rb.demo_action))))


def test_the_report_on_ray_is_the_serial_one(
        uncertainty_session: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    got: dict[str, list[Scored]] = {}

    def spy(name: str, module: object, attr: str) -> None:
        real = getattr(module, attr)

        def call(*args: object, **kw: object) -> list[Scored]:
            got[name] = real(*args, **kw)
            return got[name]

        monkeypatch.setattr(module, attr, call)

    spy("serial", uncertainty_report, "run_report")
    spy("ray", uncertainty_ray, "run_report_on_ray")
    monkeypatch.setattr(ray_engine, "local_cpus", lambda: 2)
    base = ["experiment", "uncertainty", "--data-dir", str(uncertainty_session), *SMALL]
    assert main([*base, "--out", str(tmp_path / "serial")]) == 0
    capsys.readouterr()
    assert main([*base, "--out", str(tmp_path / "ray"), "--ray"]) == 0
    err = capsys.readouterr().err
    assert "2/2 tasks" in err and "(2 in parallel)" in err
    assert "demo v1 on " in err and "R.A.I. v" in err, err
    serial, on_ray = got["serial"], got["ray"]
    assert len(serial) == len(on_ray) == 2 * len(PREDICTORS)
    assert [_same(a, b) for a, b in zip(serial, on_ray, strict=True)] == [True] * len(serial)
    for name in TEXT:
        a, b = ((tmp_path / d / name).read_bytes() for d in ("serial", "ray"))
        assert a == b, name


def test_the_task_gets_what_load_session_reads(uncertainty_session: Path) -> None:
    files = uncertainty_ray.session_files(uncertainty_session)
    assert any(r.startswith("dataset/data/") and r.endswith(".parquet") for r in files)
    assert "dataset/meta/episodes.jsonl" in files
    assert any(r.startswith("policies/") and r.endswith("weights.safetensors") for r in files)
    assert not any(r.startswith("dataset/flightlogs/") for r in files)  # not needed there


def test_the_flags_are_in_the_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["experiment", "uncertainty", "--help"]) == 0
    out = capsys.readouterr().out
    assert "--ray " in out and "--ray-address ADDR" in out


def _folder(tmp_path: Path) -> Path:
    root = tmp_path / "session"
    for sub in ("dataset", "policies"):
        (root / sub).mkdir(parents=True)
    return root


@pytest.mark.parametrize(("flags", "expect"), [
    (["--ray-address", "127.0.0.1:1"], ("[--ray-address]", "cannot reach")),
    (["--ray-address", "no-port-here"], ("[--ray-address]", "HOST:PORT")),
])
def test_bad_ray_address_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                     flags: list[str], expect: tuple[str, ...]) -> None:
    argv = ["experiment", "uncertainty", "--data-dir", str(_folder(tmp_path)),
            "--out", str(tmp_path / "o"), *flags]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and all(e in err for e in expect), err
    assert not (tmp_path / "o" / "metrics.csv").exists()


def test_ray_flags_without_ray_installed(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now fails as if absent
    root = _folder(tmp_path)
    for flag in (["--ray"], ["--ray-address", "127.0.0.1:6379"]):
        argv = ["experiment", "uncertainty", "--data-dir", str(root),
                "--out", str(tmp_path / "o"), *flag]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"[{flag[0]}]" in err and "aerolearn[ray]" in err, err
