"""``/api/v1/jobs``: start an exploration, a training run or a game series (202 with the job
and its run id), follow it (status, progress, Server-Sent Events), cancel it."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from dataclasses import dataclass, replace
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Header, HTTPException, Query, Request, Response
from fastapi.responses import StreamingResponse
from fastapi.sse import format_sse_event
from pydantic import BaseModel
from pydantic_core import to_json

from jenga_core.experiments.evaluate import EvaluateRequest, Evaluation
from jenga_core.experiments.explore import Exploration, ExploreRequest
from jenga_core.experiments.grid import PRESETS
from jenga_core.experiments.play import Games, PlayRequest
from jenga_core.experiments.players import model_folder, player_for
from jenga_core.experiments.summary import games_summary
from jenga_core.experiments.train import Training, TrainRequest
from jenga_core.game.belief_choice import BeliefChoiceConfig
from server.api.deps import JobsDep, SessionsDep, SettingsDep, StoreDep
from server.api.location import located, set_location
from server.api.schemas import (
    MAX_ROW_ID,
    ChoiceConfigIn,
    ErrorOut,
    EvaluationCreate,
    ExplorationCreate,
    GamesCreate,
    IdPath,
    JobOut,
    JobStatus,
    TrainingCreate,
)
from server.job import Job
from server.job_summaries import evaluation_summary, exploration_summary, training_summary
from server.jobs import JobError, JobManager
from server.robot_play import robot_play_fields
from server.sessions import Session

router = APIRouter(prefix="/jobs", tags=["jobs"])

_ERRORS: dict[int | str, dict[str, Any]] = {
    400: {"model": ErrorOut, "description": "the stored data cannot serve the request"},
    404: {"model": ErrorOut, "description": "no such session or job"},
    409: {"model": ErrorOut, "description": "the session is busy or closed"},
}
KEEPALIVE_S = 15.0


_STARTED = {**_ERRORS, **located(202, "the job started (or queued): `Location` is where to follow it")}


def job_out(job: Job) -> JobOut:
    return JobOut.model_validate(job.view())


@dataclass(frozen=True)
class _Starter:
    """Starts a job for a request and answers it: 202 with the job, ``Location`` its path."""

    jobs: JobManager
    request: Request
    response: Response

    def __call__(
        self, kind: str, body: BaseModel, experiment: Any, summary: Any, session: Session | None = None
    ) -> JobOut:
        job = self.jobs.start(kind, body.model_dump(), experiment, summary, session=session)
        set_location(self.request, self.response, "get_job", job_id=job.id)
        return job_out(job)


def _starter(jobs: JobsDep, request: Request, response: Response) -> _Starter:
    return _Starter(jobs, request, response)


StartDep = Annotated[_Starter, Depends(_starter)]


@router.post("/explorations", status_code=202, response_model=JobOut, responses=_STARTED)
def start_exploration(body: ExplorationCreate, sessions: SessionsDep, store: StoreDep, start: StartDep) -> JobOut:
    """Explore ``towers`` new towers on a session with the nominal execution loop."""
    session = sessions.get(body.session_id)
    explore = ExploreRequest(towers=body.towers, seed=body.seed, max_pushes=body.max_pushes)
    return start("exploration", body, Exploration(store, explore), exploration_summary, session)


@router.post("/trainings", status_code=202, response_model=JobOut, responses=_STARTED)
def start_training(body: TrainingCreate, store: StoreDep, settings: SettingsDep, start: StartDep) -> JobOut:
    """Train HMA (concepts, then the BNN) on stored exploration runs; needs no session."""
    runs = tuple(body.exploration_runs) if body.exploration_runs else None
    train = TrainRequest(runs=runs, samples=body.samples, seed=body.seed, iterations=body.iterations)
    training = Training(store, train, settings.models_dir)
    return start("training", body, training, training_summary)


@router.post("/games", status_code=202, response_model=JobOut, responses=_STARTED)
def start_games(
    body: GamesCreate, sessions: SessionsDep, store: StoreDep, settings: SettingsDep, start: StartDep
) -> JobOut:
    """Play ``towers`` games with a trained model (``shipped`` or a training run's id) on a
    session; a robot session's controller sees and feels (the rig camera segmented and tracked,
    the filtered force), its camera images streamed to rerun; games are scored on the simulation.
    With ``choice`` belief (a sim session) the games pick their blocks by the model's belief over
    the tower (400 when its folder has no ``tower_belief.json``)."""
    session = sessions.get(body.session_id)
    robot = session.kind == "robot"
    player = player_for(body.model)
    if player != "hma" and robot:
        raise HTTPException(400, f"the {player} player plays simulated towers on their true state: use a sim session")
    choice_config = _choice_config(body)
    folder, model_run = model_folder(store, body.model, settings.shipped_model) if player == "hma" else (None, None)
    play = PlayRequest(
        model_dir=folder,
        player=player,
        towers=body.towers,
        seed=body.seed,
        max_pushes=body.max_pushes,
        inference=body.inference,
        expected_max=body.expected_max,
        model_run=model_run,
        choice=body.choice,
        choice_config=choice_config,
        **(robot_play_fields(settings) if robot else {}),
    )
    games = Games(store, play, camera=session.camera if robot else None, camera_every=settings.camera_every)
    return start("game", body, games, games_summary, session)


def _choice_config(body: GamesCreate) -> BeliefChoiceConfig:
    """The belief choice's weights the request asks for (a random choice weighs nothing)."""
    if body.choice == "random":
        return BeliefChoiceConfig()
    return BeliefChoiceConfig(**(body.choice_config or ChoiceConfigIn()).model_dump())


