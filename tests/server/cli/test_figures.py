"""``jenga concepts``: the consistency of the learned concepts, and Fig. 3."""

from __future__ import annotations

from pathlib import Path

from tests.server.test_cli import one_json_object, run_jenga


def test_concepts_prints_the_consistency_and_writes_figure_3(lab: Path) -> None:
    proc = run_jenga(["concepts", "--repeats", "3", "--json"], lab)
    assert proc.returncode == 0, proc.stderr
    doc = one_json_object(proc.stdout)
    assert doc["repeats"] == 3
    assert Path(str(doc["figure"])).read_bytes()[:4] == b"\x89PNG"
    found = {c["concept"]: c["found"] for c in doc["concepts"]}  # type: ignore[attr-defined]
    assert found["no block"] == 3  # every push starts out of contact
