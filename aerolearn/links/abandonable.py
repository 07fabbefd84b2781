"""Blocking calls that may never return, run so that they cannot hang the daemon.

A flight-stack library's blocking call on a dead link can block for good (seen: MAVSDK
4.1's ``Action.hold`` after a radio cut). Run in the event loop's default executor, such
a call pins a worker thread, and ``asyncio.run`` waits for that executor at exit —
forever. :func:`call_abandonable` runs the call in a daemon thread of its own instead:
the caller waits at most ``timeout_s``; a call that overruns is abandoned (its thread is
never joined and does not keep the process alive) and its late result is dropped.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
from collections.abc import Callable
from typing import Any, TypeVar

T = TypeVar("T")


async def call_abandonable(fn: Callable[[], T], timeout_s: float, name: str) -> T:
    """``fn()`` in a daemon thread named ``name``; TimeoutError after ``timeout_s``.

    Exceptions raised by ``fn`` reach the caller unchanged.
    """
    loop = asyncio.get_running_loop()
    fut: asyncio.Future[T] = loop.create_future()

    def settle(ok: bool, value: Any) -> None:
        if not fut.done():  # a caller that timed out has cancelled it
            fut.set_result(value) if ok else fut.set_exception(value)

    def run() -> None:
        value: Any
        try:
            value, ok = fn(), True
        except BaseException as exc:  # handed to the awaiting task
            value, ok = exc, False
        with contextlib.suppress(RuntimeError):  # loop closed: nobody waits any more
            loop.call_soon_threadsafe(settle, ok, value)

    threading.Thread(target=run, name=name, daemon=True).start()
    async with asyncio.timeout(timeout_s):
        return await fut
