"""``jenga bench streams``: clients in a process of their own follow a session's event stream;
every one of them gets every sample the job streamed while they followed, and the rates are
measured (their figures are the bench's, not asserted here)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.server.test_cli import one_json_object, run_jenga


def test_bench_streams_measures_the_rate_and_loses_no_sample(tmp_path: Path) -> None:
    done = run_jenga(["bench", "streams", "--clients", "4", "--window", "2", "--json"], tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    doc = one_json_object(done.stdout)
    assert doc["clients"] == 4
    assert isinstance(doc["streamed"], int) and doc["streamed"] > 0, "the job streamed samples in the window"
    assert doc["received"] == [doc["streamed"]] * 4, "every client got every sample of the window"
    assert doc["lossless"] is True
    control = doc["control"]
    assert isinstance(control, list) and len(control) == 3 and all(r > 0 for r in control), "the control lab explored"
    kept = doc["kept_rate"]
    assert isinstance(kept, float) and kept == pytest.approx(doc["crowded"] / control[1])
    for key in ("before", "crowded", "after"):
        rate = doc[key]
        assert isinstance(rate, float) and rate > 0, key
    lab, crowd = doc["server_cores"], doc["crowd_cores"]
    assert isinstance(lab, list) and len(lab) == 3 and all(isinstance(c, float) and 0 < c < 64 for c in lab)
    assert isinstance(crowd, float) and 0 < crowd < 64, "the clients used some CPU"
    assert list(tmp_path.glob("jenga-bench-streams-*")) == [], "its lab folder is removed"
