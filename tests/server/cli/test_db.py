"""``jenga db upgrade``: the schema migrations."""

from __future__ import annotations

from pathlib import Path

from tests.server.test_cli import one_json_object, run_jenga


def test_db_upgrade_creates_the_schema(tmp_path: Path) -> None:
    doc = one_json_object(run_jenga(["db", "upgrade", "--json"], tmp_path).stdout)
    assert doc["from"] is None
    assert doc["to"] == doc["head"]
    again = one_json_object(run_jenga(["db", "upgrade", "--json"], tmp_path).stdout)
    assert again["from"] == again["to"] == doc["head"]
