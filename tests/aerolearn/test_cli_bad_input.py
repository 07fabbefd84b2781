"""Bad input through the real CLI entry point: exit 2, one stderr line naming the key or
option, no traceback (issue 11 "Bad input", issue 12 item 7).

Every case runs ``aerolearn.cli.main([...])`` in-process; the few that need a separate
process (a FIFO that would hang a broken reader, a read-only mount in a user namespace)
run ``python -m aerolearn.cli`` with a timeout.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from aerolearn.cli import _parser, main

pytestmark = pytest.mark.faults  # the fault-injection suite (tests/faults/README.md)

ROOT = Path(__file__).resolve().parents[2]
Setup = Callable[[Path], None]


def _toml(text: str | bytes) -> Setup:
    def setup(tmp: Path) -> None:
        data = text if isinstance(text, bytes) else text.replace("{tmp}", str(tmp)).encode()
        (tmp / "c.toml").write_bytes(data)

    return setup


def _suite(text: str) -> Setup:
    def setup(tmp: Path) -> None:
        (tmp / "s.toml").write_text(text)

    return setup


def _dataset_without_episodes(tmp: Path) -> None:
    (tmp / "empty" / "data").mkdir(parents=True)


def _file_in_the_way(tmp: Path) -> None:
    (tmp / "f").write_text("not a folder")


def _nothing(tmp: Path) -> None:
    return None


def _one_episode_no_policy(tmp: Path) -> None:
    """A data dir whose dataset/ holds episode 0 (3 ticks) and which has no policies/."""
    from aerolearn.core.types import EpisodeKind, Sample, Source
    from aerolearn.data.buffer import SampleColumns
    from aerolearn.data.dataset import DatasetWriter, EpisodeMeta, build_record

    names = ("pad_x_forward_m", "pad_y_right_m", "altitude_m")
    cols = SampleColumns.from_samples(
        [Sample(0.02 * f, 0, f, EpisodeKind.DEMONSTRATION, Source.HUMAN, (1.0, 0.0, 2.0),
                (0.1, 0.0, 0.2, 0.0)) for f in range(3)], 3)
    DatasetWriter(tmp / "d" / "dataset", names, 50.0).write_episode(
        cols, build_record(cols, 0, EpisodeKind.DEMONSTRATION, EpisodeMeta(), None,
                           interrupted=False, dataset_from_index=0))


RUN = ["run", "--config", "{tmp}/c.toml", "--data-dir", "{tmp}/run"]

# name: (setup, argv, what stderr must contain — the key or option first)
CASES: dict[str, tuple[Setup, list[str], tuple[str, ...]]] = {
    # the configuration file itself (issue 11: tracebacks)
    "config not UTF-8": (_toml(b"[run]\nseed = 1\n# \xff\xfe\n"), RUN,
                         ("[--config]", "not UTF-8", "line 3")),
    "config nested 5000 deep": (_toml("a = " + "[" * 5000 + "]" * 5000 + "\n"), RUN,
                                ("[--config]", "nested too deep")),
    "config a directory": (_nothing, ["run", "--config", "{tmp}"], ("[--config]", "directory")),
    "config missing": (_nothing, ["run", "--config", "{tmp}/nope.toml"],
                       ("[--config]", "not found")),
    "vehicle_file a directory": (_toml('[link.sim]\nvehicle_file = "{tmp}"\n'), RUN,
                                 ("[link.sim.vehicle_file]", "not a regular file")),
    "data_dir empty": (_toml('[run]\ndata_dir = ""\n'), ["run", "--config", "{tmp}/c.toml"],
                       ("[run.data_dir]", "empty")),
    "--data-dir empty": (_toml(""), ["run", "--config", "{tmp}/c.toml", "--data-dir", ""],
                         ("[--data-dir]", "empty")),
    "--data-dir under a file": (_file_in_the_way, ["run", "--data-dir", "{tmp}/f/run"],
                                ("[--data-dir]", "not a writable folder")),
    # late or misnamed (issue 11)
    "calibrate_quantiles above 1": (
        _toml("[cue_levels]\ncalibrate_quantiles = [0.5, 2.0, 3.0]\n"), RUN,
        ("[cue_levels.calibrate_quantiles[1]]", "quantile")),
    "buzzer_threshold 0": (_toml("[cue_levels]\nbuzzer_threshold = 0\n"), RUN,
                           ("[cue_levels.buzzer_threshold]",)),
    "moving_speed_mps 30": (_toml("[session]\nmoving_speed_mps = 30.0\n"), RUN,
                            ("[session.moving_speed_mps]", "m/s")),
    # silently accepted nonsense (issue 11)
    "dropout_p 0": (_toml("[policy]\ndropout_p = 0.0\n"), RUN,
                    ("[policy.dropout_p]", "MC-dropout")),
    "dropout_layers 0": (_toml("[policy]\ndropout_layers = 0\n"), RUN,
                         ("[policy.dropout_layers]", "MC-dropout")),
    "lr 1e300": (_toml("[trainer]\nlr = 1e300\n"), RUN, ("[trainer.lr]", "allowed")),
    "tolerance 1e12": (_toml("[trainer]\ntolerance = 1e12\n"), RUN,
                       ("[trainer.tolerance]", "gate")),
    "envelope speed 1e12": (_toml("[envelope]\nmax_horizontal_mps = 1e12\n"), RUN,
                            ("[envelope.max_horizontal_mps]", "m/s")),
    "geofence 1e12": (_toml("[envelope]\ngeofence_half_m = 1e12\n"), RUN,
                      ("[envelope.geofence_half_m]", "line of sight")),
    "ceiling 1e12": (_toml("[envelope]\nceiling_m = 1e12\n"), RUN,
                     ("[envelope.ceiling_m]", "400 ft")),
    "fsync_interval_s 1e12": (_toml("[journal]\nfsync_interval_s = 1e12\n"), RUN,
                              ("[journal.fsync_interval_s]", "1 s")),
    "deadline 1e12": (_toml("[run]\ninference_deadline_s = 1e12\n"), RUN,
                      ("[run.inference_deadline_s]",)),
    "episode wall time 1e12": (_toml("[run]\nmax_episode_wall_s = 1e12\n"), RUN,
                               ("[run.max_episode_wall_s]",)),
    "sensor rate 1e12 Hz": (_toml("[link.sim.sensors]\nmocap_hz = 1e12\n"), RUN,
                            ("[link.sim.sensors.mocap_hz]", "Hz")),
    "inner-loop gain 0": (_toml("[link.sim.inner_loop]\nrate_p = 0.0\n"), RUN,
                          ("[link.sim.inner_loop.rate_p]", "uncontrolled")),
    "inner-loop gain 1e12": (_toml("[link.sim.inner_loop]\natt_p = 1e12\n"), RUN,
                             ("[link.sim.inner_loop.att_p]", "unstable")),
    "rollouts 30": (_toml("[session]\nrollouts = 30\n"), RUN,
                    ("[session.rollouts]", "6 distinct start poses")),
    "link timeout 1e12": (_toml('[link]\ntype = "mavsdk"\nconnect_timeout_s = 1e12\n'), RUN,
                          ("[link.connect_timeout_s]",)),
    "table missing its required key": (
        _toml('[link]\ntype = "rosflight"\n[link.reef.u]\nki = 0.1\n'), RUN,
        ("[link.reef.u.kp]", "missing")),
    "link not a table": (_toml('link = "x"\n'), RUN, ("[link]", "must be a table")),
    "link type a list": (_toml("[link]\ntype = [1, 2]\n"), RUN, ("[link.type]", "allowed")),
    "gamepad mapping_file a directory": (
        _toml('[link]\ntype = "mavsdk"\n[gamepad]\ntype = "pygame"\nmapping_file = "{tmp}"\n'),
        RUN, ("[gamepad.mapping_file]", "not a regular file")),
    "remote url in config": (_toml('[link]\ntype = "mavsdk"\nurl = "udpin://10.1.2.3:14540"\n'),
                             RUN, ("[link.url]", "allow_remote")),
    # command-line options (issue 12 item 7)
    "--seed -1": (_nothing, ["run", "--seed", "-1"], ("--seed", ">= 0")),
    "experiment --seeds 0": (_nothing, ["experiment", "paper", "--seeds", "0",
                                        "--out", "{tmp}/paper"], ("--seeds", "1..100")),
    "scenarios --seeds 0": (_nothing, ["experiment", "scenarios", "--seeds", "0",
                                       "--out", "{tmp}/sc"], ("--seeds", "1..100")),
    "scenarios unknown suite": (_nothing, ["experiment", "scenarios", "--suite", "nope",
                                           "--out", "{tmp}/sc"], ("[--suite]", "no suite 'nope'",
                                                                  "smoke")),
    "scenarios bad key": (_suite("[scenario.gusts]\nwind = { gust_sd = 1.0 }\n"),
                          ["experiment", "scenarios", "--suite", "{tmp}/s.toml", "--out",
                           "{tmp}/sc"], ("{tmp}/s.toml", "[scenario.gusts.wind.gust_sd]",
                                         "unknown key")),
    "scenarios bad value": (_suite("[scenario.far]\nstarts = { r_min_m = 20.0 }\n"),
                            ["experiment", "scenarios", "--suite", "{tmp}/s.toml", "--out",
                             "{tmp}/sc"], ("[scenario.far.starts.r_min_m]", "geofence")),
    # evaluate --scenario (the unknown scenario: experiments/test_evaluate_scenario.py)
    "evaluate --scenario with --pad": (_nothing, ["evaluate", "{tmp}/pol", "--scenario",
                                                  "nominal", "--pad", "moving"],
                                       ("[--pad]", "not with --scenario")),
    "evaluate --scenario with --serial": (_nothing, ["evaluate", "{tmp}/pol", "--scenario",
                                                     "nominal", "--serial"],
                                          ("[--serial]", "not with --scenario", "batched")),
    "evaluate --suite without --scenario": (_nothing, ["evaluate", "{tmp}/pol", "--suite",
                                                       "smoke"], ("[--suite]", "--scenario")),
    "evaluate --scenario unknown suite": (_nothing, ["evaluate", "{tmp}/pol", "--scenario",
                                                     "nominal", "--suite", "nope"],
                                          ("[--suite]", "no suite 'nope'", "smoke")),
    "train --epochs 0": (_dataset_without_episodes, ["train", "{tmp}/empty", "--out",
                                                     "{tmp}/pol", "--epochs", "0"],
                         ("--epochs", "1..100000")),
    "train on an empty dataset": (_dataset_without_episodes,
                                  ["train", "{tmp}/empty", "--out", "{tmp}/pol"],
                                  ("{tmp}/empty", "0 human samples")),
    "calibrate without a policy": (_dataset_without_episodes,
                                   ["calibrate", "{tmp}/empty", "--policies", "{tmp}/pol"],
                                   ("{tmp}/pol", "no usable policy")),
    "dataset info on a non-dataset": (_nothing, ["dataset", "info", "{tmp}"],
                                      ("not a dataset folder",)),
    "unknown option": (_nothing, ["run", "--bogus"], ("unrecognized arguments: --bogus",)),
    # flight logs and replay (issue 12 item 5)
    "flight_log_mcap not a bool": (_toml('[run]\nflight_log_mcap = "yes"\n'), RUN,
                                   ("[run.flight_log_mcap]",)),
    "export --mcap from a non-dataset": (_nothing, ["dataset", "export", "--mcap",
                                                    "{tmp}/logs", "{tmp}"],
                                         ("{tmp}", "not a dataset folder")),
    "export --mcap from an empty dataset": (_dataset_without_episodes,
                                            ["dataset", "export", "--mcap", "{tmp}/logs",
                                             "{tmp}/empty"], ("{tmp}/empty", "no episodes")),
    "replay a missing episode": (_one_episode_no_policy,
                                 ["replay", "7", "--data-dir", "{tmp}/d"],
                                 ("EPISODE 7", "{tmp}/d/dataset", "episodes: 0..0")),
    "replay without a policy": (_one_episode_no_policy, ["replay", "0", "--data-dir", "{tmp}/d"],
                                ("--policy", "{tmp}/d/policies")),
    "replay a non-dataset": (_nothing, ["replay", "0", "--data-dir", "{tmp}"],
                             ("--data-dir", "not a dataset folder")),
    "replay --mc-samples 1": (_one_episode_no_policy,
                              ["replay", "0", "--data-dir", "{tmp}/d", "--mc-samples", "1"],
                              ("--mc-samples", "at least 2")),
    "replay --plot into a missing folder": (_one_episode_no_policy,
                                            ["replay", "0", "--data-dir", "{tmp}/d", "--plot",
                                             "{tmp}/no/such/r.png"], ("--plot", "folder")),
    "replay episode -1": (_nothing, ["replay", "-1"], ("episode", ">= 0")),
    "export --mcap and --lerobot": (_nothing, ["dataset", "export", "--mcap", "{tmp}/a",
                                               "--lerobot", "{tmp}/b", "{tmp}"],
                                    ("--lerobot", "not allowed with", "--mcap")),
    "fly --seed -1": (_nothing, ["fly", "--seed", "-1"], ("--seed", ">= 0")),
    "fly config missing": (_nothing, ["fly", "--config", "{tmp}/nope.toml"], ("[--config]",)),
    "fly abort unknown": (_toml('[fly]\nabort = "crash"\n'),
                          ["fly", "--config", "{tmp}/c.toml", "--data-dir", "{tmp}/run"],
                          ("[fly.abort]", "hold")),
    "fly --data-dir under a file": (_file_in_the_way, ["fly", "--data-dir", "{tmp}/f/run"],
                                    ("--data-dir",)),
    "sitl remote address": (_nothing, ["sitl", "--mavlink", "udpout:10.0.0.1:14540"],
                            ("[--mavlink]", "--allow-remote", "allow_remote")),
    "sitl speed factor nan": (_nothing, ["sitl", "--speed-factor", "nan"],
                              ("--speed-factor",)),
}


def _fill(items: tuple[str, ...] | list[str], tmp: Path) -> list[str]:
    return [s.replace("{tmp}", str(tmp)) for s in items]


def assert_one_line(rc: int, err: str, wanted: list[str]) -> None:
    assert rc == 2, err
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    for w in wanted:
        assert w in lines[0], (w, lines[0])


@pytest.mark.parametrize("name", list(CASES))
def test_bad_input_is_one_line_exit_2(name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                      monkeypatch: pytest.MonkeyPatch) -> None:
    setup, argv, wanted = CASES[name]
    setup(tmp_path)
    monkeypatch.chdir(tmp_path)  # relative defaults (runs/...) land in the test's folder
    rc = main(_fill(argv, tmp_path))
    assert_one_line(rc, capsys.readouterr().err, _fill(wanted, tmp_path))
    if name == "train --epochs 0":
        assert not (tmp_path / "pol").exists()  # no new version, not even the folder


def test_gpiozero_without_a_pin_library(tmp_path: Path) -> None:
    """A fresh process on a machine without GPIO (gpiozero's pin factory is process-global,
    and its fallback chain warns on stderr): still one line saying how to fix it."""
    (tmp_path / "c.toml").write_text('[cues]\ntype = "gpiozero"\n')
    env = {k: v for k, v in os.environ.items() if k != "GPIOZERO_PIN_FACTORY"}
    proc = subprocess.run([sys.executable, "-m", "aerolearn.cli", *_fill(RUN, tmp_path)],
                          capture_output=True, text=True, timeout=300, cwd=ROOT,
                          env={**env, "PYTHONPATH": str(ROOT)})
    assert_one_line(proc.returncode, proc.stderr,
                    [f"{tmp_path}/c.toml: [cues.type]", "lgpio", "GPIOZERO_PIN_FACTORY=mock"])


def test_plot_refuses_a_folder_without_datasets(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    """docs/results ships tables and figures but no datasets: plot must not overwrite them."""
    out = tmp_path / "results"
    shutil.copytree(ROOT / "docs" / "results", out)
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert any(p.suffix == ".png" for p in before)
    rc = main(["plot", str(out)])
    assert_one_line(rc, capsys.readouterr().err, [str(out / "seed_000" / "dataset"),
                                                  "nothing written"])
    after = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before


async def test_open_daemon_names_the_data_dir_it_cannot_create(tmp_path: Path) -> None:
    """The app's own mkdir (used by the experiment, not only the CLI) names [run.data_dir]."""
    from dataclasses import replace

    from aerolearn.core.errors import ConfigError
    from aerolearn.daemon.app import open_daemon
    from aerolearn.daemon.settings import load_settings

    (tmp_path / "f").write_text("a file")
    cfg = load_settings("configs/sitl.toml")
    cfg = replace(cfg, run=replace(cfg.run, data_dir=str(tmp_path / "f" / "run")))
    with pytest.raises(ConfigError) as err:
        async with open_daemon(cfg):
            pass
    assert err.value.key == "run.data_dir" and "not a writable folder" in str(err.value)


