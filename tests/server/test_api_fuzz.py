"""Property-based fuzzing of the whole REST API from its own OpenAPI schema (schemathesis):
every operation with generated requests (valid and invalid), then stateful sequences that
follow the links between operations (create a session, start a job, cancel it, delete...).
No answer may be a 5xx or break the schema: every status and body must be the documented one.

Jobs that fuzzed requests start are cancelled after each request, so the lab stays light; the
SSE stream (a long-lived response) is fuzzed for its errors only, in the jobs API tests."""

from __future__ import annotations

import collections
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
import schemathesis
from fastapi import FastAPI
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from hypothesis.errors import Unsatisfiable
from schemathesis.config import SchemathesisConfig
from schemathesis.core.result import Err, Ok
from schemathesis.generation import GenerationMode

from jenga_core.bench.store import synthetic_push
from jenga_core.sim.tower import TowerSpec
from jenga_core.store import schema as db
from server.app import create_app
from server.settings import Settings

EXAMPLES_PER_OPERATION = 50
MIN_REQUESTS = 2000
STATEFUL_EXAMPLES = 15
RUN_CALLS = ("GET /api/v1/runs/{run_id}", "DELETE /api/v1/runs/{run_id}", "GET /api/v1/runs/{run_id}")
SESSION_CALLS = ("DELETE /api/v1/sessions/{session_id}", "GET /api/v1/sessions/{session_id}")

CONFIG = SchemathesisConfig.from_dict(
    # A request the schema allows can still name data the lab does not have (a run without
    # samples to train on, a model that is not an HMA model): that is a documented 400.
    {"checks": {"positive_data_acceptance": {"expected-statuses": ["2xx", "400", "404", "409"]}}}
)


@dataclass
class Fuzzed:
    requests: collections.Counter[str] = field(default_factory=collections.Counter)
    failures: list[str] = field(default_factory=list)


@pytest.fixture(scope="module")
def app(tmp_path_factory: pytest.TempPathFactory) -> Iterator[FastAPI]:
    data = tmp_path_factory.mktemp("fuzz-lab")
    lab = create_app(Settings(data_dir=data, viewers=False, max_sessions=3, job_workers=1, max_job_workers=1))
    with TestClient(lab):
        store = lab.state.store
        run = store.open_run(db.RunKind.EXPLORATION, {"towers": 1}, seed=0)
        tower = store.add_tower(run, TowerSpec.sample(0))
        store.append_push(run, tower, 0, synthetic_push(np.random.default_rng(0), 6))
        store.close_run(run, db.RunStatus.FINISHED)
        figure = data / "figure.png"
        figure.write_bytes(b"\x89PNG\r\n\x1a\n")
        store.add_model_artifact(run, "figure/test", figure, {})
        yield lab


def _settle(app: FastAPI) -> None:
    for job in app.state.jobs.list():
        app.state.jobs.cancel(job.id)


def _failure(label: str, exc: BaseException) -> str:
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    keep = [line for line in lines if line.startswith(("- ST", "[", "curl"))] or lines[:3]
    return f"{label}: {type(exc).__name__}: {' | '.join(keep)}"


def _fuzz(op: Any, app: FastAPI, seen: Fuzzed, mode: GenerationMode) -> None:
    """``EXAMPLES_PER_OPERATION`` generated requests to ``op`` (valid ones, or ones the schema
    forbids), every check applied."""

    @given(case=op.as_strategy(mode))
    @settings(
        max_examples=EXAMPLES_PER_OPERATION,
        deadline=None,
        suppress_health_check=list(HealthCheck),
        phases=[Phase.explicit, Phase.generate],
        database=None,
    )
    def fuzz(case: Any) -> None:
        seen.requests[op.label] += 1
        try:
            case.call_and_validate()
        except (Exception, BaseExceptionGroup) as exc:  # failed checks: keep going, report them all
            seen.failures.append(_failure(op.label, exc))
        finally:
            _settle(app)

    try:
        fuzz()
    except Unsatisfiable:
        if mode == GenerationMode.POSITIVE or list(op.iter_parameters()) or len(op.body):
            raise
        # an operation that takes nothing has no invalid request to make (GET /lab)


