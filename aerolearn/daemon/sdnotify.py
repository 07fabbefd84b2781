"""systemd's notify protocol, spoken directly: READY=1, WATCHDOG=1, STOPPING=1, STATUS=.

The service manager passes a unix datagram socket in ``$NOTIFY_SOCKET`` (a path, or
``@name`` for the abstract namespace) and, with ``WatchdogSec=``, the interval in
``$WATCHDOG_USEC``. Each message is one datagram of ``KEY=VALUE`` lines. No dependency:
one non-blocking ``sendto`` per message, so a ping can sit on the tick path (a full or
vanished socket drops the message, it never waits). Without ``$NOTIFY_SOCKET`` (not under
systemd, tests, CI) every call is a no-op.

The watchdog is fed from the tick loop (:meth:`Notifier.ping`), so a stalled loop — not
merely a live process — is what makes systemd kill and restart the daemon
(``docs/design.md §7``). :func:`watchdog_fire_time` models systemd's rule for tests.
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import time
from collections.abc import Callable, Mapping, Sequence

log = logging.getLogger("aerolearn.sdnotify")

DEFAULT_PING_GAP_S = 1.0  # without $WATCHDOG_USEC: at most one ping a second


def socket_address(value: str) -> str | bytes | None:
    """The address ``sendto`` takes for a ``$NOTIFY_SOCKET`` value (None when unusable)."""
    if value.startswith("@"):  # abstract namespace: leading NUL byte
        return b"\0" + value[1:].encode()
    if value.startswith("/"):
        return value
    return None  # vsock:… and relative paths are not spoken here


def watchdog_interval_s(env: Mapping[str, str]) -> float | None:
    """``$WATCHDOG_USEC`` in seconds, if meant for this process (``$WATCHDOG_PID``)."""
    usec = env.get("WATCHDOG_USEC", "")
    pid = env.get("WATCHDOG_PID", "")
    if pid and pid != str(os.getpid()):
        return None
    try:
        value = int(usec)
    except ValueError:
        return None
    return value / 1e6 if value > 0 else None


class Notifier:
    """Sends notify messages; rate-limits watchdog pings to half the watchdog interval.

    ``monotonic`` is wall time on purpose: systemd's watchdog counts wall seconds, also
    when the daemon's own clock is the SITL's lockstep clock."""

    def __init__(self, address: str | bytes | None, interval_s: float | None = None,
                 monotonic: Callable[[], float] = time.monotonic) -> None:
        self.address = address
        self.interval_s = interval_s
        self.ping_gap_s = interval_s / 2 if interval_s else DEFAULT_PING_GAP_S
        self._monotonic = monotonic
        self._last_ping = -float("inf")
        self._sock: socket.socket | None = None
        self.sent = 0
        self.dropped = 0

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None) -> Notifier:
        env = os.environ if env is None else env
        address = socket_address(env.get("NOTIFY_SOCKET", ""))
        return cls(address, watchdog_interval_s(env))

    @property
    def enabled(self) -> bool:
        return self.address is not None

    def send(self, message: str) -> bool:
        """One datagram; False (and counted) if it could not go out right now."""
        if self.address is None:
            return False
        try:
            if self._sock is None:  # opened on first use, closed by close()
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
                self._sock.setblocking(False)
            self._sock.sendto(message.encode(), self.address)
        except OSError:  # full queue, manager gone: never block or fail the daemon
            self.dropped += 1
            return False
        self.sent += 1
        return True

    def ready(self, status: str = "") -> bool:
        """Flying is possible: link connected, tasks running."""
        msg = "READY=1" + (f"\nSTATUS={status}" if status else "")
        ok = self.send(msg)
        if ok:
            log.info("told systemd READY (watchdog %s)",
                     f"{self.interval_s:g} s" if self.interval_s else "off")
        return ok

    def ping(self) -> None:
        """WATCHDOG=1, at most once per ``ping_gap_s`` of wall time; cheap when too soon."""
        if self.address is None:
            return
        now = self._monotonic()
        if now - self._last_ping < self.ping_gap_s:
            return
        self._last_ping = now
        self.send("WATCHDOG=1")

    def until_next_ping_s(self) -> float | None:
        """Wall seconds until the next ping is due (None off systemd): how long an idle
        loop may sleep and still feed the watchdog on time."""
        if self.address is None:
            return None
        return max(0.0, self._last_ping + self.ping_gap_s - self._monotonic())

    def stopping(self) -> None:
        self.send("STOPPING=1")

    def close(self) -> None:
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.close()
            self._sock = None


def watchdog_fire_time(ready_s: float | None, pings_s: Sequence[float], end_s: float,
                       interval_s: float) -> float | None:
    """When systemd's watchdog would fire, or None.

    The rule modelled (systemd.service(5), ``WatchdogSec=``): the timer starts when the
    service reports READY (Type=notify) and is re-armed by every ``WATCHDOG=1``; if more
    than ``interval_s`` passes without one before ``end_s`` (the service stopped, or the
    observation ended) the service is killed — at the last keep-alive + ``interval_s``."""
    if ready_s is None:
        return None
    last = ready_s
    for t in sorted(p for p in pings_s if p >= ready_s):
        if t - last > interval_s:
            return last + interval_s
        last = t
    return last + interval_s if end_s - last > interval_s else None
