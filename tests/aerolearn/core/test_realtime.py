"""Real-time hygiene: SCHED_FIFO (reset on fork), CPU pinning, the frozen heap, config checks.

Scheduling calls run in a scratch thread: on Linux they apply to the calling thread only,
so pytest's own thread is never changed.
"""

from __future__ import annotations

import gc
import os
import threading
import weakref
from collections.abc import Callable
from typing import Any, TypeVar

import pytest

from aerolearn.core.errors import ConfigError
from aerolearn.core.realtime import freeze_heap, set_cpus, set_priority, thaw_heap
from aerolearn.daemon.settings import RunConfig
from aerolearn.learning.features import FeatureSpec
from aerolearn.learning.trainer import BackgroundTrainer, TrainerConfig

T = TypeVar("T")
RESET = getattr(os, "SCHED_RESET_ON_FORK", 0)


def in_thread(fn: Callable[[], T]) -> T:
    out: list[Any] = []
    t = threading.Thread(target=lambda: out.append(fn()))
    t.start()
    t.join(10.0)
    assert out, "scratch thread did not finish"
    return out[0]  # type: ignore[no-any-return]


def test_priority_zero_leaves_scheduling_alone() -> None:
    def go() -> tuple[str, int]:
        return set_priority(0), os.sched_getscheduler(0)

    msg, policy = in_thread(go)
    assert msg == "normal scheduling" and policy == os.SCHED_OTHER


def test_fifo_is_reported_as_the_kernel_sees_it_and_not_inherited_by_new_threads() -> None:
    def go() -> tuple[str, int, int, int]:
        msg = set_priority(10)
        child = in_thread(lambda: os.sched_getscheduler(0))
        return msg, os.sched_getscheduler(0), os.sched_getparam(0).sched_priority, child

    msg, policy, prio, child_policy = in_thread(go)
    if msg.startswith("SCHED_FIFO priority 10"):
        assert policy & ~RESET == os.SCHED_FIFO and prio == 10
        assert child_policy == os.SCHED_OTHER  # reset on fork: executor threads stay normal
    else:  # no CAP_SYS_NICE here: refused loudly, the thread flies at normal priority
        assert "refused" in msg and policy == os.SCHED_OTHER


def test_cpu_pinning_applies_to_the_calling_thread_and_a_bad_cpu_is_refused_not_raised() -> None:
    mine = os.sched_getaffinity(0)
    cpu = min(mine)

    def go() -> tuple[str, set[int], set[int]]:
        msg = set_cpus([cpu])
        child = in_thread(lambda: os.sched_getaffinity(0))
        return msg, os.sched_getaffinity(0), child

    msg, pinned, child = in_thread(go)
    assert msg == f"CPUs [{cpu}]" and pinned == {cpu} and child == {cpu}
    assert os.sched_getaffinity(0) == mine  # pytest's thread untouched
    refused = in_thread(lambda: set_cpus([1023]))
    assert "refused" in refused


class _Node:
    def __init__(self) -> None:
        self.me = self  # a reference cycle: only the cyclic collector frees it


def test_frozen_cycles_wait_for_the_thaw() -> None:
    node = _Node()
    ref = weakref.ref(node)
    try:
        assert freeze_heap() > 0
        del node
        gc.collect()
        assert ref() is not None  # frozen: a full collection does not walk it
    finally:
        thaw_heap()
    gc.collect()
    assert ref() is None and gc.get_freeze_count() == 0


@pytest.mark.parametrize(
    ("make", "key"),
    [
        (lambda: RunConfig(cpus=(0, 0)), "cpus"),
        (lambda: RunConfig(cpus=(-1,)), "cpus"),
        (lambda: RunConfig(realtime_priority=100), "realtime_priority"),
        (lambda: TrainerConfig(worker_cpus=(2000,)), "worker_cpus"),
    ],
)
def test_bad_realtime_config_names_the_key(make: Callable[[], object], key: str) -> None:
    with pytest.raises(ConfigError) as err:
        make()
    assert err.value.key == key


async def test_trainer_worker_runs_on_its_cpus() -> None:
    cpu = max(os.sched_getaffinity(0))
    cfg = TrainerConfig(worker_cpus=(cpu,), worker_nice=5)
    async with BackgroundTrainer(cfg, features=FeatureSpec("none")) as tr:
        assert tr.worker_pid is not None
        assert os.sched_getaffinity(tr.worker_pid) == {cpu}
        with open(f"/proc/{tr.worker_pid}/stat") as f:
            nice = int(f.read().rsplit(")", 1)[1].split()[16])
        assert nice == os.getpriority(os.PRIO_PROCESS, 0) + 5


@pytest.mark.parametrize("name", ["px4.toml", "rosflight.toml", "sitl-mavlink.toml", "sitl.toml"])
def test_shipped_daemon_configs_load_whole(name: str) -> None:
    from aerolearn.daemon.settings import load_settings

    cfg = load_settings(f"configs/{name}")
    hardware = name in ("px4.toml", "rosflight.toml")
    assert (cfg.run.realtime_priority > 0) == hardware  # the lockstep SITL needs no FIFO
    assert cfg.run.gc_freeze