@router.post("/evaluations", status_code=202, response_model=JobOut, responses=_STARTED)
def start_evaluation(body: EvaluationCreate, store: StoreDep, settings: SettingsDep, start: StartDep) -> JobOut:
    """The learning curve: every method against sample budgets, scored on the same unseen
    towers, cells on worker processes (or the configured Ray cluster); needs no session."""
    if body.workers > settings.max_job_workers:
        raise HTTPException(
            400,
            f"workers {body.workers} is more than this lab allows ({settings.max_job_workers}, JENGA_MAX_JOB_WORKERS)",
        )
    config = PRESETS[body.preset]
    changes: dict[str, Any] = {"seed": body.seed}
    if body.methods:
        changes["methods"] = tuple(body.methods)
    if body.attempts is not None:
        changes["attempts"] = body.attempts
    evaluate = EvaluateRequest(replace(config, **changes), body.preset, body.workers, settings.ray_address)
    evaluation = Evaluation(store, settings.database, evaluate, settings.data_dir / "evaluations")
    return start("evaluation", body, evaluation, evaluation_summary)


@router.get("", response_model=list[JobOut])
def list_jobs(
    jobs: JobsDep,
    status: Annotated[JobStatus | None, Query()] = None,
    session_id: Annotated[int | None, Query()] = None,
) -> list[JobOut]:
    found = jobs.list()
    if status is not None:
        found = [j for j in found if j.status == status]
    if session_id is not None:
        found = [j for j in found if j.session_id == session_id]
    return [job_out(j) for j in found]


@router.get("/{job_id}", response_model=JobOut, responses={404: _ERRORS[404]})
def get_job(job_id: IdPath, jobs: JobsDep) -> JobOut:
    return job_out(jobs.get(job_id))


_CANCEL = {
    404: _ERRORS[404],
    409: {"model": ErrorOut, "description": "the job has ended: there is nothing to cancel"},
    **located(202, "the job is asked to stop: `Location` is where to follow it"),
}


@router.post("/{job_id}/cancel", status_code=202, response_model=JobOut, responses=_CANCEL)
def cancel_job(job_id: IdPath, jobs: JobsDep, request: Request, response: Response) -> JobOut:
    """Ask the job to stop: it stops at its next push step (training: within 100 ADVI
    iterations) and its run closes as ``cancelled`` with what it recorded. A job that has
    ended answers 409."""
    job = jobs.get(job_id)
    if job.terminal:
        raise JobError(f"job {job_id} has ended ({job.status}): there is nothing to cancel")
    set_location(request, response, "get_job", job_id=job_id)
    return job_out(jobs.cancel(job_id))


