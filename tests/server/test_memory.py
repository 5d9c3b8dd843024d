"""server/memory.py: what a thread freed goes back to the system when the lab asks."""

from __future__ import annotations

import os
import threading

import pytest

from server.memory import _malloc_trim, release_freed_memory


def _rss_mb() -> float:
    with open(f"/proc/{os.getpid()}/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _fragment(keep: list[bytes]) -> None:
    """In a thread of its own (its own glibc arena): 200 MB of 2 KB blocks, one in 64 kept, so
    that the rest, freed, cannot go back by shrinking the heap's top."""
    blocks = [bytes(2048) for _ in range(100_000)]
    keep.extend(blocks[::64])
    del blocks


@pytest.mark.skipif(_malloc_trim() is None, reason="not glibc: release_freed_memory does nothing here")
def test_freed_pages_of_a_thread_arena_go_back_to_the_system() -> None:
    keep: list[bytes] = []
    t = threading.Thread(target=_fragment, args=(keep,))
    t.start()
    t.join()
    held = _rss_mb()
    assert release_freed_memory()
    released = held - _rss_mb()
    assert released > 100, f"only {released:.0f} MB of the ~195 MB freed went back"
    assert len(keep) == 1563 and all(len(b) == 2048 for b in keep), "what was kept is intact"
