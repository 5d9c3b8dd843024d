"""A hundred clients on one job's event stream, most dropping mid-stream as closed tabs: the
job runs to its end with nothing lost, every client that stayed gets the end, and no stream is
left subscribed."""

from __future__ import annotations

import asyncio
import random
from pathlib import Path

import httpx

from server.app import create_app
from server.serving import serving
from server.settings import Settings

CLIENTS = 100
WAIT_S = 240.0


async def _follow(url: str, job_id: int, drop_after: int | None) -> bool:
    """Read the job's stream; drop it after ``drop_after`` lines (None: to the end). Whether
    the end event came."""
    timeout = httpx.Timeout(30.0, read=WAIT_S)
    async with (
        httpx.AsyncClient(base_url=url, timeout=timeout) as http,
        http.stream("GET", f"/api/v1/jobs/{job_id}/events") as r,
    ):
        assert r.status_code == 200
        n = 0
        async for line in r.aiter_lines():
            if line.startswith("event: end"):
                return True
            n += 1
            if drop_after is not None and n >= drop_after:
                return False
    return False


async def _crowd(url: str, job_id: int) -> list[bool]:
    rng = random.Random(0)
    drops = [None if k % 4 == 0 else rng.randint(1, 400) for k in range(CLIENTS)]
    return await asyncio.gather(*(_follow(url, job_id, d) for d in drops))


def test_a_hundred_streams_and_their_drops_leave_the_job_whole(tmp_path: Path) -> None:
    app = create_app(Settings(data_dir=tmp_path, viewers=False))
    with serving(app) as url, httpx.Client(base_url=f"{url}/api/v1", timeout=60) as http:
        sid = http.post("/sessions", json={"kind": "sim", "seed": 2}).json()["id"]
        job = http.post("/jobs/explorations", json={"session_id": sid, "towers": 1, "seed": 2, "max_pushes": 8}).json()
        ended = asyncio.run(_crowd(url, job["id"]))
        assert app.state.jobs.get(job["id"]).ended.wait(WAIT_S)
        done = http.get(f"/jobs/{job['id']}").json()
        assert done["status"] == "finished", done["error"]
        assert all(ended[::4]), "every client that stayed saw the end"
        # every stream leaves: those that stayed once they sent the end, the dropped ones once gone
        assert app.state.jobs.get(job["id"]).wait_unsubscribed(60), app.state.jobs.get(job["id"]).subscribers
        assert app.state.store.count_samples(done["run_id"]) == app.state.jobs.get(job["id"]).samples > 0
