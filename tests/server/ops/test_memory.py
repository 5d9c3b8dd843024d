"""server/ops/memory.py: what a thread freed goes back to the system when the lab asks."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from server.ops.memory import _malloc_trim, allocator, release_freed_memory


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


_JEMALLOC = sorted(Path("/usr/lib").glob("*-linux-gnu/libjemalloc.so.2"))
_MAKEFILE = Path(__file__).resolve().parents[3] / "Makefile"
_FRAGMENT_UNDER = """
import json, threading
from server.ops.memory import allocator
from tests.server.ops.test_memory import _fragment, _rss_mb
keep = []
t = threading.Thread(target=_fragment, args=(keep,))
t.start()
t.join()
held = _rss_mb()
threading.Event().wait(3.0)  # jemalloc's decay (1 s) purges in its background thread
print(json.dumps({"allocator": allocator(), "held": held, "later": _rss_mb(), "kept": len(keep)}))
"""


def test_this_process_says_its_allocator() -> None:
    assert allocator() == ("glibc" if _malloc_trim() is not None else "unknown")


@pytest.mark.skipif(not _JEMALLOC, reason="libjemalloc2 is not installed (make system-deps installs it)")
def test_under_the_labs_jemalloc_freed_pages_go_back_without_being_asked() -> None:
    conf = re.search(r"^export MALLOC_CONF \?= (\S+)$", _MAKEFILE.read_text(), re.MULTILINE)
    assert conf is not None, "the Makefile sets jemalloc's MALLOC_CONF for serve and soak"
    env = {**os.environ, "LD_PRELOAD": str(_JEMALLOC[0]), "MALLOC_CONF": conf.group(1)}
    done = subprocess.run(
        [sys.executable, "-c", _FRAGMENT_UNDER],
        env=env,
        cwd=_MAKEFILE.parent,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    doc = json.loads(done.stdout)
    assert doc["allocator"] == "jemalloc" and doc["kept"] == 1563
    released = doc["held"] - doc["later"]
    assert released > 100, f"only {released:.0f} MB of the ~195 MB freed went back under jemalloc"