@dataclass(frozen=True)
class _Following:
    job: Job
    backlog: list[dict[str, Any]]
    queue: asyncio.Queue[list[dict[str, Any]]]
    over: bool
    after: int
    """The seq the stream follows from (it sends only later ones)."""


async def _following(
    job_id: IdPath,
    jobs: JobsDep,
    last_event_id: Annotated[int, Header(ge=-1, le=MAX_ROW_ID, description="resume after this seq")] = -1,
    after: Annotated[int, Query(ge=-1, le=MAX_ROW_ID, description="replay events after this seq")] = -1,
) -> AsyncIterator[_Following]:
    """The stream's subscription to the job, for as long as the request lasts: it ends when the
    response does, client gone or not (an async generator cut off mid-``yield`` is never
    finalised, so its own ``finally`` cannot be trusted to unsubscribe)."""
    job = jobs.get(job_id)
    start = last_event_id if last_event_id >= 0 else after
    backlog, q, over = job.subscribe(asyncio.get_running_loop(), start)
    try:
        yield _Following(job, backlog, q, over, start)
    finally:
        job.unsubscribe(q)


_EVENT_STREAM = {
    "description": "the job's events as Server-Sent Events (``event:`` its type, ``id:`` its seq, ``data:`` JSON)",
    "content": {
        "text/event-stream": {
            "itemSchema": {  # each event, as FastAPI's own SSE responses describe theirs
                "type": "object",
                "properties": {
                    "data": {"type": "string"},
                    "event": {"type": "string"},
                    "id": {"type": "string"},
                    "retry": {"type": "integer", "minimum": 0},
                },
            }
        }
    },
}


@router.get(
    "/{job_id}/events",
    response_class=StreamingResponse,
    responses={200: _EVENT_STREAM, 404: _ERRORS[404]},
)
async def job_events(request: Request, following: Annotated[_Following, Depends(_following)]) -> StreamingResponse:
    """The job's events (see ``JobEvent``) as Server-Sent Events, from the kept backlog on;
    the stream ends after the ``end`` event. ``Last-Event-ID`` (or ``after``) resumes."""
    return StreamingResponse(
        _event_stream(request, following),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
    )


async def _event_stream(request: Request, following: _Following) -> AsyncIterator[bytes]:
    """The stream's bytes: the backlog in one write, then each batch of events the job hands
    over (all that queued up while the stream waited) in one write; a keep-alive comment after
    ``KEEPALIVE_S`` of silence. Each event is encoded once for all streams (:func:`_wire`)."""
    if following.over:
        return
    sent = following.after
    batches = [following.backlog]
    while True:
        chunk, sent, ended = _frames(batches, sent)
        if chunk:
            yield chunk
        if ended:
            return
        try:
            async with asyncio.timeout(KEEPALIVE_S):
                batches = [await following.queue.get()]
        except TimeoutError:
            if await request.is_disconnected():
                return
            yield KEEPALIVE
            batches = []
            continue
        while not following.queue.empty():
            batches.append(following.queue.get_nowait())


KEEPALIVE = b": keep-alive\n\n"


def _frames(batches: list[list[dict[str, Any]]], sent: int) -> tuple[bytes, int, bool]:
    """The wire bytes of the events in ``batches`` after seq ``sent``, up to the ``end`` event;
    the last seq sent; whether the ``end`` event was among them."""
    frames = []
    for batch in batches:
        for event in batch:
            if event["seq"] <= sent:
                continue  # in the backlog and in a batch too
            frames.append(_wire(event))
            sent = event["seq"]
            if event["type"] == "end":
                return b"".join(frames), sent, True
    return b"".join(frames), sent, False


def _wire(event: dict[str, Any]) -> bytes:
    """The event on the wire, made once and shared by every stream that sends it (the same event
    dict goes to each subscriber: a hundred browsers were a hundred encodings of it)."""
    made = event.get("wire")
    if made is None:
        data = to_json(event["data"], inf_nan_mode="null").decode()
        made = event["wire"] = format_sse_event(data_str=data, event=event["type"], id=str(event["seq"]))
    return made
