"""The paper experiment on Ray (issue 13, item 1): a reduced 2-seed run serially and as Ray
tasks on a local Ray gives the same seed folders, byte for byte, except the wall-clock
fields (``done.json`` wall_s, a policy's created_unix_s and fit_wall_s, an episode's
wall_start_unix_s in its Parquet and flight-log metadata and meta/*.jsonl, and so a file's
sha256 there; the ticks and flight-log messages are compared byte for byte); resuming per
task; Ctrl-C; bad flags.

The lockstep runs are deterministic (same seeds, one torch/BLAS thread everywhere), so the
comparison is exact: Parquet ticks, episode hashes, weights, tables. The wall-clock fields
differ between any two runs, serial or not, and are the only thing left out.
"""

from __future__ import annotations

import io
import json
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from aerolearn.cli import main
from aerolearn.daemon.settings import AppConfig, load_settings
from aerolearn.experiments.experiment import quick_config, run_experiment, run_serial
from aerolearn.experiments.ray_engine import RayEngine, TaskProgress, pack_dir, unpack_dir

pytest.importorskip("ray", reason="the [ray] extra is not installed")  # CI installs it (dev)

ROOT = Path(__file__).resolve().parents[3]
WALL_CLOCK = {"done.json": ("wall_s",), "meta.json": ("created_unix_s", "fit_wall_s")}
EPISODE_WALL = ("wall_start_unix_s", "sha256")  # an episode's start, and so its file's hash
FIT_TIME = re.compile(r" in \d+\.\d s:")  # "trained 3 epochs on 1328 samples in 0.1 s: …"


def _cfg() -> AppConfig:
    """The quick protocol cut further (15 episodes a seed), still with every phase."""
    cfg = quick_config(load_settings("configs/sitl.toml"))
    return replace(cfg, session=replace(cfg.session, demos=2, rollouts=1),
                   link=replace(cfg.link, sim=replace(cfg.link.sim, max_episode_s=15.0)))


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    serial, on_ray = tmp_path_factory.mktemp("serial"), tmp_path_factory.mktemp("ray")
    run_experiment(_cfg(), serial, seeds=2)
    run_experiment(_cfg(), on_ray, seeds=2, engine=RayEngine())
    return serial, on_ray


def _parquet_without_wall_clock(data: bytes) -> bytes:
    """The ticks as Arrow IPC bytes (NaN-exact), the metadata without the wall-clock keys."""
    table = pq.read_table(io.BytesIO(data))
    meta = dict(table.schema.metadata or {})
    for k, v in meta.items():
        if v.startswith(b"{"):
            doc = json.loads(v)
            meta[k] = json.dumps({x: y for x, y in doc.items() if x not in EPISODE_WALL}).encode()
    sink = pa.BufferOutputStream()
    table = table.replace_schema_metadata(meta)
    with pa.ipc.new_stream(sink, table.schema) as w:
        w.write_table(table)
    return bytes(sink.getvalue().to_pybytes())


def _mcap_without_wall_clock(data: bytes) -> object:
    """A flight log's messages (topic, time, bytes) and metadata without the wall clock."""
    from mcap.reader import make_reader

    reader = make_reader(io.BytesIO(data))
    messages = [(ch.topic, m.log_time, m.data) for _, ch, m in reader.iter_messages()]
    meta = [(r.name, {k: v for k, v in r.metadata.items() if k not in EPISODE_WALL})
            for r in reader.iter_metadata()]
    return messages, meta


def _drop_wall_clock(name: str, data: bytes) -> object:
    if name.endswith(".mcap"):
        return _mcap_without_wall_clock(data)
    if name.endswith(".parquet"):
        return _parquet_without_wall_clock(data)
    if name.endswith(".jsonl"):
        return [{k: v for k, v in json.loads(line).items() if k not in EPISODE_WALL}
                for line in data.decode().splitlines() if line.strip()]
    keys = WALL_CLOCK.get(name)
    if keys is None:
        return data
    doc = json.loads(data)

    def strip(v: object) -> object:
        if isinstance(v, str):
            return FIT_TIME.sub(" in … s:", v)
        if isinstance(v, dict):
            return {k: strip(x) for k, x in v.items() if k not in keys}
        return [strip(x) for x in v] if isinstance(v, list) else v

    return strip(doc)