def test_every_operation_answers_generated_requests_as_documented(app: FastAPI) -> None:
    schema = schemathesis.openapi.from_asgi("/openapi.json", app, config=CONFIG)
    seen = Fuzzed()
    for result in schema.get_all_operations():
        if isinstance(result, Err):  # the operation's own schema is invalid
            seen.failures.append(f"invalid schema: {result.err()}")
            continue
        op = result.ok()
        if not op.path.endswith("/events"):
            for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
                _fuzz(op, app, seen, mode)
    total = sum(seen.requests.values())
    failed = "\n".join(sorted(set(seen.failures)))
    assert not seen.failures, f"{len(seen.failures)} of {total} requests failed:\n{failed}"
    assert total >= MIN_REQUESTS, seen.requests
    assert len(seen.requests) >= 20  # every operation was reached


def test_sequences_create_a_session_start_a_job_cancel_it_and_delete(app: FastAPI) -> None:
    """Sequences through the lab's state: each draws a session, a job on it, what to do with
    the job, and deletions, every request generated from the schema with the ids of the
    earlier answers filled in (so the draws never depend on the answers)."""
    schema = schemathesis.openapi.from_asgi("/openapi.json", app, config=CONFIG)
    ops = {
        f"{o.method.upper()} {o.path}": o for o in (r.ok() for r in schema.get_all_operations() if isinstance(r, Ok))
    }
    seen = Fuzzed()
    jobs = ["/api/v1/jobs/explorations", "/api/v1/jobs/games"]
    then = ["GET /api/v1/jobs/{job_id}", "POST /api/v1/jobs/{job_id}/cancel", "GET /api/v1/jobs/{job_id}/events"]

    def call(case: Any, label: str) -> Any:
        seen.requests[label] += 1
        try:
            return case.call_and_validate()
        except (Exception, BaseExceptionGroup) as exc:
            seen.failures.append(_failure(label, exc))
            return None

    @given(data=st.data())
    @settings(
        max_examples=STATEFUL_EXAMPLES,
        deadline=None,
        suppress_health_check=list(HealthCheck),
        phases=[Phase.generate],
        database=None,
    )
    def sequence(data: st.DataObject) -> None:
        # every draw first, then the calls: what is drawn never depends on what was answered
        create = data.draw(ops["POST /api/v1/sessions"].as_strategy())
        job_path = data.draw(st.sampled_from(jobs))
        start = data.draw(ops[f"POST {job_path}"].as_strategy())
        follow = [
            (label, data.draw(ops[label].as_strategy()))
            for label in data.draw(st.lists(st.sampled_from(then), min_size=1, max_size=3))
        ]
        run_calls = [(label, data.draw(ops[label].as_strategy())) for label in RUN_CALLS]
        session_calls = [(label, data.draw(ops[label].as_strategy())) for label in SESSION_CALLS]

        created = call(create, "POST /api/v1/sessions")
        if created is None or created.status_code != 201:
            return
        sid = created.json()["id"]
        app.state.sessions.get(sid).ready.result(timeout=60)
        if isinstance(start.body, dict):
            start.body["session_id"] = sid
            if job_path.endswith("/games"):
                start.body["expected_max"] = False  # no probing the tower first, to stay quick
        started = call(start, f"POST {job_path}")
        if started is not None and started.status_code == 202:
            job = started.json()
            for label, case in follow:
                case.path_parameters = {"job_id": job["id"]}
                if label.endswith("/events"):
                    _settle(app)  # the stream ends with the job
                call(case, label)
            _settle(app)
            app.state.jobs.get(job["id"]).ended.wait(60)
            for label, case in run_calls:
                case.path_parameters = {"run_id": job["run_id"]}
                call(case, label)
        for label, case in session_calls:
            case.path_parameters = {"session_id": sid}
            call(case, label)

    sequence()
    failed = "\n".join(sorted(set(seen.failures)))
    assert not seen.failures, f"{len(seen.failures)} failed:\n{failed}"
    assert seen.requests["POST /api/v1/sessions"] == STATEFUL_EXAMPLES
    assert seen.requests["DELETE /api/v1/runs/{run_id}"] > 0 and seen.requests["POST /api/v1/jobs/{job_id}/cancel"] > 0
