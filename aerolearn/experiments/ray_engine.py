"""``aerolearn experiment paper|scenarios --ray``: Ray tasks, locally or on a cluster.

The paper protocol: one task per seed (the unit the protocol resumes by). A task needs the
repository installed where it runs and nothing else: it receives the configuration as a
value and the seed folder's files as bytes (empty for a fresh seed, the partial folder for
an interrupted one), flies the seed in a temporary folder of its own with the serial code
(:func:`aerolearn.experiments.experiment.run_seed`), and returns every file of the finished
seed folder as bytes — no shared filesystem. The driver writes them into ``--out`` in the
serial layout, ``done.json`` last, as each task finishes; seeds already done are not
submitted again. Tables and figures are then written exactly as on the serial path.

The scenario suite: those seeds first, then one task per (seed, scenario) still to fly
(:func:`aerolearn.experiments.scenario_run.run_scenarios_on_ray`, which uses this
module's session, packing and :func:`drain`): it receives the finished seed folder (put in
the object store once per seed) and returns the scenario's ``seed_XXX/NAME.json`` document, which
the driver stores as it arrives, so the suite resumes per task.

The uncertainty report (:mod:`aerolearn.experiments.uncertainty_ray`): one task per policy
it flies (demo v1, the newest R.A.I.), each with the session's files as bytes.

Threads: every worker gets OMP/MKL/OpenBLAS = 1 (the job's runtime_env) and one torch
thread (the daemon pins it), as the serial run does; a task reserves one CPU.
Ctrl-C cancels the tasks in flight (killing their workers) and shuts Ray down.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import socket
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, TextIO

from aerolearn.core.errors import AerolearnError, ConfigError
from aerolearn.daemon.settings import AppConfig
from aerolearn.experiments.experiment import SeedSummary, run_seed, seed_dir

THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
OBJECT_STORE_MB = 512  # a seed's folder is a few MB; the store only carries those
INSTALL_HINT = "Ray is not installed: pip install 'aerolearn[ray]'"


# ---- the seed folder as data -----------------------------------------------------------

def pack_dir(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` by its relative POSIX path (empty if ``root`` is absent)."""
    if not root.is_dir():
        return {}
    return {p.relative_to(root).as_posix(): p.read_bytes()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _write_atomic(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.part")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def unpack_dir(files: dict[str, bytes], root: Path, *, last: str = "done.json") -> None:
    """Make ``root`` hold exactly ``files``: each written atomically, ``last`` written after
    every other file and stale files removed, so ``last`` marks a complete folder."""
    for rel in files:
        if Path(rel).is_absolute() or ".." in Path(rel).parts:
            raise ValueError(f"refusing path {rel!r} outside the seed folder")
    (root / last).unlink(missing_ok=True)
    for rel, data in files.items():
        if rel != last:
            _write_atomic(root / rel, data)
    if root.is_dir():
        for p in root.rglob("*"):
            if p.is_file() and p.relative_to(root).as_posix() not in files:
                p.unlink()
    if last in files:
        _write_atomic(root / last, files[last])


# ---- the task (runs on a Ray worker) ---------------------------------------------------

@dataclass(frozen=True)
class SeedPayload:
    """What a task sends back: the finished seed folder and where/how long it ran."""

    seed: int
    summary: SeedSummary
    files: dict[str, bytes]
    host: str
    task_s: float


class _Quiet:
    """The per-episode progress of a seed on a worker: nobody watches it there."""

    def step(self, seed: int, phase: str) -> None:
        return None


def seed_task(cfg: AppConfig, seed: int, files: dict[str, bytes]) -> SeedPayload:
    """Fly one seed in a private temporary folder (resuming from ``files``), return it."""
    t0 = time.perf_counter()
    os.environ.update(THREAD_ENV)
    with tempfile.TemporaryDirectory(prefix=f"aerolearn-seed{seed:03d}-") as tmp:
        root = seed_dir(Path(tmp), seed)
        unpack_dir(files, root)
        summary = asyncio.run(run_seed(cfg, seed, root, _Quiet()))
        out = pack_dir(root)
    return SeedPayload(seed, summary, out, socket.gethostname(), time.perf_counter() - t0)


# ---- the driver ------------------------------------------------------------------------

def import_ray(flag: str) -> ModuleType:
    """The ``ray`` module, or a one-line error naming ``flag``."""
    try:
        import ray
    except ImportError:
        raise ConfigError(flag, INSTALL_HINT) from None
    return ray


def check_address(address: str, timeout_s: float = 5.0) -> None:
    """Fail fast (one line) when ``host:port`` does not accept a TCP connection: ray.init
    would otherwise retry for a long time. ``auto`` is left to Ray."""
    if address == "auto":
        return
    hostport = address.split("://", 1)[-1]
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError("--ray-address", f"{address!r} is not HOST:PORT (e.g. 10.0.0.5:6379)")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise ConfigError("--ray-address", f"cannot reach {hostport}: "
                          f"{exc.strerror or exc or type(exc).__name__}") from None


def check_flags(address: str | None) -> None:
    """The checks of ``--ray`` / ``--ray-address`` that need no Ray start: Ray installed,
    the address well formed and reachable (each a one-line ConfigError naming the flag)."""
    import_ray("--ray-address" if address else "--ray")
    if address:
        check_address(address)


def local_cpus() -> int:
    """CPUs this process may run on (its affinity), else the machine's count."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


@contextlib.contextmanager
def ray_session(address: str | None) -> Iterator[tuple[ModuleType, int]]:
    """Ray started here (``address`` None: this machine's CPUs) or joined at ``address``;
    yields (ray, CPUs of the cluster); always shut down (disconnected) on exit."""
    flag = "--ray-address" if address else "--ray"
    ray = import_ray(flag)
    if address:
        check_address(address)
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    common: dict[str, Any] = dict(logging_level=logging.WARNING, log_to_driver=False,
                                  runtime_env={"env_vars": THREAD_ENV})
    try:
        if address:
            ray.init(address=address, **common)
        else:
            ray.init(address="local", num_cpus=local_cpus(), include_dashboard=False,
                     object_store_memory=OBJECT_STORE_MB * 1024 * 1024, **common)
    except (ConnectionError, RuntimeError, ValueError, TimeoutError) as exc:
        with contextlib.suppress(Exception):
            ray.shutdown()
        raise ConfigError(flag, f"Ray did not start: {exc}") from None
    try:
        yield ray, max(1, int(ray.cluster_resources().get("CPU", 1)))
    finally:
        ray.shutdown()


class TaskProgress:
    """done/total tasks, elapsed, and an ETA of mean task time × remaining / parallelism."""

    def __init__(self, total: int, parallelism: int, stream: TextIO = sys.stderr) -> None:
        self.total, self.parallelism, self.stream = total, max(1, parallelism), stream
        self.task_s: list[float] = []
        self.t0 = time.monotonic()
        self.tty = stream.isatty()

    def eta_s(self) -> float:
        left = self.total - len(self.task_s)
        if not self.task_s:
            return math.nan
        mean = sum(self.task_s) / len(self.task_s)
        return mean * left / min(self.parallelism, left) if left else 0.0

    def line(self, note: str = "") -> str:
        eta = self.eta_s()
        eta_txt = "—" if math.isnan(eta) else f"{eta:.0f} s"
        return (f"{len(self.task_s)}/{self.total} tasks  {time.monotonic() - self.t0:.0f} s "
                f"elapsed, eta {eta_txt}  ({self.parallelism} in parallel){note}")

    def finished(self, task_s: float, note: str = "") -> None:
        self.task_s.append(task_s)
        self._show(note, final=True)

    def tick(self) -> None:
        if self.tty:
            self._show("", final=False)

    def _show(self, note: str, *, final: bool) -> None:
        text = self.line(note)
        self.stream.write(f"\r{text:<100s}" if self.tty else text + "\n")
        if final and self.tty:
            self.stream.write("\n")
        self.stream.flush()


def _cause(exc: BaseException) -> BaseException:
    """The task's own exception out of Ray's wrapper (a ConfigError stays one line)."""
    as_cause = getattr(exc, "as_instanceof_cause", None)
    cause = getattr(exc, "cause", None)
    if isinstance(cause, BaseException):
        return cause
    return as_cause() if callable(as_cause) else exc


@dataclass(frozen=True)
class RayEngine:
    """Seed engine for :func:`aerolearn.experiments.experiment.run_experiment`: one Ray task
    per unfinished seed, on a local Ray (``address`` None) or the cluster at ``address``."""

    address: str | None = None

    @classmethod
    def checked(cls, address: str | None) -> RayEngine:
        """The engine, after the checks that need no Ray start (installed, reachable)."""
        check_flags(address)
        return cls(address)

    def __call__(self, cfg: AppConfig, out: Path, todo: list[int]) -> list[SeedSummary]:
        return run_seeds_on_ray(cfg, out, todo, self.address)


def _result(ray: ModuleType, ref: Any, label: str) -> Any:
    """A finished task's payload; its own exception re-raised, Ray's (a worker that died,
    a lost object) as one line naming the task (``label``: "seed 3", …)."""
    try:
        pay = ray.get(ref)
    except ray.exceptions.RayTaskError as exc:
        raise _cause(exc) from None
    except ray.exceptions.RayError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise AerolearnError(f"{label}: the Ray task failed: {first}") from None
    return pay


def drain(ray: ModuleType, pending: dict[Any, tuple[int, str]], cpus: int,
          stream: TextIO) -> Iterator[Any]:
    """Yield each task's payload (with ``host`` and ``task_s``) as it finishes (``pending``:
    ref → (id, label)), with a progress line per task; whatever is still pending when this
    stops (Ctrl-C, a failed task, the caller done) is cancelled, its worker killed."""
    progress = TaskProgress(len(pending), cpus, stream)
    stream.write(progress.line("  started") + "\n")
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            progress.tick()
            for ref in ready:
                _, label = pending.pop(ref)
                pay = _result(ray, ref, label)
                progress.finished(pay.task_s, f"  {label} on {pay.host} ({pay.task_s:.1f} s)")
                yield pay
    finally:
        for ref in pending:
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)


def run_seeds_on_ray(cfg: AppConfig, out: Path, todo: list[int], address: str | None,
                     stream: TextIO = sys.stderr) -> list[SeedSummary]:
    """Submit one task per seed in ``todo``; write each seed folder as its task returns."""
    summaries: list[SeedSummary] = []
    if not todo:
        return summaries
    with ray_session(address) as (ray, cpus):
        task = ray.remote(num_cpus=1)(seed_task)
        cfg_ref = ray.put(cfg)
        pending = {task.remote(cfg_ref, s, pack_dir(seed_dir(out, s))): (s, f"seed {s}")
                   for s in todo}
        for pay in drain(ray, pending, cpus, stream):
            unpack_dir(pay.files, seed_dir(out, pay.seed))
            summaries.append(pay.summary)
    return summaries
