"""How a job's events reach its streams: in batches, one wake-up of the server's loop for all
that were emitted while it was busy, and each event sent once however the backlog and the
batches overlap."""

from __future__ import annotations

import asyncio
import threading
import time
from typing import Any

from server.api.routes.jobs import _frames
from server.job import Job


def test_events_emitted_while_the_loop_is_busy_reach_each_stream_as_one_batch() -> None:
    job = Job(1, "exploration", {}, None)
    emitted = threading.Event()

    def physics() -> None:
        for k in range(50):
            job.emit("sample", {"k": k})
        emitted.set()

    async def follow() -> list[list[list[dict[str, Any]]]]:
        loop = asyncio.get_running_loop()
        subscriptions = [job.subscribe(loop) for _ in range(3)]
        worker = threading.Thread(target=physics)
        worker.start()
        assert emitted.wait(30)  # the loop is held here, as a loop busy with a hundred streams is
        worker.join()
        await asyncio.sleep(0)  # the loop runs what the emits scheduled
        got = []
        for _backlog, queue, _over in subscriptions:
            batches = []
            while not queue.empty():
                batches.append(queue.get_nowait())
            got.append(batches)
        return got

    for batches in asyncio.run(follow()):
        assert len(batches) == 1  # one batch, not fifty deliveries
        assert [e["data"]["k"] for e in batches[0]] == list(range(50))
    job.emit("sample", {"k": 50})  # no loop follows any more: nothing is held for one
    assert not job._pending


def test_a_stream_sends_each_event_once_in_order_up_to_the_end() -> None:
    events = [{"seq": k, "type": "sample", "data": {"k": k}} for k in range(5)]
    events.append({"seq": 5, "type": "end", "data": {}})
    events.append({"seq": 6, "type": "sample", "data": {}})  # after the end: never sent
    backlog, batch = events[:3], events[1:]  # subscribed while seq 1 and 2 were pending
    chunk, sent, ended = _frames([backlog, batch], -1)
    assert ended and sent == 5
    text = chunk.decode()
    assert [int(line[4:]) for line in text.splitlines() if line.startswith("id: ")] == [0, 1, 2, 3, 4, 5]
    assert text.count("event: end") == 1 and text.endswith("\n\n")
    resumed, sent, ended = _frames([events[:4]], 2)  # Last-Event-ID 2
    assert not ended and sent == 3 and resumed.decode().count("id: ") == 1


def test_with_a_stream_interval_a_batch_waits_for_the_events_that_follow() -> None:
    job = Job(1, "exploration", {}, None, stream_interval=0.2)

    def physics() -> None:
        for k in range(10):
            job.emit("sample", {"k": k})

    async def follow() -> tuple[list[list[dict[str, Any]]], float]:
        _backlog, queue, _over = job.subscribe(asyncio.get_running_loop())
        t0 = time.perf_counter()
        worker = threading.Thread(target=physics)
        worker.start()  # the loop stays free: without the interval each event could go alone
        first = await asyncio.wait_for(queue.get(), 10)
        waited = time.perf_counter() - t0
        worker.join()
        batches = [first]
        while not queue.empty():
            batches.append(queue.get_nowait())
        return batches, waited

    batches, waited = asyncio.run(follow())
    assert [[e["data"]["k"] for e in b] for b in batches] == [list(range(10))]
    assert waited >= 0.15  # it waited the interval (less a margin for the clock)


def test_streams_of_a_loop_that_closed_before_its_flush_are_let_go() -> None:
    job = Job(1, "exploration", {}, None)
    loop = asyncio.new_event_loop()
    job.subscribe(loop)
    job.emit("sample", {"k": 0})  # its flush waits for the loop, which never runs it
    loop.close()
    for k in range(1, 4):
        job.emit("sample", {"k": k})
    assert job.subscribers == 0 and not job._pending, "no event is held for a loop that is gone"
