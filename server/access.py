"""Access to the lab: loopback is open, any other address needs the lab's token.

``jenga serve`` binds 127.0.0.1 by default, where only this machine's users reach it. Binding
any other address requires ``JENGA_TOKEN``; with a token set, :class:`TokenGate` stands in
front of everything the server answers (REST API, event streams, file downloads, the
dashboard): a request carries the token as ``Authorization: Bearer <token>``, as the cookie
``jenga_token``, or once as ``?token=<token>`` in a URL (the dashboard's first visit), which
sets that cookie (HttpOnly, SameSite=Strict) so the page's own requests, streams and images
carry it. Anything else gets 401. The live viewers (viser, rerun) always bind loopback: they
have no token of their own, so they are never exposed themselves; a lab with a token shows them
through its own address (``/viewers/...``, server/api/routes/viewers.py), behind this gate.
"""

from __future__ import annotations

import hmac
import json
from http.cookies import CookieError, SimpleCookie
from typing import Any
from urllib.parse import parse_qs

from starlette.types import ASGIApp, Message, Receive, Scope, Send

COOKIE = "jenga_token"
LOOPBACK = ("127.0.0.1", "localhost", "::1")


def is_loopback(host: str) -> bool:
    """Whether binding ``host`` keeps the lab on this machine."""
    return host in LOOPBACK


MIN_TOKEN_LENGTH = 16
"""The fewest characters a lab's token may have."""


class TokenGate:
    """ASGI middleware: lets a request through only with the lab's token (see the module)."""

    def __init__(self, app: ASGIApp, token: str) -> None:
        if len(token) < MIN_TOKEN_LENGTH:
            raise ValueError(f"the lab's token must be at least {MIN_TOKEN_LENGTH} characters (JENGA_TOKEN)")
        self.app = app
        self._token = token.encode()

    def _matches(self, candidate: str | None) -> bool:
        return candidate is not None and hmac.compare_digest(candidate.encode(), self._token)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        auth = headers.get("authorization", "")
        bearer = auth[7:].strip() if auth[:7].lower() == "bearer " else None
        if self._matches(bearer) or self._matches(_cookie(headers.get("cookie", ""))):
            await self.app(scope, receive, send)
            return
        query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
        if self._matches(next(iter(query.get("token", [])), None)):
            await self.app(scope, receive, _setting_cookie(send, self._token.decode()))
            return
        await _refuse(scope, receive, send)


def _cookie(header: str) -> str | None:
    try:
        jar = SimpleCookie(header)
    except CookieError:
        return None
    morsel = jar.get(COOKIE)
    return None if morsel is None else morsel.value


def _setting_cookie(send: Send, token: str) -> Send:
    cookie = f"{COOKIE}={token}; HttpOnly; SameSite=Strict; Path=/".encode("latin-1")

    async def wrapped(message: Message) -> None:
        if message["type"] == "http.response.start":
            message = {**message, "headers": [*message.get("headers", []), (b"set-cookie", cookie)]}
        await send(message)

    return wrapped


async def _refuse(scope: Scope, receive: Receive, send: Send) -> None:
    if scope["type"] == "websocket":
        await send({"type": "websocket.close", "code": 1008})
        return
    needs = "this lab needs its access token (Authorization: Bearer <token>)"
    body = json.dumps({"detail": needs, "errors": []}).encode()
    headers: list[Any] = [
        (b"content-type", b"application/json"),
        (b"content-length", str(len(body)).encode()),
        (b"www-authenticate", b'Bearer realm="jenga-lab"'),
    ]
    await send({"type": "http.response.start", "status": 401, "headers": headers})
    await send({"type": "http.response.body", "body": body})
