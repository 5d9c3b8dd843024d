"""The driver guide's example runs as written."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import jenga_core.robot

GUIDE = Path(jenga_core.robot.__file__).resolve().parent / "README.md"


def test_the_driver_guide_example_runs(capsys: pytest.CaptureFixture[str]) -> None:
    blocks = re.findall(r"```python\n(.*?)```", GUIDE.read_text(), flags=re.S)
    assert len(blocks) == 1
    exec(compile(blocks[0], str(GUIDE), "exec"), {})
    printed = capsys.readouterr().out
    assert "['image', 'force', 'finger_position', 'time']" in printed
    assert "emergency-stopped" in printed
