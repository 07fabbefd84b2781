"""``aerolearn experiment uncertainty --ray``: one Ray task per policy the report flies.

The report's roles (:func:`~aerolearn.experiments.uncertainty_report.roles`: demo v1 and
the newest R.A.I. policy) are independent but for the cue thresholds, which come from v1.
Each role is one task on one CPU: it receives what :func:`load_session` reads of the
session folder as bytes (``dataset/data``, ``dataset/meta`` and ``policies/``, put in
the object store once and shared by the tasks; the MCAP flight logs stay home), unpacks
it into a temporary folder of its own, loads the session and runs the serial code for its
role (:func:`~aerolearn.experiments.uncertainty_report.score_role`): it trains that role's
ensemble, flies and scores. v1's task also calibrates the thresholds with the ensemble it
has just trained, so no ensemble is trained twice; the driver applies them to both roles
(:func:`~aerolearn.experiments.uncertainty_report.assemble`) and writes the report exactly
as the serial run does. No shared filesystem is assumed.

Everything is seeded and a task runs with one torch/BLAS thread, so the scores equal the
serial run's when that has one thread too (``OMP_NUM_THREADS=1``, as the tests and the
Makefile set it). Session, progress lines and Ctrl-C are those of
:mod:`aerolearn.experiments.ray_engine`.
"""

from __future__ import annotations

import os
import socket
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from aerolearn.daemon.settings import AppConfig
from aerolearn.experiments.ray_engine import THREAD_ENV, drain, pack_dir, ray_session, unpack_dir
from aerolearn.experiments.uncertainty_data import load_session
from aerolearn.experiments.uncertainty_report import (
    ReportConfig,
    RoleScores,
    Scored,
    assemble,
    roles,
    score_role,
)

SHIPPED = ("dataset/data", "dataset/meta", "policies")  # what load_session reads


def session_files(data_dir: Path) -> dict[str, bytes]:
    """The files of ``data_dir`` a task needs, by relative POSIX path."""
    out: dict[str, bytes] = {}
    for sub in SHIPPED:
        out |= {f"{sub}/{rel}": data for rel, data in pack_dir(data_dir / sub).items()}
    return out


@dataclass(frozen=True)
class RolePayload:
    """What a task sends back: its role's scores and where/how long it ran."""

    index: int
    scores: RoleScores
    host: str
    task_s: float


def role_task(files: dict[str, bytes], cfg: AppConfig, rc: ReportConfig,
              index: int) -> RolePayload:
    """Unpack the session into a private temporary folder; score role ``index`` there."""
    from aerolearn.learning.uncertainty import pin_threads

    t0 = time.perf_counter()
    os.environ.update(THREAD_ENV)
    pin_threads()
    with tempfile.TemporaryDirectory(prefix=f"aerolearn-uncertainty{index}-") as tmp:
        unpack_dir(files, Path(tmp))
        session = load_session(Path(tmp), cfg)
        scores = score_role(session, index, cfg, rc, {}, log=False)
    return RolePayload(index, scores, socket.gethostname(), time.perf_counter() - t0)


def run_report_on_ray(data_dir: Path, cfg: AppConfig, rc: ReportConfig, address: str | None,
                      stream: TextIO | None = None) -> list[Scored]:
    """:func:`~aerolearn.experiments.uncertainty_report.run_report` as one task per role;
    a progress line per finished task on ``stream`` (default: stderr at call time)."""
    names = [name for name, _ in roles(load_session(data_dir, cfg))]  # refusals before Ray
    files = session_files(data_dir)
    with ray_session(address) as (ray, cpus):
        task = ray.remote(num_cpus=1)(role_task)
        files_ref, cfg_ref = ray.put(files), ray.put(cfg)
        pending = {task.remote(files_ref, cfg_ref, rc, i): (i, name)
                   for i, name in enumerate(names)}
        done = {pay.index: pay.scores for pay in drain(ray, pending, cpus, stream or sys.stderr)}
    return assemble([done[i] for i in range(len(names))])
