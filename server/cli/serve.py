"""``jenga serve``: the lab server (dashboard, REST API, live viewers)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from server.cli._common import command, positive_int, prepare_gl
from server.settings import get_settings


def add_commands(sub: Any) -> None:
    p = command(sub, "serve", "the lab server: dashboard, REST API, live viewers", cmd_serve)
    p.add_argument("--host", default=None, help="address to bind (default: JENGA_HOST, 127.0.0.1)")
    p.add_argument("--port", type=positive_int, default=None, help="port (default: JENGA_PORT, 8000)")


def cmd_serve(args: argparse.Namespace) -> int:
    prepare_gl()
    from server.access import is_loopback
    from server.app import create_app
    from server.serving import serve_forever

    base = get_settings()
    settings = base.model_copy(
        update={"host": args.host or base.host, "port": base.port if args.port is None else args.port}
    )
    if not is_loopback(settings.host):
        if settings.token is None:
            raise SystemExit(
                f"jenga: binding {settings.host} would open the lab to that network: set JENGA_TOKEN (16 characters"
                " or more) and clients must send it (Authorization: Bearer <token>; a browser opens /?token=<token>)"
            )
        print(
            f"jenga: {settings.host}: every request needs the token; the live viewers stay on 127.0.0.1"
            " (reach them through an SSH tunnel)",
            file=sys.stderr,
        )
    print(
        f"Jenga Lab on http://{settings.host}:{settings.port} (dashboard /, API /api/v1, OpenAPI /docs), "
        f"database {settings.database}",
        file=sys.stderr,
    )
    try:
        serve_forever(create_app(settings), settings.host, settings.port)
    except OSError as exc:
        raise SystemExit(f"jenga: {exc.strerror or exc}") from exc
    return 0
