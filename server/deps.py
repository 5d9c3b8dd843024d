"""Dependencies of the API routes (FastAPI ``Annotated`` style)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from jenga_core.store.store import TrialStore


def get_store(request: Request) -> TrialStore:
    """The trial database the app opened on start."""
    store: TrialStore = request.app.state.store
    return store


StoreDep = Annotated[TrialStore, Depends(get_store)]
