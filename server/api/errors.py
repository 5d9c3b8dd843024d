"""The API's one error shape: every 4xx (and 5xx) answer is an :class:`~server.api.schemas.ErrorOut`,
``{"detail": "<what was wrong, in words>", "errors": [...]}``, with ``errors`` listing the
fields a request failed validation on (422, malformed JSON included) and empty otherwise.

FastAPI answers a failed validation with its own shape (``detail`` a list) and documents it as
``HTTPValidationError``; :func:`install_error_handlers` answers in ours instead, and
:data:`VALIDATION_RESPONSE` documents it on every operation, so OpenAPI and the wire agree.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from server.api.schemas import ErrorOut, FieldErrorOut

VALIDATION_RESPONSE: dict[int | str, dict[str, Any]] = {
    422: {
        "model": ErrorOut,
        "description": "the request failed validation (malformed JSON included): `errors` names each field",
    }
}
"""The 422 every operation documents, in the one error shape (include each router with it)."""


def error_body(detail: str, errors: Sequence[FieldErrorOut] = ()) -> dict[str, Any]:
    """The wire body of an error answer."""
    return ErrorOut(detail=detail, errors=list(errors)).model_dump(mode="json")


def field_errors(raw: Sequence[Any]) -> list[FieldErrorOut]:
    """Pydantic's validation errors as the API's fields (where, what, which rule)."""
    out = []
    for err in jsonable_encoder(raw):
        loc = [part if isinstance(part, int | str) else str(part) for part in err.get("loc", ())]
        out.append(FieldErrorOut(loc=loc, msg=str(err.get("msg", "")), type=str(err.get("type", ""))))
    return out


def validation_detail(errors: Sequence[FieldErrorOut]) -> str:
    """One sentence naming each failed field: ``towers: Input should be ...`` (the part of the
    request, body, query or path, is in ``errors``)."""
    parts = []
    for err in errors:
        where = ".".join(str(p) for p in err.loc[1:]) or "request"
        if err.type == "json_invalid":
            parts.append(f"the request body is not JSON ({err.msg})")
        else:
            parts.append(f"{where}: {err.msg}")
    return "; ".join(parts) or "the request failed validation"


def install_error_handlers(app: FastAPI) -> None:
    """Answer HTTP errors and failed validations in :class:`ErrorOut`'s shape."""

    @app.exception_handler(RequestValidationError)
    async def invalid_request(_: Request, exc: RequestValidationError) -> JSONResponse:
        errors = field_errors(exc.errors())
        return JSONResponse(status_code=422, content=error_body(validation_detail(errors), errors))

    @app.exception_handler(StarletteHTTPException)
    async def http_error(_: Request, exc: StarletteHTTPException) -> JSONResponse:
        detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        return JSONResponse(status_code=exc.status_code, content=error_body(detail), headers=exc.headers)
