"""The command tests' shared lab: a data folder with one short exploration."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.server.test_cli import run_jenga


@pytest.fixture(scope="package")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A data folder with one short exploration (one tower, 8 pushes)."""
    data = tmp_path_factory.mktemp("lab")
    proc = run_jenga(["explore", "--towers", "1", "--seed", "5", "--max-pushes", "8", "--json"], data)
    assert proc.returncode == 0, proc.stderr
    return data
