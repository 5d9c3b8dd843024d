"""Giving freed memory back to the operating system.

A lab serving for days runs jobs on many threads (session workers, the job pool, the request
threads), and glibc gives each thread's allocations an arena of their own; what a job frees stays
in those arenas as free pages the process still holds, so the resident memory creeps up job after
job although nothing is in use. :func:`release_freed_memory` asks the C allocator to hand such
pages back (glibc's ``malloc_trim``); the job manager calls it when a job ends. Elsewhere (another
C library) it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
from collections.abc import Callable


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
