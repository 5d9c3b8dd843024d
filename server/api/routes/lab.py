"""``/api/v1/lab``: what the dashboard needs to know of the lab (concepts, viewer URLs)."""

from __future__ import annotations

from fastapi import APIRouter, Request

from jenga_core.concepts.concept import Concept
from server.api.deps import StoreDep
from server.api.routes.viewers import proxied_viewer_urls
from server.api.schemas import LabOut

router = APIRouter(prefix="/lab", tags=["lab"])


@router.get("", response_model=LabOut)
def lab(request: Request, store: StoreDep) -> LabOut:
    viser_url, rerun_url = request.app.state.viser_url, request.app.state.rerun_url
    if viser_url is not None:
        # the viewers are shown through the lab's own address, in every mode: under its content
        # security policy (nothing fetched from elsewhere) and, with a token, behind it
        viser_url, rerun_url = proxied_viewer_urls(str(request.base_url), request.app.state.rerun_base)
    return LabOut(
        version=request.app.version,
        concepts=[c.label for c in Concept],
        viser_url=viser_url,
        rerun_url=rerun_url,
        database=store.engine.dialect.name,
    )
