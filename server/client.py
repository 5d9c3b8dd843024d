"""A small Python client of the lab's REST API (``/api/v1``), for scripts and notebooks.

    lab = LabClient("http://127.0.0.1:8000")
    session = lab.create_session("sim", seed=0)
    job = lab.wait(lab.explore(session.id, towers=1))

Answers are the API's own schemas (:mod:`server.api.schemas`). A refused request raises
:class:`LabError` with the server's message; :meth:`LabClient.wait` follows a job's event
stream (Server-Sent Events) to its end, no polling.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from http import HTTPStatus
from typing import Any, Self

import httpx

from server.api.schemas import JobOut, LiveState, RunOut, RunPage, SessionOut

EventHandler = Callable[[str, dict[str, Any]], None]


class LabError(RuntimeError):
    """The server refused a request: ``status`` and its ``detail`` message."""

    def __init__(self, status: int, detail: Any) -> None:
        super().__init__(f"{status}: {detail}")
        self.status = status
        self.detail = detail


class LabClient:
    """The lab at ``base_url``; ``timeout`` seconds for each request (streams wait longer)."""

    def __init__(
        self, base_url: str = "http://127.0.0.1:8000", timeout: float = 30.0, token: str | None = None
    ) -> None:
        """``token``: the lab's access token, when it has one (``JENGA_TOKEN`` on the server)."""
        self.base_url = base_url.rstrip("/")
        headers = {} if token is None else {"Authorization": f"Bearer {token}"}
        self._http = httpx.Client(base_url=f"{self.base_url}/api/v1", timeout=timeout, headers=headers)

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _call(self, method: str, path: str, **kwargs: Any) -> Any:
        r = self._http.request(method, path, **kwargs)
        if r.status_code >= HTTPStatus.BAD_REQUEST:
            try:
                detail = r.json().get("detail", r.text)
            except ValueError:
                detail = r.text
            raise LabError(r.status_code, detail)
        return None if r.status_code == HTTPStatus.NO_CONTENT else r.json()

    # -- sessions ------------------------------------------------------------------------
    def create_session(self, kind: str = "sim", seed: int = 0) -> SessionOut:
        return SessionOut.model_validate(self._call("POST", "/sessions", json={"kind": kind, "seed": seed}))

    def session(self, session_id: int) -> SessionOut:
        return SessionOut.model_validate(self._call("GET", f"/sessions/{session_id}"))

    def sessions(self) -> list[SessionOut]:
        return [SessionOut.model_validate(s) for s in self._call("GET", "/sessions")]

    def live(self, session_id: int) -> LiveState:
        return LiveState.model_validate(self._call("GET", f"/sessions/{session_id}/live"))

    def reset_session(self, session_id: int) -> SessionOut:
        return SessionOut.model_validate(self._call("POST", f"/sessions/{session_id}/reset"))

    def close_session(self, session_id: int) -> None:
        self._call("DELETE", f"/sessions/{session_id}")

    # -- jobs ----------------------------------------------------------------------------
    def explore(self, session_id: int, *, towers: int = 1, seed: int = 0, max_pushes: int | None = None) -> JobOut:
        """Start an exploration on a session (it waits for the session's tower if need be)."""
        body = {"session_id": session_id, "towers": towers, "seed": seed, "max_pushes": max_pushes}
        return JobOut.model_validate(self._call("POST", "/jobs/explorations", json=body))

    def train(
        self,
        *,
        exploration_runs: list[int] | None = None,
        samples: int | None = None,
        seed: int = 0,
        iterations: int | None = None,
    ) -> JobOut:
        body = {"exploration_runs": exploration_runs, "samples": samples, "seed": seed, "iterations": iterations}
        return JobOut.model_validate(self._call("POST", "/jobs/trainings", json=body))

    def play(
        self,
        session_id: int,
        *,
        model: str | int = "shipped",
        towers: int = 1,
        seed: int = 1000,
        max_pushes: int | None = None,
        expected_max: bool = True,
        choice: str = "random",
        choice_config: dict[str, float] | None = None,
    ) -> JobOut:
        """Play games with ``model``: "shipped" or a finished training run's id; ``choice``
        "random" (the paper's) or "belief" (the tower belief's chooser, ``choice_config``
        ``{"info_weight", "min_loose"}``)."""
        body: dict[str, Any] = {
            "session_id": session_id,
            "model": str(model),
            "towers": towers,
            "seed": seed,
            "max_pushes": max_pushes,
            "expected_max": expected_max,
            "choice": choice,
        }
        if choice_config is not None:
            body["choice_config"] = choice_config
        return JobOut.model_validate(self._call("POST", "/jobs/games", json=body))

    def job(self, job_id: int) -> JobOut:
        return JobOut.model_validate(self._call("GET", f"/jobs/{job_id}"))

    def cancel(self, job_id: int) -> JobOut:
        return JobOut.model_validate(self._call("POST", f"/jobs/{job_id}/cancel"))

    def events(self, job_id: int, after: int = -1, read_timeout: float = 120.0) -> Iterator[tuple[str, dict[str, Any]]]:
        """The job's events ``(type, data)`` as they come, to its ``end`` event."""
        timeout = httpx.Timeout(self._http.timeout.connect, read=read_timeout)
        with self._http.stream("GET", f"/jobs/{job_id}/events", params={"after": after}, timeout=timeout) as r:
            if r.status_code >= HTTPStatus.BAD_REQUEST:
                r.read()
                raise LabError(r.status_code, r.json().get("detail", r.text))
            kind: str | None = None
            for line in r.iter_lines():
                if line.startswith("event:"):
                    kind = line.split(":", 1)[1].strip()
                elif line.startswith("data:") and kind is not None:
                    yield kind, json.loads(line.split(":", 1)[1])
                    kind = None

    def wait(self, job: JobOut | int, on_event: EventHandler | None = None) -> JobOut:
        """Follow the job to its end; returns it finished, failed or cancelled (raises
        :class:`LabError` if it did not finish, with its error)."""
        job_id = job if isinstance(job, int) else job.id
        for kind, data in self.events(job_id):
            if on_event is not None:
                on_event(kind, data)
            if kind == "end":
                break
        done = self.job(job_id)
        if done.status != "finished":
            raise LabError(409, f"job {job_id} ended {done.status}: {done.error}")
        return done

    # -- runs ----------------------------------------------------------------------------
    def runs(self, **filters: Any) -> RunPage:
        """A page of runs: ``kind``, ``status``, ``param`` ("KEY=VALUE"), ``order``, ``limit``, ``offset``."""
        return RunPage.model_validate(self._call("GET", "/runs", params=filters))

    def run(self, run_id: int) -> RunOut:
        return RunOut.model_validate(self._call("GET", f"/runs/{run_id}"))