def _seed_files(out: Path, seed: int) -> dict[str, object]:
    files = pack_dir(out / f"seed_{seed:03d}")
    return {rel: _drop_wall_clock(Path(rel).name, data) for rel, data in files.items()}


@pytest.mark.parametrize("seed", [0, 1])
def test_each_seed_is_bit_identical_to_the_serial_run(runs: tuple[Path, Path], seed: int) -> None:
    serial, on_ray = (_seed_files(out, seed) for out in runs)
    assert sorted(serial) == sorted(on_ray)
    assert sum(r.endswith(".parquet") for r in serial) >= 10
    assert any(r.endswith("weights.safetensors") for r in serial)
    different = [rel for rel in serial if serial[rel] != on_ray[rel]]
    assert different == []
    hashes = [json.loads(line)["sha256"] for line in
              (runs[1] / f"seed_{seed:03d}/dataset/meta/episodes.jsonl").read_text().splitlines()]
    assert len(hashes) == json.loads((runs[1] / f"seed_{seed:03d}/done.json").read_bytes())[
        "episodes"]


def test_tables_are_identical(runs: tuple[Path, Path]) -> None:
    serial, on_ray = runs
    for name in ("results.csv", "results.md"):
        assert (serial / name).read_bytes() == (on_ray / name).read_bytes(), name


def test_resume_per_task(runs: tuple[Path, Path], tmp_path: Path) -> None:
    """A done seed is not resubmitted; an unfinished one's folder is shipped to its task,
    which continues it exactly as the serial run continues it (here every episode is stored:
    both re-read them and fly nothing) and returns the whole folder — the marker file made
    the round trip."""
    _, on_ray = runs
    done0 = on_ray / "seed_000" / "done.json"
    before = done0.stat().st_mtime_ns
    seed1 = on_ray / "seed_001"
    (seed1 / "done.json").unlink()
    (seed1 / "episodes.csv").unlink()
    serial = tmp_path / "serial"
    unpack_dir(pack_dir(seed1), serial / "seed_001")
    (seed1 / "marker.txt").write_text("shipped")
    (summary,) = run_experiment(_cfg(), on_ray, seeds=2, engine=RayEngine())
    assert summary.seed == 1 and done0.stat().st_mtime_ns == before
    assert (seed1 / "marker.txt").read_text() == "shipped"
    (seed1 / "marker.txt").unlink()
    run_serial(_cfg(), serial, [1])
    assert _seed_files(on_ray, 1) == _seed_files(serial, 1)


def test_unpack_makes_the_folder_exactly_the_payload(tmp_path: Path) -> None:
    (tmp_path / "stale").mkdir()
    (tmp_path / "stale" / "old.bin").write_bytes(b"x")
    (tmp_path / "done.json").write_text("{}")
    files = {"a/b.txt": b"1", "done.json": b'{"seed": 3}'}
    unpack_dir(files, tmp_path)
    assert pack_dir(tmp_path) == files
    with pytest.raises(ValueError, match="outside"):
        unpack_dir({"../escape": b""}, tmp_path)


def test_eta_is_mean_task_time_times_remaining_over_parallelism() -> None:
    p = TaskProgress(total=5, parallelism=2, stream=io.StringIO())
    assert p.line().endswith("eta —  (2 in parallel)")
    p.finished(10.0)
    p.finished(20.0)
    assert p.eta_s() == pytest.approx(15.0 * 3 / 2)
    p.finished(30.0)
    p.finished(40.0)  # one left: it runs alone
    assert p.eta_s() == pytest.approx(25.0)
    p.finished(50.0)
    assert p.eta_s() == 0.0 and p.line().startswith("5/5 tasks")


