from __future__ import annotations

from pathlib import Path

import pytest

from jenga_core.store import schema as db
from jenga_core.store.store import TrialStore


def test_closing_marks_a_run_finished_failed_or_cancelled(tmp_path: Path) -> None:
    store = TrialStore.open(f"sqlite:///{tmp_path / 'j.db'}")
    ok = store.open_run(db.RunKind.TRAINING, {})
    with store.closing(ok):
        pass
    assert store.get_run(ok).status == db.RunStatus.FINISHED

    bad = store.open_run(db.RunKind.TRAINING, {})
    with pytest.raises(ZeroDivisionError), store.closing(bad):
        _ = 1 / 0
    info = store.get_run(bad)
    assert info.status == db.RunStatus.FAILED
    assert "ZeroDivisionError" in (info.error or "")

    stopped = store.open_run(db.RunKind.GAME, {})
    with pytest.raises(KeyboardInterrupt), store.closing(stopped):
        raise KeyboardInterrupt
    assert store.get_run(stopped).status == db.RunStatus.CANCELLED
