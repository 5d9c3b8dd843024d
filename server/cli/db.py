"""``jenga db upgrade``: the trial database's schema migrations."""

from __future__ import annotations

import argparse
from typing import Any

from server.cli._common import command, group, json_flag, report
from server.settings import get_settings


def add_commands(sub: Any) -> None:
    db = group(sub, "db", "the trial database")
    p = command(db, "upgrade", "run the schema migrations", cmd_db_upgrade)
    json_flag(p)


def cmd_db_upgrade(args: argparse.Namespace) -> int:
    from jenga_core.store.engine import current_revision, head_revision, make_engine, upgrade

    url = get_settings().database
    engine = make_engine(url)
    before = current_revision(engine)
    upgrade(engine)
    doc = {"database": url, "from": before, "to": current_revision(engine), "head": head_revision()}
    return report(args, doc, lambda: f"{url}: schema {before or '(new)'} -> {doc['to']}")
