"""``jenga soak`` in small: sessions exploring under clients that read and drop streams lose no
sample and see no error; and the memory verdict and growth figures it prints."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from server.ops.soak import SoakReading, SoakResult, soak


def test_a_short_soak_loses_nothing_and_samples_the_memory(tmp_path: Path) -> None:
    readings: list[SoakReading] = []
    result = soak(tmp_path, sessions=2, clients=3, seconds=25.0, keep_jobs=1, max_pushes=2, progress=readings.append)
    assert result.errors == 0, result.error_examples
    assert result.samples_lost == 0 and result.jobs_failed == 0
    assert result.jobs_finished >= 2, "short jobs end within the soak (and are let go: keep_jobs=1)"
    assert result.samples > 0 and result.requests > 0
    assert len(result.rss_mb) == len(result.rss_seconds) >= 4
    assert result.rss_seconds == sorted(result.rss_seconds) and result.rss_seconds[-2] <= result.seconds
    assert len(result.growth_mb_per_minute) == 3
    # progress: one reading as each memory sample is taken, the same figures, counts that only grow
    assert [r.rss_mb for r in readings] == result.rss_mb[:-1]
    assert [r.seconds for r in readings] == result.rss_seconds[:-1]
    for before, after in itertools.pairwise(readings):
        assert after.samples >= before.samples and after.requests >= before.requests
    assert readings[-1].samples > 0 and readings[-1].errors == 0


def _result(rss: list[float]) -> SoakResult:
    n = len(rss)
    return SoakResult(
        sessions=1, clients=0, keep_jobs=1, seconds=600.0, samples=0, samples_per_second=0.0,
        per_session_samples_per_second=[0.0], jobs_finished=0, jobs_failed=0, requests=0, stream_drops=0,
        errors=0, error_examples=[], samples_lost=0, rss_mb=rss, rss_seconds=[600.0 * k / (n - 2) for k in range(n)],
    )  # fmt: skip


def test_memory_growing_to_the_end_is_not_settled_and_its_rate_is_per_minute() -> None:
    rising = _result([600.0 + 3.0 * k for k in range(31)] + [550.0])  # 3 MB every 20 s, then cancelled
    assert not rising.memory_settled
    assert rising.growth_mb_per_minute == pytest.approx([9.0, 9.0, 9.0])
    levelled = _result([600.0 + min(k, 10) * 3.0 for k in range(31)] + [550.0])  # flat after a third
    assert levelled.memory_settled
    assert levelled.growth_mb_per_minute == pytest.approx([9.0, 0.0, 0.0])
    assert not _result([600.0, 601.0, 550.0]).memory_settled, "too few samples to tell"
