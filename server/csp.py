"""The lab's Content-Security-Policy: what the dashboard and the viewers it embeds may load.

Every answer of the lab carries :data:`LAB_POLICY` (unless it set its own): scripts, styles,
fonts, images, frames, workers and connections (fetches, event streams, websockets) come from
the lab's own address only. The live viewers are embedded through that address
(server/api/routes/viewers.py), so viser's and rerun's pages get the same policy: the fonts,
analytics and release checks they would fetch from elsewhere are never requested. Inline styles
and scripts, ``eval`` and WebAssembly are allowed (viser's and rerun's pages use them: none of them
fetches anything), and fetches of ``data:`` and ``blob:`` URLs (viser loads its WebAssembly and
environment map so).
"""

from __future__ import annotations

from starlette.types import ASGIApp, Message, Receive, Scope, Send

LAB_POLICY = "; ".join(
    (
        "default-src 'self'",
        "script-src 'self' 'unsafe-inline' 'unsafe-eval' 'wasm-unsafe-eval'",
        "style-src 'self' 'unsafe-inline'",
        "img-src 'self' data: blob:",
        "font-src 'self' data:",
        "connect-src 'self' data: blob:",
        "worker-src 'self' blob:",
        "frame-src 'self'",
        "object-src 'none'",
        "base-uri 'self'",
    )
)
"""Everything from the lab's own address, nothing from anywhere else."""


class ContentSecurityPolicy:
    """ASGI middleware: adds ``Content-Security-Policy: policy`` to every HTTP answer that has none."""

    def __init__(self, app: ASGIApp, policy: str = LAB_POLICY) -> None:
        self.app = app
        self.header = (b"content-security-policy", policy.encode())

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def with_policy(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                if not any(k.lower() == self.header[0] for k, _ in headers):
                    headers.append(self.header)
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, with_policy)