# ---- help -------------------------------------------------------------------------------

def _parsers() -> list[object]:
    import argparse

    from sitl.endpoints.cli import _parser as sitl_parser

    todo: list[argparse.ArgumentParser] = [_parser(), sitl_parser()]
    seen = []
    while todo:
        p = todo.pop()
        seen.append(p)
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                todo.extend(a.choices.values())
    return seen


def test_every_option_has_help_and_shows_its_default() -> None:
    import argparse

    parsers = _parsers()
    assert len(parsers) >= 9  # aerolearn, its 7 commands, dataset info, aerolearn sitl
    for p in parsers:
        assert isinstance(p, argparse.ArgumentParser)
        text = " ".join(p.format_help().split())
        for a in p._actions:
            if isinstance(a, argparse._HelpAction | argparse._SubParsersAction):
                continue
            assert a.help, f"{p.prog} {a.dest}: no help text"
            if a.default is not None and not isinstance(a.default, bool):
                assert f"(default: {a.default})" in text, f"{p.prog} {a.dest}: default not shown"
            elif isinstance(a.default, bool) or a.default is None and a.option_strings:
                # store_true flags and "from the config" options say what happens without them
                assert "default" in a.help or a.required, f"{p.prog} {a.dest}: no default"


def test_sitl_help_shows_the_endpoint_options(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sitl", "--help"]) == 0
    out = capsys.readouterr().out
    for opt in ("--mavlink", "--gcs", "--board", "--speed-factor", "--allow-remote",
                "--duration", "rosflight", "aerolearn sitl demo"):
        assert opt in out, opt


# ---- the cases that need their own process -------------------------------------------------

def _cli(args: list[str], *, prefix: tuple[str, ...] = (), shell: str | None = None
         ) -> subprocess.CompletedProcess[str]:
    cmd = [*prefix, "sh", "-c", shell] if shell else [sys.executable, "-m", "aerolearn.cli", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})


