"""Access: loopback is open; with a token every route, stream, file and page refuses requests
without it (header, cookie, or a one-time ?token= that sets the cookie); binding beyond
loopback without a token is refused; downloads cannot leave the data folder."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from pydantic import SecretStr

from server.access import TokenGate
from server.app import create_app
from server.settings import Settings
from tests.server.test_cli import run_jenga

TOKEN = "correct-horse-battery-staple"


@pytest.fixture(scope="module")
def gated(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    settings = Settings(data_dir=tmp_path_factory.mktemp("gated"), viewers=False, token=SecretStr(TOKEN))
    with TestClient(create_app(settings)) as client:
        yield client


PROTECTED = ["/api/v1/lab", "/api/v1/runs", "/api/v1/sessions", "/api/v1/jobs", "/api/v1/jobs/1/events", "/", "/docs"]


@pytest.mark.parametrize("path", PROTECTED)
def test_without_the_token_everything_is_refused(gated: TestClient, path: str) -> None:
    gated.cookies.clear()
    for headers in ({}, {"Authorization": "Bearer wrong-token-wrong-token"}, {"Authorization": TOKEN}):
        r = gated.get(path, headers=headers)
        assert r.status_code == 401, (path, headers)
        assert r.headers["www-authenticate"].startswith("Bearer") and "token" in r.json()["detail"]
    assert gated.get(path, params={"token": "nearly-" + TOKEN}).status_code == 401


def test_the_token_opens_it_by_header_or_by_a_cookie_set_once(gated: TestClient) -> None:
    gated.cookies.clear()
    assert gated.get("/api/v1/lab", headers={"Authorization": f"Bearer {TOKEN}"}).status_code == 200
    first = gated.get("/", params={"token": TOKEN})  # the dashboard's first visit
    assert first.status_code == 200 and "HttpOnly" in first.headers["set-cookie"]
    assert gated.get("/api/v1/runs").status_code == 200  # the cookie from now on
    assert gated.post("/api/v1/jobs/trainings", json={"exploration_runs": [5]}).status_code == 400
    gated.cookies.clear()
    assert gated.get("/api/v1/runs").status_code == 401


def test_a_short_token_is_refused() -> None:
    with pytest.raises(ValueError, match="16 characters"):
        TokenGate(create_app(Settings(viewers=False)), "short")


def test_serving_beyond_loopback_needs_a_token(tmp_path: Path) -> None:
    proc = run_jenga(["serve", "--host", "0.0.0.0", "--port", "1"], tmp_path)
    assert proc.returncode != 0 and "JENGA_TOKEN" in proc.stderr


def test_downloads_cannot_leave_the_data_folder(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path, viewers=False)
    outside = tmp_path.parent / "secret.txt"
    outside.write_text("not for the web")
    with TestClient(create_app(settings)) as c:
        for path in (
            "/../secret.txt",
            "/%2e%2e/secret.txt",
            "/..%2fsecret.txt",
            "/api/v1/runs/1/artifacts/..%2F..%2Fsecret.txt",
            "/static/../../secret.txt",
        ):
            r = c.get(path)
            assert r.status_code in (404, 422) and "not for the web" not in r.text, path
