"""Where :mod:`server.jobs` finds :func:`release_freed_memory`; the module is
:mod:`server.ops.memory`."""

from server.ops.memory import allocator, release_freed_memory

__all__ = ["allocator", "release_freed_memory"]
