"""The lab server: ``create_app(settings)`` builds the FastAPI app over the trial database.

So far it serves the runs of the trial database, read-only (``/api/v1/runs``); sessions, jobs,
live streams and the dashboard come with the rest of issue 5. OpenAPI is at ``/docs``.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse

from jenga_core.store.store import StoreError, TrialStore
from server.api.routes import runs
from server.settings import Settings

API_PREFIX = "/api/v1"


def create_app(settings: Settings) -> FastAPI:
    """The app, with the trial database of ``settings`` opened (and migrated) on start."""

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        app.state.store = TrialStore.open(settings.database)
        try:
            yield
        finally:
            app.state.store.close()

    app = FastAPI(title="Jenga Lab", version="0.1.0", lifespan=lifespan)
    app.include_router(runs.router, prefix=API_PREFIX)

    @app.exception_handler(StoreError)
    async def store_error(_: Request, exc: StoreError) -> JSONResponse:
        return JSONResponse(status_code=400, content={"detail": str(exc)})

    return app
