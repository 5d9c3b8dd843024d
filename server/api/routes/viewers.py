"""``/viewers/...``: the live viewers (viser, rerun) through the lab's own address, behind its token.

The viewers always listen on loopback and have no access control of their own. The dashboard
embeds them through these routes in every mode, under the lab's content security policy
(server/csp.py: nothing fetched from elsewhere); a lab bound to a public address (with
``JENGA_TOKEN``) reaches them only here, behind the token gate (server/access.py):

- ``/viewers/viser/`` is viser's page and ``/viewers/viser`` its websocket (viser's client opens
  its websocket at its page's own address);
- ``/viewers/rerun/...`` is rerun's web viewer, and the rerun viewer's gRPC-web calls
  (``/rerun.<service>/<method>``, at the root of the address it is told to read from) go to
  rerun's gRPC server.

The proxies pass bytes through as they come (streamed both ways; gRPC-web answers are long-lived
streams) and never forward the lab's token or cookies to a viewer. With the viewers off, every
route answers 404. Not part of the REST API: left out of its OpenAPI schema.
"""

from __future__ import annotations

import asyncio
import contextlib
from urllib.parse import quote

import httpx
import websockets.asyncio.client
import websockets.exceptions
from fastapi import APIRouter, HTTPException, Request, WebSocket, WebSocketDisconnect
from starlette.background import BackgroundTask
from starlette.responses import StreamingResponse

from server.csp import LAB_POLICY

router = APIRouter(include_in_schema=False)

HOP_BY_HOP = frozenset(
    {
        "connection",
        "keep-alive",
        "proxy-authenticate",
        "proxy-authorization",
        "te",
        "trailer",
        "transfer-encoding",
        "upgrade",
        "host",
        "content-length",
        "server",
        "date",
    }
)
PRIVATE = frozenset({"authorization", "cookie", "set-cookie"})
"""Headers that stay between the browser and the lab: the token never reaches a viewer."""


def proxied_viewer_urls(base: str, rerun_base: str | None) -> tuple[str, str | None]:
    """The dashboard's viewer links through the lab's address ``base`` (``http://host:port``):
    viser's page, and rerun's web viewer told to read from the lab's own address."""
    viser = "/viewers/viser/"
    if rerun_base is None:
        return viser, None
    scheme = "rerun+https" if base.startswith("https://") else "rerun+http"
    source = f"{scheme}://{base.split('://', 1)[1].rstrip('/')}/proxy"
    return viser, f"/viewers/rerun/?url={quote(source, safe='')}"


def proxied_replay_url(rrd_url: str) -> str:
    """rerun's web viewer through the lab, opening the saved recording at ``rrd_url``."""
    return f"/viewers/rerun/?url={quote(rrd_url, safe='')}"


def _upstream(request: Request, name: str) -> str:
    bases: dict[str, str] | None = getattr(request.app.state, "viewer_upstreams", None)
    if not bases or name not in bases:
        raise HTTPException(404, f"the {name} viewer is not running in this lab (JENGA_VIEWERS)")
    return bases[name]


def _headers(pairs: httpx.Headers | list[tuple[str, str]]) -> dict[str, str]:
    items = pairs.multi_items() if isinstance(pairs, httpx.Headers) else pairs
    return {k: v for k, v in items if k.lower() not in HOP_BY_HOP | PRIVATE}


async def _forward(request: Request, url: str, *, extra: dict[str, str] | None = None) -> StreamingResponse:
    client: httpx.AsyncClient = request.app.state.viewer_client
    body = request.stream() if request.method in ("POST", "PUT", "PATCH") else None
    upstream = client.build_request(
        request.method,
        f"{url}?{request.url.query}" if request.url.query else url,
        headers=_headers(list(request.headers.items())),
        content=body,
    )
    try:
        answer = await client.send(upstream, stream=True)
    except httpx.HTTPError as exc:
        raise HTTPException(502, f"the viewer did not answer: {exc}") from exc
    return StreamingResponse(
        answer.aiter_raw(),
        status_code=answer.status_code,
        headers=_headers(answer.headers) | (extra or {}),
        background=BackgroundTask(answer.aclose),
    )


@router.get("/viewers/viser/{path:path}")
async def viser_page(request: Request, path: str) -> StreamingResponse:
    return await _forward(request, f"{_upstream(request, 'viser')}/{path}")


@router.websocket("/viewers/viser")
async def viser_socket(socket: WebSocket) -> None:
    bases: dict[str, str] | None = getattr(socket.app.state, "viewer_upstreams", None)
    if not bases or "viser" not in bases:
        await socket.close(code=1008)
        return
    target = "ws://" + bases["viser"].split("://", 1)[1] + "/"
    offered = [websockets.typing.Subprotocol(p) for p in socket.scope.get("subprotocols", [])]
    try:
        upstream = await websockets.asyncio.client.connect(
            target, subprotocols=offered or None, max_size=None, compression=None, open_timeout=10
        )
    except (OSError, websockets.exceptions.WebSocketException, TimeoutError):
        await socket.close(code=1011)
        return
    await socket.accept(subprotocol=upstream.subprotocol)

    async def to_viewer() -> None:
        while True:
            message = await socket.receive()
            if message["type"] == "websocket.disconnect":
                return
            data = message.get("bytes")
            await upstream.send(data if data is not None else message.get("text", ""))

    async def to_browser() -> None:
        async for data in upstream:
            if isinstance(data, bytes):
                await socket.send_bytes(data)
            else:
                await socket.send_text(data)

    tasks = [asyncio.create_task(to_viewer()), asyncio.create_task(to_browser())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in tasks:
            task.cancel()
        gone = (asyncio.CancelledError, WebSocketDisconnect, websockets.exceptions.WebSocketException)
        for task in tasks:
            with contextlib.suppress(*gone):
                await task
        await upstream.close()
        with contextlib.suppress(RuntimeError, WebSocketDisconnect):  # already closed by the browser
            await socket.close()


@router.get("/viewers/rerun/{path:path}")
async def rerun_page(request: Request, path: str) -> StreamingResponse:
    # rerun's page would also call out (usage analytics, release checks): the lab's policy
    # (server/csp.py), which replaces any the viewer sends, lets it reach the lab only
    url = f"{_upstream(request, 'rerun')}/{path}"
    return await _forward(request, url, extra={"content-security-policy": LAB_POLICY})


@router.api_route("/rerun.{service}/{method}", methods=["POST", "OPTIONS"])
async def rerun_grpc(request: Request, service: str, method: str) -> StreamingResponse:
    """rerun's gRPC-web calls (e.g. ``/rerun.sdk_comms.v1alpha1.MessageProxyService/ReadMessages``)."""
    return await _forward(request, f"{_upstream(request, 'rerun-grpc')}/rerun.{service}/{method}")
