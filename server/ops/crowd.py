"""Browsers following a job's event stream, for ``jenga bench streams``: run in a process of
their own (as browsers are), importing nothing of the lab, so that what they cost the server is
only what real clients would."""

from __future__ import annotations

import asyncio
from typing import Any

import httpx


async def _follow_stream(http: Any, path: str, window: Any, counts: list[int], k: int) -> None:
    """Count the sample events with ``window[0] < seq <= window[1]``; leave once past ``window[1]``
    (events come in order, so every earlier one has been read)."""
    async with http.stream("GET", path) as r:
        r.raise_for_status()
        seq, kind = -1, ""
        async for line in r.aiter_lines():
            if line.startswith("id: "):
                seq = int(line[4:])
            elif line.startswith("event: "):
                kind = line[7:]
            elif line == "" and kind:
                lo, hi = window[0], window[1]
                if kind == "sample" and seq > lo >= 0 and (hi < 0 or seq <= hi):
                    counts[k] += 1
                if hi >= 0 and seq >= hi:
                    return
                seq, kind = -1, ""


async def _crowd(url: str, path: str, clients: int, window: Any) -> list[int]:
    counts = [0] * clients
    limits = httpx.Limits(max_connections=clients + 1, max_keepalive_connections=0)
    async with httpx.AsyncClient(base_url=url, timeout=httpx.Timeout(60.0), limits=limits) as http:
        await asyncio.gather(*(_follow_stream(http, path, window, counts, k) for k in range(clients)))
    return counts


def crowd_process(url: str, path: str, clients: int, window: Any, out: Any) -> None:
    """A process of ``clients`` browsers following ``path``; puts how many sample events of the
    ``window`` (two shared seqs, set by the bench) each got, or the error."""
    try:
        out.put(asyncio.run(_crowd(url, path, clients, window)))
    except BaseException as exc:
        out.put(f"{type(exc).__name__}: {exc}")
        raise
