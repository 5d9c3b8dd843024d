"""Running the app under uvicorn: from ``jenga serve``, or in a background thread (tests,
benchmarks) on a socket bound first, so its address is known before it starts and early
clients simply wait in the listen backlog."""

from __future__ import annotations

import logging
import socket
import threading
from collections.abc import Iterator
from contextlib import contextmanager

import anyio
import uvicorn
from fastapi import FastAPI

_GONE = (anyio.BrokenResourceError, anyio.ClosedResourceError)


class DisconnectNoise(logging.Filter):
    """Drops uvicorn's "Exception in ASGI application" when it is only an event-stream client
    that went away: FastAPI 0.168's SSE keepalive task raises BrokenResourceError on every
    normal disconnect (fastapi discussion #15725); the stream's own clean-up has run."""

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        while isinstance(exc, BaseExceptionGroup) and len(exc.exceptions) == 1:
            exc = exc.exceptions[0]
        if isinstance(exc, BaseExceptionGroup):
            return not all(isinstance(e, _GONE) for e in exc.exceptions)
        return not isinstance(exc, _GONE)


def _quiet_disconnects() -> None:
    log = logging.getLogger("uvicorn.error")
    if not any(isinstance(f, DisconnectNoise) for f in log.filters):
        log.addFilter(DisconnectNoise())


def bound_socket(host: str = "127.0.0.1", port: int = 0) -> socket.socket:
    """A listening TCP socket on ``host:port`` (0: a free port)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # accepted sockets inherit it
    sock.bind((host, port))
    sock.listen(128)
    return sock


@contextmanager
def serving(app: FastAPI, host: str = "127.0.0.1", port: int = 0, stop_timeout: float = 30.0) -> Iterator[str]:
    """Serve ``app`` in a background thread; yields its base URL (``http://host:port``).
    On exit the server shuts down (the app's shutdown runs) within ``stop_timeout`` s."""
    sock = bound_socket(host, port)
    _quiet_disconnects()
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, name="uvicorn", daemon=True)
    thread.start()
    try:
        yield f"http://{host}:{sock.getsockname()[1]}"
    finally:
        server.should_exit = True
        thread.join(stop_timeout)
        sock.close()


def serve_forever(app: FastAPI, host: str, port: int) -> None:
    """Serve ``app`` on ``host:port`` in this thread until interrupted (``jenga serve``);
    a port that is taken raises ``OSError`` naming it."""
    try:
        sock = bound_socket(host, port)
    except OSError as exc:
        raise OSError(exc.errno, f"cannot bind {host}:{port}: {exc.strerror}") from exc
    _quiet_disconnects()
    server = uvicorn.Server(uvicorn.Config(app, log_level="info", lifespan="on"))
    try:
        server.run(sockets=[sock])
    finally:
        sock.close()


def free_port(host: str = "127.0.0.1") -> int:
    """A port free on ``host`` now (for a server that cannot report the one it picked)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        port: int = sock.getsockname()[1]
        return port
