"""Giving freed memory back to the operating system.

A lab serving for days runs jobs on many threads (session workers, the job pool, the request
threads), and glibc gives each thread's allocations an arena of their own; what a job frees stays
in those arenas as free pages the process still holds, so the resident memory creeps up job after
job although nothing is in use. :func:`release_freed_memory` asks the C allocator to hand such
pages back (glibc's ``malloc_trim``); the job manager calls it when a job ends. Elsewhere (another
C library) it does nothing. :func:`allocator` says which allocator serves the process: ``make serve``
and ``make soak`` preload jemalloc, whose decay returns freed pages on its own.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
from collections.abc import Callable
from pathlib import Path


@functools.cache
def _malloc_trim() -> Callable[[int], int] | None:
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        trim = ctypes.CDLL(name).malloc_trim
    except (OSError, AttributeError):  # not glibc
        return None
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    return trim


def release_freed_memory() -> bool:
    """Return the free pages of every allocator arena to the system (a few milliseconds);
    whether the C library could (glibc) and did release any."""
    trim = _malloc_trim()
    return trim is not None and trim(0) == 1


def allocator() -> str:
    """The allocator behind this process's ``malloc``: ``"jemalloc"`` when its library is loaded
    (preloaded: ``LD_PRELOAD``), else ``"glibc"`` where the C library is glibc, else ``"unknown"``."""
    try:
        maps = Path("/proc/self/maps").read_text()
    except OSError:
        maps = ""
    if "libjemalloc" in maps:
        return "jemalloc"
    return "glibc" if _malloc_trim() is not None else "unknown"