def _free_tcp_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize(("flags", "expect"), [
    (["--ray-address", "127.0.0.1:{port}"], ("[--ray-address]", "cannot reach")),
    (["--ray-address", "no-port-here"], ("[--ray-address]", "HOST:PORT")),
])
def test_bad_ray_address_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                     flags: list[str], expect: tuple[str, ...]) -> None:
    argv = ["experiment", "paper", "--quick", "--seeds", "1", "--out", str(tmp_path / "o"),
            *(f.format(port=_free_tcp_port()) for f in flags)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and all(e in err for e in expect), err
    assert not (tmp_path / "o" / "seed_000").exists()


def test_ray_flags_without_ray_installed(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now fails as if absent
    for flag in (["--ray"], ["--ray-address", "127.0.0.1:6379"]):
        argv = ["experiment", "paper", "--quick", "--seeds", "1", "--out",
                str(tmp_path / "o"), *flag]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"[{flag[0]}]" in err and "aerolearn[ray]" in err, err


def _group_members(pgid: int) -> list[int]:
    found = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(stat[2]) == pgid:
                found.append(int(d))
    return found


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_ctrl_c_cancels_the_tasks_and_shuts_ray_down(tmp_path: Path) -> None:
    """Ctrl-C as a terminal sends it (to the whole process group) while tasks run: exit 130
    with one line, no seed marked done, no Ray process of the run left behind."""
    argv = [sys.executable, "-m", "aerolearn.cli", "experiment", "paper", "--quick",
            "--seeds", "2", "--ray", "--out", str(tmp_path / "o")]
    with subprocess.Popen(argv, cwd=ROOT, stderr=subprocess.PIPE, text=True,
                          start_new_session=True,
                          preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL)) as proc:
        rc, err = _interrupt_while_running(proc)
    assert rc == 130 and err.strip().splitlines()[-1] == "aerolearn: interrupted", err
    assert not list((tmp_path / "o").glob("seed_*/done.json"))
    deadline = time.monotonic() + 30
    while _group_members(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.5)
    assert _group_members(proc.pid) == []


def _interrupt_while_running(proc: subprocess.Popen[str]) -> tuple[int, str]:
    """Wait for the first progress line, then Ctrl-C the process group; (rc, stderr)."""
    try:
        assert proc.stderr is not None
        for line in proc.stderr:  # Ray is up and the tasks are submitted
            if "tasks" in line:
                break
        else:
            raise AssertionError(f"no progress line; exit {proc.wait(timeout=10)}")
        time.sleep(2.0)  # let the workers start flying
        os.killpg(proc.pid, signal.SIGINT)
        rc = proc.wait(timeout=90)
        return rc, proc.stderr.read()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


def test_the_scenario_suite_on_ray_gives_the_serial_documents(
        runs: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The smoke suite over a finished seed: one Ray task per (seed, scenario), the
    documents equal to the serial ones but for their wall time; then resuming flies nothing.
    (One seed: the paper protocol above covers the seed dimension on Ray.)"""
    import shutil

    from aerolearn.experiments.scenario_run import run_scenarios
    from aerolearn.experiments.scenarios import REPO, load_suite

    cfg = _cfg()
    suite = load_suite("smoke", cfg.link.sim, REPO)  # type: ignore[attr-defined]
    serial, on_ray = tmp_path / "serial", tmp_path / "ray"
    for dst in (serial, on_ray):
        shutil.copytree(runs[0], dst)
    run_scenarios(cfg, serial, 1, suite)
    err = io.StringIO()
    from aerolearn.experiments import scenario_run

    real = scenario_run.run_scenarios_on_ray
    calls: list[list[tuple[int, str]]] = []

    def spy(cfg_: AppConfig, out: Path, jobs: list[tuple[int, str]], suite_: object,
            address: str | None, stream: object = err) -> object:
        calls.append(list(jobs))
        return real(cfg_, out, jobs, suite_, address, stream=err)

    monkeypatch.setattr(scenario_run, "run_scenarios_on_ray", spy)
    run_scenarios(cfg, on_ray, 1, suite, use_ray=True)
    run_scenarios(cfg, on_ray, 1, suite, use_ray=True)  # all stored: no task
    names = [sc.name for sc in suite.scenarios]
    assert calls == [[(0, n) for n in names], []]
    assert f"{len(names)}/{len(names)} tasks" in err.getvalue()
    for s in range(1):
        for n in names:
            a, b = (json.loads((root / "scenarios" / f"seed_{s:03d}" / f"{n}.json").read_text())
                    for root in (serial, on_ray))
            assert a.pop("wall_s") > 0 and b.pop("wall_s") > 0
            assert a == b, (s, n)
    assert ((serial / "scenarios" / "summary.json").read_text()
            == (on_ray / "scenarios" / "summary.json").read_text())
