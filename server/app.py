"""The lab server: ``create_app(settings)`` builds the FastAPI app.

On start it opens (and migrates) the trial database, marking runs whose writer died as
interrupted, starts the live viewers (viser for the 3D towers, rerun for traces and beliefs)
when ``settings.viewers``, and the session and job managers. REST lives under ``/api/v1``
(OpenAPI at ``/docs``), the dashboard at ``/``. On shutdown running jobs stop (their
runs close as interrupted, "the lab stopped"), sessions, viewers and database close.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator, Callable
from contextlib import AsyncExitStack, asynccontextmanager
from pathlib import Path

import httpx
from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles

from jenga_core.experiments.assemble import import_curve
from jenga_core.experiments.cells import CellFolderError
from jenga_core.files import DiskUnavailable
from jenga_core.inference.belief import ConceptInference
from jenga_core.inference.exact import ExactInference
from jenga_core.models.hma import HMAModel
from jenga_core.store.errors import StoreError, UnknownRunError
from jenga_core.store.store import TrialStore
from server.access import TokenGate
from server.api.errors import VALIDATION_RESPONSE, error_body, install_error_handlers
from server.api.routes import jobs as jobs_routes
from server.api.routes import lab, models, runs, viewers
from server.api.routes import sessions as sessions_routes
from server.csp import ContentSecurityPolicy
from server.jobs import JobError, JobManager
from server.live.events import LiveSink
from server.live.hub import LiveHub
from server.live.rerun_log import RerunLog
from server.live.viser_view import ViserView
from server.serving import free_port
from server.sessions import SessionError, SessionManager
from server.settings import Settings
from server.version import code_version

API_PREFIX = "/api/v1"
VERSION = "0.2.0"
log = logging.getLogger(__name__)


def _import_shipped_curve(store: TrialStore, settings: Settings) -> None:
    """The shipped learning curve as an evaluation run, the first time this lab sees it."""
    try:
        run_id = import_curve(store, settings.shipped_curve, code_version())
    except (CellFolderError, OSError) as exc:
        log.warning("the shipped learning curve in %s was not imported: %s", settings.shipped_curve, exc)
        return
    if run_id is not None:
        log.info("imported the shipped learning curve as evaluation run %d", run_id)


def create_app(settings: Settings) -> FastAPI:
    """The app over ``settings`` (read once, by the caller)."""

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        async with AsyncExitStack() as stack:
            store = TrialStore.open(settings.database)
            stack.callback(store.close)
            await asyncio.to_thread(_import_shipped_curve, store, settings)
            sinks: list[LiveSink] = []
            app.state.viser_url = app.state.rerun_url = app.state.rerun_base = app.state.viser_view = None
            app.state.viewer_upstreams = {}
            rrd_path: Callable[[int], Path] | None = None
            if settings.viewers:
                viser_view, rerun_log = _start_viewers(settings)
                stack.callback(viser_view.close)
                stack.callback(rerun_log.close)
                sinks += [viser_view, rerun_log]
                app.state.viser_url, app.state.rerun_url = viser_view.url, rerun_log.viewer_url
                app.state.viser_view = viser_view
                app.state.rerun_base = rerun_log.viewer_base
                app.state.viewer_upstreams = _viewer_upstreams(viser_view, rerun_log)
                app.state.viewer_client = httpx.AsyncClient(timeout=httpx.Timeout(30.0, read=None))
                stack.push_async_callback(app.state.viewer_client.aclose)

                def recording(run_id: int) -> Path:
                    rerun_log.flush(10.0)  # the file is whole before it is listed
                    return rerun_log.rrd_path(run_id)

                rrd_path = recording

            hub = LiveHub(sinks)
            sessions = SessionManager(hub, settings.frame_rate, settings.max_sessions)
            jobs = JobManager(
                store,
                hub,
                rrd_path=rrd_path,
                code_version=code_version(),
                workers=settings.job_workers,
                watcher=lambda: _watcher(settings),
                keep_finished=settings.keep_jobs,
                stream_interval=settings.stream_interval,
            )
            stack.callback(sessions.close_all)
            stack.callback(jobs.cancel_all)
            app.state.settings, app.state.store = settings, store
            app.state.sessions, app.state.jobs, app.state.hub = sessions, jobs, hub
            yield

    app = FastAPI(title="Jenga Lab", version=VERSION, lifespan=lifespan)
    for router in (runs.router, sessions_routes.router, jobs_routes.router, models.router, lab.router):
        app.include_router(router, prefix=API_PREFIX, responses=VALIDATION_RESPONSE)
    install_error_handlers(app)
    app.include_router(viewers.router)  # /viewers/...: the viewers through the lab's address

    @app.exception_handler(DiskUnavailable)  # the database's StoreUnavailable is one
    async def store_unavailable(_: Request, exc: DiskUnavailable) -> JSONResponse:
        return JSONResponse(status_code=503, content=error_body(str(exc)))

    @app.exception_handler(StoreError)
    async def store_error(_: Request, exc: StoreError) -> JSONResponse:
        return JSONResponse(status_code=400, content=error_body(str(exc)))

    @app.exception_handler(UnknownRunError)
    async def unknown_run(request: Request, exc: UnknownRunError) -> JSONResponse:
        # the run named in the path is missing: 404; one named in a body (a job's data) is a bad request
        status = 404 if request.url.path.startswith(f"{API_PREFIX}/runs/") else 400
        return JSONResponse(status_code=status, content=error_body(str(exc)))

    @app.exception_handler(SessionError)
    async def session_error(_: Request, exc: SessionError) -> JSONResponse:
        return JSONResponse(status_code=exc.status, content=error_body(str(exc)))

    @app.exception_handler(JobError)
    async def job_error(_: Request, exc: JobError) -> JSONResponse:
        return JSONResponse(status_code=exc.status, content=error_body(str(exc)))

    @app.exception_handler(ValueError)
    async def value_error(_: Request, exc: ValueError) -> JSONResponse:
        # the library's configs check their own ranges: a request outside them is the client's
        return JSONResponse(status_code=400, content=error_body(str(exc)))

    if settings.frontend_dir.is_dir():
        app.mount("/", StaticFiles(directory=Path(settings.frontend_dir), html=True), name="dashboard")
    app.add_middleware(ContentSecurityPolicy)
    if settings.token is not None:
        app.add_middleware(TokenGate, token=settings.token.get_secret_value())
    return app


VIEWER_HOST = "127.0.0.1"
"""Where the live viewers listen, always."""


def _watcher(settings: Settings) -> ConceptInference:
    """The shipped model's inference, for the belief shown while exploring."""
    return ExactInference(HMAModel.load(settings.shipped_model).dynamics)


def _viewer_upstreams(viser_view: ViserView, rerun_log: RerunLog) -> dict[str, str]:
    """Where /viewers/... forwards to: each viewer's loopback origin."""
    bases = {"viser": viser_view.url.rstrip("/")}
    if rerun_log.viewer_base is not None and rerun_log.grpc_url is not None:
        bases["rerun"] = rerun_log.viewer_base
        bases["rerun-grpc"] = "http://" + rerun_log.grpc_url.split("://", 1)[1].removesuffix("/proxy")
    return bases


def _start_viewers(settings: Settings) -> tuple[ViserView, RerunLog]:
    """Both viewers on their configured ports (each fails clearly if its port is taken)."""
    # loopback whatever the lab binds: the viewers have no token of their own (server/access.py)
    host = VIEWER_HOST
    viser_view = ViserView(host, settings.viser_port)
    try:
        rerun_log = RerunLog(
            settings.recordings_dir,
            host=host,
            grpc_port=settings.rerun_grpc_port or free_port(host),
            web_port=settings.rerun_web_port,
        )
    except BaseException:
        viser_view.close()
        raise
    return viser_view, rerun_log
