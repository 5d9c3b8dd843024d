"""The served app with its live viewers on: a session's tower in viser, a run's rerun
recording saved, listed as its artifact, downloadable and replayable."""

from __future__ import annotations

from pathlib import Path
from urllib.parse import parse_qs, urlparse

import httpx
from fastapi.testclient import TestClient
from rerun.chunk import RrdReader

from server.app import create_app
from server.settings import Settings

WAIT_S = 240.0


def test_a_session_is_shown_in_viser_and_its_run_saved_for_rerun(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path, viser_port=0, rerun_web_port=0, rerun_grpc_port=0)
    app = create_app(settings)
    with TestClient(app) as client:
        lab = client.get("/api/v1/lab").json()
        assert lab["viser_url"] == "/viewers/viser/"
        assert lab["rerun_url"].startswith("/viewers/rerun/") and "url=rerun%2Bhttp" in lab["rerun_url"]
        # both viewers answer through the lab, under its content security policy
        for url in (lab["viser_url"], lab["rerun_url"]):
            page = client.get(url)
            assert page.status_code == 200 and "default-src 'self'" in page.headers["content-security-policy"]
        # and on loopback themselves
        assert httpx.get(app.state.viser_url, timeout=10).status_code == 200

        sid = client.post("/api/v1/sessions", json={"seed": 2}).json()["id"]
        app.state.sessions.get(sid).ready.result(timeout=WAIT_S)
        viser_view = app.state.hub.sinks[0]
        assert viser_view.node_name(str(sid)) is not None
        frames_before = viser_view.sent_count(str(sid))

        body = {"session_id": sid, "towers": 1, "seed": 8, "max_pushes": 2}
        job = client.post("/api/v1/jobs/explorations", json=body).json()
        assert app.state.jobs.get(job["id"]).ended.wait(WAIT_S)
        assert client.get(f"/api/v1/jobs/{job['id']}").json()["status"] == "finished"
        assert viser_view.sent_count(str(sid)) > frames_before + 10  # the physics was streamed

        run_id = job["run_id"]
        kinds = [a["kind"] for a in client.get(f"/api/v1/runs/{run_id}/artifacts").json()]
        assert "rerun/recording" in kinds
        rrd = client.get(f"/api/v1/runs/{run_id}/recording.rrd")
        assert rrd.status_code == 200 and rrd.headers["access-control-allow-origin"].startswith("http://127.0.0.1")
        path = tmp_path / "downloaded.rrd"
        path.write_bytes(rrd.content)
        assert [r.recording_id for r in RrdReader(path).recordings()] == [f"jenga-run-{run_id}"]
        replay = client.get(f"/api/v1/runs/{run_id}/replay").json()
        assert replay["rrd_url"].endswith(f"/api/v1/runs/{run_id}/recording.rrd")
        assert parse_qs(urlparse(replay["viewer_url"]).query)["url"] == [replay["rrd_url"]]
        assert client.get("/api/v1/runs/987654/recording.rrd").status_code == 404
