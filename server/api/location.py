"""``Location`` on the API's 201 and 202 answers: where the created session, job or run is read."""

from __future__ import annotations

from typing import Any

from fastapi import Request, Response

LOCATION_HEADER: dict[str, Any] = {
    "Location": {"description": "the path of what was created or started", "schema": {"type": "string"}}
}
"""The header as OpenAPI documents it on a 201 or 202 answer."""


def located(status: int, description: str) -> dict[int | str, dict[str, Any]]:
    """The ``responses`` entry of a 201 or 202 answer that carries ``Location``."""
    return {status: {"description": description, "headers": LOCATION_HEADER}}


def set_location(request: Request, response: Response, route: str, **params: int) -> None:
    """Point ``response`` at the named ``route`` with ``params`` (a path, relative to the lab)."""
    response.headers["Location"] = str(request.app.url_path_for(route, **params))
