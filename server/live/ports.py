"""Probing TCP ports of servers that report neither when they listen nor when they let go.

The rerun gRPC server runs inside this process (rerun's own threads) and says nothing when it
starts listening or, after ``disconnect``, when it has closed its socket; a connection attempt
and a bind attempt are the only ways to tell. The probes pause :data:`PROBE_INTERVAL_S` or
:data:`RELEASE_INTERVAL_S` between attempts and give up at their deadline.
"""

from __future__ import annotations

import socket
import time

MAX_PORT = 65535
"""The largest TCP port number."""
PROBE_INTERVAL_S = 0.02
"""Seconds between two connection attempts to a server that is starting."""
MIN_CONNECT_TIMEOUT_S = 0.05
"""The shortest time one connection attempt may take, seconds (the last one before a deadline)."""
RELEASE_INTERVAL_S = 0.005
"""Seconds between two bind attempts on the port of a server that is shutting down."""


def is_port_number(port: int) -> bool:
    """Whether ``port`` is a TCP port a server can be told to listen on (1..65535)."""
    return 0 < port <= MAX_PORT


def port_free(host: str, port: int) -> bool:
    """Whether a server could listen on ``host:port`` now: a bind with SO_REUSEADDR, as servers
    bind, so connections of an earlier server left in TIME_WAIT do not count, a listener does."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except OSError:
            return False
    return True


def wait_listening(host: str, port: int, timeout_s: float) -> bool:
    """Whether something accepts TCP connections on ``host:port`` within ``timeout_s`` seconds."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with socket.create_connection(
                (host, port), timeout=max(MIN_CONNECT_TIMEOUT_S, deadline - time.monotonic())
            ):
                return True
        except OSError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(PROBE_INTERVAL_S)


def wait_released(host: str, port: int, timeout_s: float) -> bool:
    """Whether ``host:port`` is free again (:func:`port_free`) within ``timeout_s`` seconds: a
    server shutting down on its own thread."""
    deadline = time.monotonic() + timeout_s
    while not port_free(host, port):
        if time.monotonic() >= deadline:
            return False
        time.sleep(RELEASE_INTERVAL_S)
    return True
