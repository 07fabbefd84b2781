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


def test_mavsdk_is_not_freed_under_a_blocked_call() -> None:
    """A dead link's blocked call still inside MAVSDK: close() must not free the native
    instance under it (that crashed the process); once nothing is blocked, it is freed."""
    import threading

    from aerolearn.links.mavsdk_link import MavsdkLink, busy_mavsdk_calls

    class Native:
        destroyed = 0

        def destroy(self) -> None:
            Native.destroyed += 1

    link = MavsdkLink.__new__(MavsdkLink)  # no connection: only the teardown is exercised
    link.name = "mavsdk"
    release = threading.Event()
    blocked = threading.Thread(target=release.wait, name="mavsdk land", daemon=True)
    blocked.start()
    try:
        assert busy_mavsdk_calls() == ["mavsdk land"]
        link._mavsdk, link._p, link._s, link._system = Native(), {}, {}, None
        link._destroy()
        assert Native.destroyed == 0 and link._mavsdk is None
    finally:
        release.set()
        blocked.join(5)
    link._mavsdk = Native()
    link._destroy()
    assert Native.destroyed == 1
