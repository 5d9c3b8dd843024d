"""Dependencies of the API routes (FastAPI ``Annotated`` style)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from jenga_core.store.store import TrialStore
from server.jobs import JobManager
from server.sessions import SessionManager
from server.settings import Settings


def get_store(request: Request) -> TrialStore:
    """The trial database the app opened on start."""
    store: TrialStore = request.app.state.store
    return store


def get_sessions(request: Request) -> SessionManager:
    sessions: SessionManager = request.app.state.sessions
    return sessions


def get_jobs(request: Request) -> JobManager:
    jobs: JobManager = request.app.state.jobs
    return jobs


def get_app_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


StoreDep = Annotated[TrialStore, Depends(get_store)]
SessionsDep = Annotated[SessionManager, Depends(get_sessions)]
JobsDep = Annotated[JobManager, Depends(get_jobs)]
SettingsDep = Annotated[Settings, Depends(get_app_settings)]
