"""How a run is stopped on request: :class:`RunCancelled`, raised by whoever runs it."""

from __future__ import annotations


class RunCancelled(Exception):  # noqa: N818 - a request, not an error
    """Raised inside :meth:`~jenga_core.store.store.TrialStore.closing` to stop a run on
    request: it closes as ``cancelled`` with the exception's message, and everything it
    committed stays."""
