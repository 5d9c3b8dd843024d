"""``/api/v1/sessions``: create, list, inspect, reset and close sim and robot sessions; a
session's live state (the pushed block, the belief by concept name)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request, Response

from server.api.deps import JobsDep, SessionsDep
from server.api.location import located, set_location
from server.api.schemas import ErrorOut, IdPath, LiveState, SessionCreate, SessionOut, TowerOut
from server.sessions import Session

router = APIRouter(prefix="/sessions", tags=["sessions"])

_ERRORS: dict[int | str, dict[str, Any]] = {
    400: {"model": ErrorOut, "description": "the lab cannot make that session"},
    404: {"model": ErrorOut, "description": "no such session"},
    409: {"model": ErrorOut, "description": "the session is busy or closed"},
}


def session_out(session: Session, request: Request | None = None) -> SessionOut:
    """The session as the API shows it; with the ``request``, viser's address framing its tower."""
    viser_url = None
    view = None if request is None else getattr(request.app.state, "viser_view", None)
    camera = None if view is None else view.camera_for(str(session.id))
    if camera is not None:
        position, look_at = (",".join(f"{v:.3f}" for v in vec) for vec in camera)
        viser_url = f"/viewers/viser/?initialCameraPosition={position}&initialCameraLookAt={look_at}"
    sim = session.sim
    tower = None
    if sim is not None:
        tower = TowerOut(seed=sim.spec.seed, layers=sim.spec.layers, blocks=len(sim.spec.blocks), sim_time=sim.time)
    return SessionOut(
        id=session.id,
        kind=session.kind,
        seed=session.seed,
        status=session.status,
        created_at=session.created_at,
        job_id=session.live.job_id,
        tower=tower,
        error=session.error,
        viser_url=viser_url,
    )


_CREATED = {400: _ERRORS[400], 409: _ERRORS[409], **located(201, "the session: `Location` is its path")}


@router.post("", status_code=201, response_model=SessionOut, responses=_CREATED)
def create_session(body: SessionCreate, sessions: SessionsDep, request: Request, response: Response) -> SessionOut:
    """A new session; its tower is built (and settled) on its worker: status ``starting``, then ``idle``."""
    session = sessions.create(body.kind, body.seed)
    set_location(request, response, "get_session", session_id=session.id)
    return session_out(session, request)


@router.get("", response_model=list[SessionOut])
def list_sessions(sessions: SessionsDep, request: Request) -> list[SessionOut]:
    return [session_out(s, request) for s in sessions.list()]


@router.get("/{session_id}", response_model=SessionOut, responses={404: _ERRORS[404]})
def get_session(session_id: IdPath, sessions: SessionsDep, request: Request) -> SessionOut:
    return session_out(sessions.get(session_id), request)


@router.get("/{session_id}/live", response_model=LiveState, responses={404: _ERRORS[404]})
def live_state(session_id: IdPath, sessions: SessionsDep) -> LiveState:
    """What the session is doing now (poll it, or follow the job's event stream)."""
    session = sessions.get(session_id)
    live = session.live
    return LiveState(
        session_id=session.id,
        job_id=live.job_id,
        run_id=live.run_id,
        block=None if live.block is None else list(live.block),
        push=live.push,
        step=live.step,
        belief=live.belief,
        force=None if live.force is None else list(live.force),
        displacement_mm=None if live.displacement is None else 1000 * live.displacement,
    )


@router.post(
    "/{session_id}/reset",
    status_code=202,
    response_model=SessionOut,
    responses={**_ERRORS, **located(202, "the tower is being rebuilt: `Location` is the session's path")},
)
def reset_session(session_id: IdPath, sessions: SessionsDep, request: Request, response: Response) -> SessionOut:
    """Rebuild the tower from the session's seed (409 while a job runs on it)."""
    session = sessions.get(session_id)
    session.reset()
    set_location(request, response, "get_session", session_id=session.id)
    return session_out(session, request)


@router.delete("/{session_id}", status_code=204, responses={404: _ERRORS[404]})
def close_session(session_id: IdPath, sessions: SessionsDep, jobs: JobsDep) -> Response:
    """Close the session; a job running on it is cancelled first (its run closes as cancelled)."""
    session = sessions.get(session_id)
    if session.live.job_id is not None:
        jobs.cancel(session.live.job_id)
    sessions.close(session_id)
    return Response(status_code=204)
