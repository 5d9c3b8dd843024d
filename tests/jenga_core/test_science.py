"""The golden test of the science version: a short fixed exploration, the models fitted on it and
a short game give the digest recorded for :data:`jenga_core.SCIENCE_VERSION`. A change that
alters their samples fails here until the version is bumped and the digest recorded again."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from jenga_core import SCIENCE_VERSION
from jenga_core.science import ScienceDigest, science_digest

RECORDED = Path(__file__).parent / "science_digest.json"
HOW = (
    "if the change is meant to alter results, bump jenga_core.SCIENCE_VERSION and record the digest"
    f" again: `jenga science --json > {RECORDED.relative_to(Path(__file__).parents[2])}`"
)


@pytest.fixture(scope="module")
def digest() -> ScienceDigest:
    return science_digest()


def test_the_recorded_digest_is_of_this_science_version() -> None:
    recorded = ScienceDigest.from_json(json.loads(RECORDED.read_text()))
    assert recorded.science_version == SCIENCE_VERSION, (
        f"{RECORDED.name} is of science version {recorded.science_version}, the code says {SCIENCE_VERSION}: {HOW}"
    )


def test_the_science_computes_the_recorded_digest(digest: ScienceDigest) -> None:
    recorded = ScienceDigest.from_json(json.loads(RECORDED.read_text()))
    changed = digest.differences(recorded)
    assert not changed, (
        f"the samples of science version {SCIENCE_VERSION} changed:\n  " + "\n  ".join(changed[:8]) + f"\n{HOW}"
    )


def test_the_digest_sees_a_change_of_a_few_parts_in_a_million(digest: ScienceDigest) -> None:
    assert digest.differences(digest) == []
    moved = {k: dict(v) for k, v in digest.parts.items()}
    sums = list(moved["exploration"]["state_sums"])
    sums[2] *= 1 + 5e-6
    moved["exploration"]["state_sums"] = sums
    (line,) = replace(digest, parts=moved).differences(digest)
    assert line.startswith("exploration.state_sums:")
    moved["game"] = {**moved["game"], "score": moved["game"]["score"] + 1}
    assert len(replace(digest, parts=moved).differences(digest)) == 2
    assert replace(digest, science_version=SCIENCE_VERSION + 1).differences(digest)
