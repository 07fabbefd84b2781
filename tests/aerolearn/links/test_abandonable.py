"""call_abandonable: bounded waits on blocking calls that may never return."""

from __future__ import annotations

import asyncio
import threading
from typing import Any

import pytest

from aerolearn.links.abandonable import call_abandonable


async def test_result_and_exception_come_back_unchanged() -> None:
    assert await call_abandonable(lambda: 7, 1.0, "ok") == 7

    def fail() -> None:
        raise ValueError("denied")

    with pytest.raises(ValueError, match="denied"):
        await call_abandonable(fail, 1.0, "fail")


def test_an_overrun_is_abandoned_and_its_late_result_dropped_after_the_loop_closed() -> None:
    errors: list[Any] = []
    old_hook, threading.excepthook = threading.excepthook, errors.append
    release = threading.Event()
    try:
        async def go() -> None:
            with pytest.raises(TimeoutError):
                await call_abandonable(release.wait, 0.05, "stuck call")

        asyncio.run(go())  # returns although the call is still blocked
        (stuck,) = [t for t in threading.enumerate() if t.name == "stuck call"]
        assert stuck.daemon and stuck.is_alive()
        release.set()  # the call finally returns, into a closed loop
        stuck.join(5.0)
        assert not stuck.is_alive() and not errors
    finally:
        threading.excepthook = old_hook
        release.set()



class _Native:
    """Stands in for MAVSDK's native instance: counts destroy() calls."""

    def __init__(self) -> None:
        self.destroyed = 0

    def destroy(self) -> None:
        self.destroyed += 1


def _bare_link(native: _Native) -> object:
    from aerolearn.links.mavsdk_link import MavsdkLink

    link = MavsdkLink.__new__(MavsdkLink)  # no connection: only the teardown is exercised
    link.name, link._streaming = "mavsdk", False
    link._mavsdk, link._p, link._s, link._system = native, {}, {}, None
    return link


def test_mavsdk_is_not_freed_under_a_blocked_call() -> None:
    """A dead link's blocked call still inside MAVSDK: the native instance is not freed
    under it (that crashed the process) but kept, unfreed, for the process's life."""
    import threading

    from aerolearn.links import mavsdk_link

    release = threading.Event()
    blocked = threading.Thread(target=release.wait, name="mavsdk land", daemon=True)
    blocked.start()
    native = _Native()
    try:
        assert mavsdk_link.busy_mavsdk_calls() == ["mavsdk land"]
        _bare_link(native)._destroy()  # type: ignore[attr-defined]
        assert native.destroyed == 0 and native in mavsdk_link._UNFREED
    finally:
        release.set()
        blocked.join(5)
        mavsdk_link._UNFREED.remove(native)


async def test_close_waits_for_a_call_that_comes_back_then_frees_mavsdk() -> None:
    import threading
    import time

    slow = threading.Thread(target=time.sleep, args=(0.3,), name="mavsdk land", daemon=True)
    slow.start()
    native = _Native()
    await _bare_link(native).close()  # type: ignore[attr-defined]
    assert not slow.is_alive() and native.destroyed == 1
