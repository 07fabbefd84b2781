"""The ground-station view: one web page and a WebSocket, served by the daemon.

``[view] enabled = true`` makes :func:`aerolearn.daemon.app.open_daemon` bind the socket
(loopback unless ``allow_remote``; a port in use is refused there, before any flight) and
the daemon run :meth:`ViewServer.run` as one more task of its TaskGroup:

* ``GET /`` — the page (``view.html``: inline JS and canvas, no external resources);
* ``GET /ws`` — the WebSocket: a ``hello`` on connect, then ``tick`` messages at
  ``rate_hz`` and an ``outcome`` for every episode stored (:mod:`aerolearn.daemon.view_state`);
* ``GET /state`` — the newest ``tick`` message as JSON (``curl``-able).

The tick only fills the latest-value slot (:class:`~aerolearn.daemon.view_state.ViewSlot`);
this task encodes each message once and writes it to every client without waiting for any
(``websockets.broadcast``). A client whose unsent data exceeds ``max_buffer_kib`` (a slow
laptop on a poor link) is dropped, so no client can make the daemon hold memory or time.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import socket
from collections import deque
from http import HTTPStatus
from importlib import resources
from typing import TYPE_CHECKING, Any

from websockets.asyncio.server import Server, ServerConnection, broadcast, serve
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response

from aerolearn.core.errors import ConfigError
from aerolearn.daemon.view_state import (
    ViewConfig,
    ViewFrame,
    ViewSlot,
    hello_text,
    outcome_message,
    tick_message,
)

if TYPE_CHECKING:
    from aerolearn.daemon.service import Daemon
    from aerolearn.data.recorder import Recorder

log = logging.getLogger("aerolearn.view")
OUTCOME_POLL_S = 0.5  # how often stored episodes are looked for (wall s)


def page_html() -> bytes:
    """The page, as shipped inside the package."""
    return resources.files("aerolearn.daemon").joinpath("view.html").read_bytes()


def bind_socket(cfg: ViewConfig) -> socket.socket:
    """A listening TCP socket on ``cfg.host:cfg.port``; a busy or bad address is a
    ConfigError naming ``view.port`` / ``view.host``."""
    host = "127.0.0.1" if cfg.host == "localhost" else cfg.host
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, cfg.port))
        sock.listen(16)
        sock.setblocking(False)
    except OSError as exc:
        sock.close()
        key = "view.port" if exc.errno in (98, 13) else "view.host"  # in use / privileged
        raise ConfigError(key, f"cannot serve the view on {host}:{cfg.port}: "
                          f"{exc.strerror or exc}") from None
    return sock


class ViewServer:
    """The view's socket, clients and sending task (see the module docstring)."""

    def __init__(self, cfg: ViewConfig) -> None:
        self.cfg = cfg
        self.slot = ViewSlot()
        self._sock: socket.socket | None = bind_socket(cfg)
        self.port: int = self._sock.getsockname()[1]
        self.url = f"http://{cfg.host}:{self.port}/"
        self.clients: set[ServerConnection] = set()
        self.dropped = 0  # clients dropped for falling behind
        self.sent = 0  # tick messages sent
        self.failures = 0  # publishing errors (logged, never raised)
        self._history: deque[str] = deque(  # encoded tick messages
            maxlen=max(1, int(cfg.history_s * cfg.rate_hz)))
        self._outcomes: dict[int, dict[str, Any]] = {}
        self._last_tick = "null"  # encoded, for GET /state
        self._daemon: Daemon | None = None
        self._next_poll = 0.0
        self._page = page_html()

    def offer(self, frame: ViewFrame) -> None:
        """Tick path: hand over the newest frame (never blocks)."""
        self.slot.offer(frame)

    def close(self) -> None:
        """Close the socket if :meth:`run` never took it (the daemon did not run)."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    async def run(self, daemon: Daemon) -> None:
        """Serve until cancelled; closes the server and every client in ``finally``."""
        assert self._sock is not None, "run() once"
        sock, self._sock = self._sock, None
        self._daemon = daemon
        server: Server = await serve(self._client, sock=sock, process_request=self._http,
                                     ping_interval=5.0, ping_timeout=10.0, close_timeout=1.0,
                                     max_size=2**16, compression=None)
        log.info("ground-station view at %s", self.url)
        try:
            await self._send_loop(daemon)
        finally:
            self._next_poll = 0.0  # the last tick and outcomes before the pages close
            self._publish_safely(daemon)
            server.close()
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(2.0):
                    await server.wait_closed()

    async def _send_loop(self, daemon: Daemon) -> None:
        gap_s = 1.0 / self.cfg.rate_hz
        while True:
            await asyncio.sleep(gap_s)
            self._publish_safely(daemon)

    def _publish_safely(self, daemon: Daemon) -> None:
        """:meth:`_publish`; a failure is logged (the first with its traceback) and counted,
        never raised: the view watches the flight, it must not be able to end it."""
        try:
            self._publish(daemon)
        except Exception:
            self.failures += 1
            if self.failures == 1:
                log.exception("view: publishing failed (the daemon goes on; counted)")

    def _publish(self, daemon: Daemon) -> None:
        """Send what is new: stored outcomes (looked for every OUTCOME_POLL_S), the newest tick."""
        now = asyncio.get_running_loop().time()
        if now >= self._next_poll:
            self._next_poll = now + OUTCOME_POLL_S
            for msg in self.new_outcomes(daemon.recorder):
                self.broadcast(json.dumps(msg))
        taken = self.slot.take()
        if taken is not None:
            text = json.dumps(tick_message(*taken))
            self._last_tick = text
            self._history.append(text)
            self.broadcast(text)
            self.sent += 1

    def new_outcomes(self, recorder: Recorder) -> list[dict[str, Any]]:
        """Outcomes of episodes stored since the last look: flown ones (recovered from an
        earlier run included) and ones never flown (setup failed)."""
        stored = {**recorder.unflown_records(), **recorder.episode_records()}
        new = []
        for index in sorted(set(stored) - set(self._outcomes)):
            self._outcomes[index] = outcome_message(stored[index])
            new.append(self._outcomes[index])
        return new

    def broadcast(self, text: str) -> None:
        """Write ``text`` to every client that keeps up; drop the others."""
        limit = self.cfg.max_buffer_kib * 1024
        for ws in [ws for ws in self.clients if ws.transport.get_write_buffer_size() > limit]:
            self.clients.discard(ws)
            self.dropped += 1
            log.warning("view client %s dropped: more than %d KiB unsent",
                        ws.remote_address, self.cfg.max_buffer_kib)
            ws.transport.abort()
        broadcast(self.clients, text)

    def _hello(self) -> str:
        assert self._daemon is not None
        run = self._daemon.cfg.run
        return hello_text(run.pad_size_m, run.base_square_m, run.tick_hz, list(self._history),
                          [self._outcomes[i] for i in sorted(self._outcomes)])

    async def _client(self, ws: ServerConnection) -> None:
        """One page: hello, then it only listens (anything it sends is read and ignored)."""
        if len(self.clients) >= self.cfg.max_clients:
            await ws.close(1013, f"at most {self.cfg.max_clients} view clients")
            return
        try:
            async with asyncio.timeout(5.0):
                await ws.send(self._hello())
            self.clients.add(ws)
            async for _ in ws:
                pass
        except (TimeoutError, OSError, ConnectionClosed):
            pass  # gone, dropped or too slow for its hello: nothing to do
        finally:
            self.clients.discard(ws)

    def _http(self, ws: ServerConnection, request: Request) -> Response | None:
        """Plain HTTP for the page and the newest state; ``/ws`` goes on to the WebSocket."""
        path = request.path.split("?", 1)[0]
        if path == "/ws":
            return None
        if path in ("/", "/index.html"):
            return _response(HTTPStatus.OK, self._page, "text/html; charset=utf-8")
        if path == "/state":
            body = self._last_tick.encode()
            return _response(HTTPStatus.OK, body, "application/json")
        return _response(HTTPStatus.NOT_FOUND, b"not found\n", "text/plain")


def _response(status: HTTPStatus, body: bytes, content_type: str) -> Response:
    headers = Headers([("Content-Type", content_type), ("Content-Length", str(len(body))),
                       ("Cache-Control", "no-store"), ("Connection", "close")])
    return Response(status.value, status.phrase, headers, body)
