"""The live viewers through the lab's own address, behind its token (server/api/routes/viewers.py).

A real server (uvicorn on loopback, with a token and both viewers): without the token every viewer
route, page, gRPC-web call and websocket is refused; with it, viser's page and websocket and
rerun's page and gRPC-web stream come through; the lab tells the dashboard the proxied links;
the token never travels on to a viewer; and in Debian's Chromium both viewers load through the
proxy, viser says it is connected, and rerun's page reads its live stream without calling
anywhere but the lab."""

from __future__ import annotations

import asyncio
from collections.abc import Iterator
from dataclasses import dataclass
from urllib.parse import unquote

import httpx
import pytest
import viser
import websockets
import websockets.exceptions
from fastapi import FastAPI
from playwright.sync_api import expect, sync_playwright
from pydantic import SecretStr
from websockets.typing import Subprotocol

from server.api.routes.viewers import PRIVATE, _headers, proxied_viewer_urls
from server.csp import LAB_POLICY
from server.settings import Settings
from tests.server.test_dashboard_browser import CHROMIUM, _free_port, _serve, _stop

TOKEN = "proxy-test-token-0123456789"
BEARER = {"Authorization": f"Bearer {TOKEN}"}
LOAD_MS = 90_000


@dataclass
class Lab:
    url: str
    app: FastAPI


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Lab]:
    settings = Settings(
        data_dir=tmp_path_factory.mktemp("proxy-lab"),
        port=_free_port(),
        viser_port=_free_port(),
        rerun_web_port=_free_port(),
        rerun_grpc_port=_free_port(),
        token=SecretStr(TOKEN),
    )
    server, thread, app = _serve(settings)
    if not server.started:
        _stop(server, thread)
        pytest.skip("the live viewers failed to start here")
    try:
        yield Lab(url=f"http://127.0.0.1:{settings.port}", app=app)
    finally:
        _stop(server, thread)


def _viser_first_message(url: str, headers: dict[str, str]) -> bytes:
    async def first() -> bytes:
        version = Subprotocol(f"viser-v{viser.__version__}")  # viser refuses a client of another version
        async with websockets.connect(url, additional_headers=headers, subprotocols=[version]) as socket:
            message = await asyncio.wait_for(socket.recv(), 30)
            assert isinstance(message, bytes)
            return message

    return asyncio.run(first())


def test_without_the_token_no_viewer_route_answers(lab: Lab) -> None:
    for path in ("/viewers/viser/", "/viewers/rerun/", "/viewers/rerun/re_viewer.js"):
        assert httpx.get(lab.url + path).status_code == 401, path
    grpc = "/rerun.sdk_comms.v1alpha1.MessageProxyService/ReadMessages"
    assert httpx.post(lab.url + grpc, content=b"").status_code == 401
    with pytest.raises(websockets.exceptions.InvalidStatus, match=r"HTTP (401|403)"):
        _viser_first_message(lab.url.replace("http", "ws") + "/viewers/viser", {})
    wrong = {"Authorization": "Bearer not-the-token-at-all"}
    assert httpx.get(lab.url + "/viewers/viser/", headers=wrong).status_code == 401


def test_with_the_token_both_viewers_come_through(lab: Lab) -> None:
    page = httpx.get(lab.url + "/viewers/viser/", headers=BEARER)
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html") and len(page.content) > 1000
    message = _viser_first_message(lab.url.replace("http", "ws") + "/viewers/viser", BEARER)
    assert len(message) > 0  # viser's first state message, through the proxy
    rerun = httpx.get(lab.url + "/viewers/rerun/", headers=BEARER)
    assert rerun.status_code == 200 and b"re_viewer.js" in rerun.content
    assert rerun.headers["content-security-policy"] == LAB_POLICY
    assert httpx.get(lab.url + "/viewers/rerun/re_viewer_bg.wasm", headers=BEARER).content[:4] == b"\0asm"
    info = httpx.get(lab.url + "/api/v1/lab", headers=BEARER).json()
    assert info["viser_url"] == "/viewers/viser/"
    assert unquote(info["rerun_url"]) == f"/viewers/rerun/?url=rerun+{lab.url}/proxy"
    assert "/viewers/" not in str(httpx.get(lab.url + "/openapi.json", headers=BEARER).json()["paths"])


def test_the_token_and_cookies_stay_with_the_lab() -> None:
    sent = [("Authorization", "Bearer x"), ("Cookie", "jenga_token=x"), ("Accept", "*/*"), ("Host", "lab")]
    assert _headers(sent) == {"Accept": "*/*"}
    assert {"authorization", "cookie", "set-cookie"} <= PRIVATE
    assert proxied_viewer_urls("https://lab.example:8443/", None) == ("/viewers/viser/", None)
    _, rerun = proxied_viewer_urls("https://lab.example:8443/", "http://127.0.0.1:9090")
    assert rerun is not None and unquote(rerun).endswith("url=rerun+https://lab.example:8443/proxy")


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (the Makefile installs it)")
def test_a_browser_with_the_token_sees_both_viewers_through_the_lab(lab: Lab) -> None:
    assert CHROMIUM is not None
    info = httpx.get(lab.url + "/api/v1/lab", headers=BEARER).json()
    with sync_playwright() as p:
        gl = ["--use-gl=swiftshader", "--enable-unsafe-swiftshader"]
        browser = p.chromium.launch(executable_path=CHROMIUM, args=gl)
        try:
            page = browser.new_page()
            page.goto(f"{lab.url}/?token={TOKEN}")  # the first visit sets the lab's cookie
            page.goto(lab.url + info["viser_url"])
            expect(page.get_by_text("Connected")).to_be_visible(timeout=LOAD_MS)
            reached: list[str] = []  # outside requests that got an answer
            page.on("requestfinished", lambda r: None if r.url.startswith(lab.url) else reached.append(r.url))
            with page.expect_response(lambda r: "MessageProxyService/ReadMessages" in r.url, timeout=LOAD_MS) as grpc:
                page.goto(lab.url + info["rerun_url"])
            assert grpc.value.status == 200
            # the lab's policy blocks fonts, analytics and release checks before they leave
            assert reached == []
        finally:
            browser.close()