def test_config_fifo_is_refused_not_read(tmp_path: Path) -> None:
    """A FIFO with no writer blocks open() or read(); the CLI must refuse it at once."""
    fifo = tmp_path / "c.toml"
    os.mkfifo(fifo)
    proc = _cli(["run", "--config", str(fifo), "--data-dir", str(tmp_path / "run")])
    assert_one_line(proc.returncode, proc.stderr, ["[--config]", "not a regular file"])


def _userns_available() -> bool:
    if shutil.which("unshare") is None:
        return False
    return subprocess.run(["unshare", "-rm", "true"], capture_output=True).returncode == 0


@pytest.mark.parametrize("existing", [False, True], ids=["mkdir", "dataset-lock"])
def test_read_only_data_dir(tmp_path: Path, existing: bool) -> None:
    """A read-only filesystem (EROFS), mounted in a user namespace: the data dir cannot be
    created, or its dataset/.lock cannot be written. Root ignores file modes, so chmod would
    not show this."""
    if not _userns_available():
        pytest.skip("needs unshare -rm (user and mount namespaces) for a read-only mount")
    mnt = tmp_path / "ro"
    mnt.mkdir()
    py = f"{sys.executable} -m aerolearn.cli run --data-dir {mnt}/run"
    if existing:
        script = (f"mount -t tmpfs tmpfs {mnt} && mkdir -p {mnt}/run/dataset && "
                  f"mount -o remount,ro {mnt} && exec {py}")
    else:
        script = f"mount -t tmpfs -o ro tmpfs {mnt} && exec {py}"
    proc = _cli([], prefix=("unshare", "-rm"), shell=script)
    assert_one_line(proc.returncode, proc.stderr,
                    ["[--data-dir]", "not a writable folder", "Read-only file system"])
