"""Port probes: a port a server listens on is not free and answers; a closed one is free again."""

from __future__ import annotations

import socket
import threading
import time

from server.live.ports import MAX_PORT, is_port_number, port_free, wait_listening, wait_released
from server.serving import free_port


def test_port_numbers_are_1_to_65535() -> None:
    assert [is_port_number(p) for p in (0, 1, MAX_PORT, MAX_PORT + 1, -1)] == [False, True, True, False, False]


def test_a_listened_port_is_taken_and_answers_and_free_once_closed() -> None:
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        port = int(server.getsockname()[1])
        assert not port_free("127.0.0.1", port)
        assert wait_listening("127.0.0.1", port, 1.0)
        assert not wait_released("127.0.0.1", port, 0.05)
    assert port_free("127.0.0.1", port)
    assert wait_released("127.0.0.1", port, 0.05)


def test_a_port_nobody_listens_on_times_out() -> None:
    port = free_port()
    started = time.monotonic()
    assert not wait_listening("127.0.0.1", port, 0.1)
    assert time.monotonic() - started < 2.0


def test_waiting_sees_a_server_that_starts_late() -> None:
    port = free_port()
    server = socket.socket()
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)

    def listen_later() -> None:
        time.sleep(0.1)
        server.bind(("127.0.0.1", port))
        server.listen()

    thread = threading.Thread(target=listen_later)
    thread.start()
    try:
        assert wait_listening("127.0.0.1", port, 5.0)
    finally:
        thread.join()
        server.close()
