"""The dashboard in a real browser: Debian's Chromium, headless, driven by playwright, against the
real server (uvicorn on a free loopback port, viewers on free ports). A session is created and
settles, an exploration runs on it with the tower in the embedded viser view and the push trace
and belief bars updating from the job's event stream; the run appears in the runs list and its
page opens; the forms check the API's limits and show its refusals; the runs list pages through
many runs and two runs are compared; a belief-choice game's run page shows its tower-belief
grids and the games form offers the block choice. A screenshot of each page is written to
``$JENGA_SCREENSHOTS`` (default: the test's temporary folder)."""

from __future__ import annotations

import os
import re
import shutil
import socket
import threading
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlparse

import cv2
import numpy as np
import pytest
import uvicorn
from fastapi import FastAPI
from playwright.sync_api import Browser, Page, Route, expect, sync_playwright

from jenga_core.bench.store import synthetic_push
from jenga_core.sim.blocks import TowerSpec
from jenga_core.store import schema as db
from jenga_core.store.store import TrialStore
from server.app import create_app
from server.settings import Settings

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
START_S = 60.0
"""The server's start (database, viewers) at most."""
SETTLE_MS = 90_000
"""A new session's tower is built and settled (a few seconds; generous on a shared 2-core box)."""
JOB_MS = 90_000
"""A 1-tower job of 3 pushes runs (seconds), the games model loads."""
UI_MS = 30_000
"""The page shows what the API answered, or takes a click (the embedded viser draws with
software WebGL in the same renderer: on a loaded 2-core box a click once waited over 15 s)."""

pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="Debian's chromium is not installed (apt-get install chromium; the Makefile does)"
)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


class _Server(uvicorn.Server):
    """uvicorn that says when its start-up (the app's lifespan included) is over."""

    def __init__(self, config: uvicorn.Config) -> None:
        super().__init__(config)
        self.ready = threading.Event()

    async def startup(self, sockets: list[socket.socket] | None = None) -> None:
        try:
            await super().startup(sockets)
        finally:
            self.ready.set()


@dataclass
class Lab:
    url: str
    app: FastAPI
    viewers: bool
    shots: Path
    store_dir: Path
    """The lab's data folder (its trial database)."""

    @property
    def store(self) -> TrialStore:
        store: TrialStore = self.app.state.store
        return store

    def shot(self, page: Page, name: str) -> Path:
        path = self.shots / f"{name}.png"
        page.evaluate("window.scrollTo(0, 0)")
        page.screenshot(path=str(path), full_page=True)
        return path


def _serve(settings: Settings) -> tuple[_Server, threading.Thread, FastAPI]:
    app = create_app(settings)
    port = settings.port
    server = _Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, name="dashboard-test-server", daemon=True)
    thread.start()
    if not server.ready.wait(START_S):
        server.should_exit = True
        pytest.fail(f"the server did not start within {START_S:.0f} s")
    return server, thread, app


def _stop(server: _Server, thread: threading.Thread) -> None:
    server.should_exit = True
    thread.join(timeout=60)


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Lab]:
    data = tmp_path_factory.mktemp("dashboard-lab")
    shots = Path(os.environ.get("JENGA_SCREENSHOTS") or data / "screenshots")
    shots.mkdir(parents=True, exist_ok=True)

    def settings(viewers: bool) -> Settings:
        return Settings(
            data_dir=data,
            port=_free_port(),
            viewers=viewers,
            viser_port=_free_port(),
            rerun_web_port=_free_port(),
            rerun_grpc_port=_free_port(),
        )

    viewers = True
    first = settings(viewers=True)
    server, thread, app = _serve(first)
    if not server.started:
        _stop(server, thread)
        warnings.warn("the live viewers failed to start here: the dashboard is tested with viewers off", stacklevel=1)
        viewers = False
        first = settings(viewers=False)
        server, thread, app = _serve(first)
        assert server.started, "the server did not start, even without viewers"
    try:
        yield Lab(url=f"http://127.0.0.1:{first.port}", app=app, viewers=viewers, shots=shots, store_dir=data)
    finally:
        _stop(server, thread)


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    with sync_playwright() as p:
        b = p.chromium.launch(
            executable_path=CHROMIUM,
            headless=True,
            args=[
                "--no-sandbox",
                "--disable-dev-shm-usage",
                "--enable-unsafe-swiftshader",
                # loopback only: no name resolves, and chromium's own background traffic is off
                "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1, EXCLUDE localhost",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-domain-reliability",
                "--disable-sync",
                "--no-first-run",
            ],
        )
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def page(browser: Browser) -> Iterator[Page]:
    context = browser.new_context(viewport={"width": 1400, "height": 1000})
    outside: list[str] = []

    def loopback_only(route: Route) -> None:
        # the embedded viewers reach for web fonts and analytics: nothing leaves this machine
        host = urlparse(route.request.url).hostname
        if host in ("127.0.0.1", "localhost") or route.request.url.startswith(("data:", "blob:")):
            route.continue_()
        else:
            outside.append(route.request.url)
            route.abort()

    context.route("**/*", loopback_only)
    pg = context.new_page()
    pg.set_default_timeout(UI_MS)
    expect.set_options(timeout=UI_MS)
    errors: list[str] = []
    pg.on("pageerror", lambda exc: errors.append(str(exc)))
    yield pg
    context.close()
    assert not errors, f"the dashboard threw: {errors}"
    assert not outside, f"requests left the loopback address: {outside}"


def _testid(name: str) -> str:
    return f'[data-testid="{name}"]'


def _number(page: Page, testid: str, attr: str) -> float:
    value = page.locator(_testid(testid)).get_attribute(attr)
    assert value is not None, f"{testid} has no {attr}"
    return float(value)


def _shots_written(shots: list[Path]) -> None:
    for shot in shots:
        assert shot.is_file() and shot.stat().st_size > 10_000, f"{shot} is missing or blank"


def _create_session(lab: Lab, page: Page) -> Path:
    """Open the dashboard, create a session; the page moves to it and its tower settles."""
    page.goto(f"{lab.url}/")
    expect(page).to_have_url(f"{lab.url}/#/sessions")
    expect(page.locator(_testid("nav-sessions"))).to_have_class("active")
    expect(page.locator(_testid("sessions-table"))).to_contain_text("no session open")
    shot = lab.shot(page, "sessions")
    page.locator(_testid("session-form-seed")).fill("0")
    page.locator(_testid("session-form-submit")).click()
    expect(page).to_have_url(f"{lab.url}/#/sessions/1")
    status = page.locator(_testid("session-status"))
    expect(status).to_have_attribute("data-status", "idle", timeout=SETTLE_MS)
    expect(page.locator(_testid("session-facts"))).to_contain_text("18 layers, 54 blocks")
    return shot


def _check_viewer_frames(lab: Lab, page: Page) -> None:
    """The session page embeds viser and rerun at the URLs the lab gives (or says they are off)."""
    if not lab.viewers:
        expect(page.locator(_testid("viser-frame-off"))).to_contain_text("viewer off")
        expect(page.locator(_testid("rerun-frame-off"))).to_contain_text("viewer off")
        return
    info = page.request.get(f"{lab.url}/api/v1/lab").json()
    assert info["viser_url"].startswith("/viewers/") and info["rerun_url"].startswith("/viewers/")  # through the lab
    for name in ("viser-frame", "rerun-frame"):  # hidden until asked for
        expect(page.locator(_testid(f"{name}-hidden"))).to_be_visible()
        expect(page.locator(_testid(name))).to_have_count(0)
        page.locator(_testid(f"{name}-show")).click()
    # viser's camera frames this session's tower (the first one: the first slot)
    session = page.request.get(f"{lab.url}/api/v1/sessions/1").json()
    framed = session["viser_url"]
    assert framed.startswith(info["viser_url"]) and "initialCameraLookAt=0.000,0.000,0.130" in framed
    expect(page.locator(_testid("viser-frame"))).to_have_attribute("src", session["viser_url"])
    assert page.locator(_testid("rerun-frame")).get_attribute("src") == info["rerun_url"]


def _check_viser_loaded(lab: Lab, page: Page) -> None:
    """viser's page loaded inside its frame, connected, and draws into a canvas."""
    if lab.viewers:
        viser = page.frame_locator(_testid("viser-frame"))
        expect(viser.locator("canvas").first).to_be_attached(timeout=JOB_MS)
        expect(viser.get_by_text("Connected")).to_be_visible(timeout=JOB_MS)


def _check_refusals(lab: Lab, page: Page) -> None:
    """A request outside the API's limits is never sent; one the API refuses shows its message."""
    page.locator(_testid("explore-form-towers")).fill("0")
    page.locator(_testid("explore-form-submit")).click()
    expect(page.locator(_testid("explore-form-error"))).to_contain_text("Towers must be at least 1")
    assert page.request.get(f"{lab.url}/api/v1/jobs").json() == []
    page.locator(_testid("games-form-model")).fill("999")
    page.locator(_testid("games-form-submit")).click()
    expect(page.locator(_testid("games-form-error"))).to_contain_text("no run with id 999")


def _explore(lab: Lab, page: Page) -> tuple[int, Path]:
    """One tower, three pushes: progress, the push trace, the job ends and links its run."""
    page.locator(_testid("explore-form-towers")).fill("1")
    page.locator(_testid("explore-form-max_pushes")).fill("3")
    page.locator(_testid("explore-form-submit")).click()
    expect(page.locator(_testid("job-title"))).to_contain_text("exploration · job 1")
    expect(page.locator(_testid("job-cancel"))).to_be_enabled()
    page.wait_for_function(
        "() => Number(document.querySelector('[data-testid=\"trace\"]').dataset.samples) > 5", timeout=JOB_MS
    )
    expect(page.locator(_testid("pushed-block"))).to_contain_text("pushing block layer")
    expect(page.locator(_testid("job-status"))).to_have_attribute("data-status", "finished", timeout=JOB_MS)
    expect(page.locator(_testid("job-progress"))).to_have_attribute("data-done", "1")
    expect(page.locator(_testid("job-progress"))).to_have_attribute("data-total", "1")
    expect(page.locator(_testid("job-cancel"))).to_be_disabled()
    trace = page.locator(_testid("trace-force"))
    expect(trace).to_have_attribute("data-series", "2")
    expect(trace.locator("canvas")).to_have_count(1)  # drawn by uPlot
    expect(trace.locator(".u-legend .u-series")).to_have_count(3)  # the x value and f_x, f_y on hover
    run_id = int((page.locator(_testid("job-run-link")).text_content() or "").split()[-1])
    return run_id, lab.shot(page, "session-exploration")


def _check_beliefs(lab: Lab, page: Page) -> Path:
    """The bars are labelled by concept (the API's order) and updated from the job's stream:
    explorations stream beliefs from the shipped model; if this one did not, a game does."""
    concepts = page.request.get(f"{lab.url}/api/v1/lab").json()["concepts"]
    bars = page.locator(_testid("belief-bar"))
    assert bars.evaluate_all("rows => rows.map(r => r.dataset.concept)") == concepts
    if _number(page, "belief-bars", "data-updates") == 0:
        page.locator(_testid("games-form-model")).fill("shipped")
        page.locator(_testid("games-form-max_pushes")).fill("2")
        page.locator(_testid("games-form-expected_max")).uncheck()
        page.locator(_testid("games-form-submit")).click()
        expect(page.locator(_testid("job-title"))).to_contain_text("games · job 2")
    page.wait_for_function(
        "() => Number(document.querySelector('[data-testid=\"belief-bars\"]').dataset.updates) > 1", timeout=JOB_MS
    )
    expect(page.locator(_testid("job-status"))).to_have_attribute("data-status", "finished", timeout=JOB_MS)
    shown = bars.evaluate_all("rows => rows.map(r => [r.textContent, Number(r.dataset.p)])")
    assert [text.startswith(name) for (text, _), name in zip(shown, concepts, strict=True)] == [True] * len(concepts)
    assert sum(p for _, p in shown) == pytest.approx(1.0, abs=1e-6)
    assert max(p for _, p in shown) > 1 / len(concepts), "the bars still show the uniform prior"
    return lab.shot(page, "session")


def _hide_viewers(lab: Lab, page: Page) -> None:
    """Hiding a viewer removes its frame (headless Chromium renders both in software: the rest
    of the test runs faster without them)."""
    if not lab.viewers:
        return
    for name in ("viser-frame", "rerun-frame"):
        page.locator(_testid(f"{name}-toggle")).click()
        expect(page.locator(_testid(name))).to_have_count(0)
        expect(page.locator(_testid(f"{name}-hidden"))).to_be_visible()


def _cancel(page: Page) -> None:
    """A second job on the busy session is refused with the API's message; cancel stops the
    running one (its run closes as cancelled) and the session is idle again."""
    page.locator(_testid("explore-form-max_pushes")).fill("20")
    page.locator(_testid("explore-form-submit")).click()
    expect(page.locator(_testid("job-status"))).to_have_attribute("data-status", "running", timeout=JOB_MS)
    page.locator(_testid("games-form-model")).fill("shipped")
    page.locator(_testid("games-form-submit")).click()
    expect(page.locator(_testid("games-form-error"))).to_contain_text("busy")
    page.locator(_testid("job-cancel")).click()
    expect(page.locator(_testid("job-status"))).to_have_attribute("data-status", "cancelled", timeout=JOB_MS)
    expect(page.locator(_testid("job-ended-note"))).to_have_text("cancelled")  # a cancel, not an error
    expect(page.locator(_testid("job-error-message"))).to_have_count(0)
    expect(page.locator(_testid("session-status"))).to_have_attribute("data-status", "idle", timeout=JOB_MS)


def _open_run(lab: Lab, page: Page, run_id: int) -> list[Path]:
    """The run is listed (newest first); its page shows its pushes, extractions, recording."""
    page.locator(_testid("nav-runs")).click()
    row = page.locator(_testid(f"run-row-{run_id}"))
    expect(row).to_contain_text("exploration")
    expect(row).to_contain_text("finished")
    runs_shot = lab.shot(page, "runs")
    page.locator(_testid(f"run-link-{run_id}")).click()
    expect(page).to_have_url(f"{lab.url}/#/runs/{run_id}")
    expect(page.locator(_testid("run-status"))).to_have_attribute("data-status", "finished")
    expect(page.locator(_testid("run-samples-summary"))).to_contain_text("3 pushes")
    expect(page.locator(_testid("run-pushes")).locator("tbody tr")).to_have_count(3)
    expect(page.locator(_testid("push-force-chart"))).to_be_visible()
    expect(page.locator(_testid("run-params"))).to_contain_text("max_pushes")
    expect(page.locator(_testid("run-extractions-table"))).to_be_visible()
    expect(page.locator(_testid("run-result"))).to_contain_text("pushes")
    if lab.viewers:  # the run's rerun recording: downloadable, and a link that replays it
        href = page.locator(_testid("run-rrd-link")).get_attribute("href")
        assert href
        rrd = page.request.get(href if href.startswith("http") else f"{lab.url}{href}")
        assert rrd.ok and len(rrd.body()) > 0
        replay = page.locator(_testid("run-replay-link"))
        expect(replay).to_have_attribute("href", re.compile(r"^/viewers/rerun/\?url="))  # through the lab
    return [runs_shot, lab.shot(page, "run")]


def _wait_run(lab: Lab, run_id: int) -> None:
    """Until the job of run ``run_id`` ends (the lab's own event, no polling)."""
    (job,) = [j for j in lab.app.state.jobs.list() if j.run_id == run_id]
    assert job.ended.wait(JOB_MS / 1000), f"the job of run {run_id} did not end"
    assert job.status == "finished", job.error


def _after_a_restart(lab: Lab, page: Page, played: int) -> Path:
    """A new lab over the same data, which never held the game's job, shows its result as the
    first one did: read from the trial database."""
    before = page.locator(_testid("run-result")).inner_text()
    assert "score" in before
    again = Settings(data_dir=lab.store_dir, port=_free_port(), viewers=False)
    server, thread, _ = _serve(again)
    try:
        page.goto(f"http://127.0.0.1:{again.port}/#/runs/{played}")
        expect(page.locator(_testid("run-job"))).to_contain_text(f"recorded with run {played}, finished")
        assert page.locator(_testid("run-result")).inner_text() == before, "the same result, from the database"
        expect(page.locator(_testid("beliefs-chart"))).to_have_attribute("data-series", "4")
        return lab.shot(page, "run-game-after-restart")
    finally:
        _stop(server, thread)
        page.goto(f"{lab.url}/#/runs/{played}")


def _explore_train_play(lab: Lab, page: Page, explored: int) -> list[Path]:
    """From the exploration's run page, its next-step buttons lead on: train on it, then play
    with the model; each run links to the one it came from and back."""
    page.locator(_testid("next-train")).click()
    expect(page).to_have_url(f"{lab.url}/#/jobs?train={explored}")
    expect(page.locator(_testid("training-form-exploration_runs"))).to_have_value(str(explored))
    page.locator(_testid("training-form-iterations")).fill("300")
    page.locator(_testid("training-form-submit")).click()
    page.locator(f"{_testid('training-started')} a").click()
    trained = int(page.url.rsplit("/", 1)[-1])
    _wait_run(lab, trained)
    page.reload()
    expect(page.locator(_testid("run-status"))).to_have_attribute("data-status", "finished")
    expect(page.locator(_testid(f"next-from-{explored}"))).to_be_visible()
    clusters = page.locator(f"{_testid('plot-figure/fig3')} img")  # the training's concepts (Fig. 3)
    expect(clusters).to_be_visible()
    assert page.evaluate("(img) => img.complete && img.naturalWidth > 0", clusters.element_handle())
    shots = [lab.shot(page, "run-training-next")]
    page.locator(_testid("next-play")).click()
    expect(page).to_have_url(re.compile(rf"#/sessions/\d+\?model={trained}$"))
    expect(page.locator(_testid("games-form-model"))).to_have_value(str(trained))
    page.locator(_testid("games-form-max_pushes")).fill("2")
    page.locator(_testid("games-form-expected_max")).uncheck()
    page.locator(_testid("games-form-submit")).click()
    expect(page.locator(_testid("job-status"))).to_have_attribute("data-status", "finished", timeout=JOB_MS)
    page.locator(_testid("job-run-link")).click()
    expect(page.locator(_testid(f"next-from-{trained}"))).to_be_visible()  # the game links to its model
    expect(page.locator(_testid("beliefs-chart"))).to_have_attribute("data-series", "4")
    played = int(page.url.rsplit("/", 1)[-1])
    shots.append(lab.shot(page, "run-game"))
    shots.append(_after_a_restart(lab, page, played))
    page.locator(_testid(f"next-from-{trained}")).click()
    expect(page.locator(_testid(f"next-user-{played}"))).to_be_visible()  # and the model to its games
    page.goto(f"{lab.url}/#/runs/{explored}")
    expect(page.locator(_testid(f"next-user-{trained}"))).to_be_visible()
    # deleting the training asks first: games used its model
    page.goto(f"{lab.url}/#/runs/{trained}")
    page.locator(_testid("run-delete")).click()
    page.locator(_testid("run-delete")).click()
    expect(page.locator(_testid("run-delete-error"))).to_contain_text(f"used by runs {played}")
    expect(page.locator(_testid("run-delete-force"))).to_be_visible()
    return shots


def test_a_session_explores_live_and_its_run_opens(lab: Lab, page: Page) -> None:
    shots = [_create_session(lab, page)]
    _check_viewer_frames(lab, page)
    _check_refusals(lab, page)
    run_id, explored = _explore(lab, page)  # viser loads meanwhile
    _check_viser_loaded(lab, page)
    shots += [explored, _check_beliefs(lab, page)]
    _hide_viewers(lab, page)
    _cancel(page)
    shots += _open_run(lab, page, run_id)
    shots += _explore_train_play(lab, page, run_id)
    _shots_written(shots)


def _seed_training_runs(store: TrialStore, n: int, with_elbo: tuple[int, ...]) -> list[int]:
    """``n`` finished training runs (``samples`` 100, 101, ...); those at ``with_elbo`` log 50
    ELBO points."""
    ids = []
    for k in range(n):
        params = {"samples": 100 + k, "config": {"group": k % 3}, "batch": 1}  # batch: these runs only
        run = store.open_run(db.RunKind.TRAINING, params, seed=k)
        if k in with_elbo:
            for step in range(50):
                store.log_metric(run, "elbo", -1000.0 / (1 + step * (k - 2)), step, db.StepKind.ITERATION)
        store.record_result(run, {"elbo_final": -1000.0 + (k * 37) % 101})  # what the run found
        store.close_run(run, db.RunStatus.FINISHED)
        ids.append(run)
    return ids


def _sort_group_and_keep_the_filter(lab: Lab, page: Page, ids: list[int]) -> list[Path]:
    """A metric column sorts (twice: the other way); the parameter text survives the other
    controls and lives in the URL; runs grouped by a parameter show a metric's mean per group."""
    best = max(range(len(ids)), key=lambda k: ((k * 37) % 101, ids[k]))
    page.goto(f"{lab.url}/#/runs?kind=training&param=batch%3D1&cols=elbo_final,wall_s")
    page.locator(_testid("runs-sort-elbo_final")).click()
    expect(page).to_have_url(re.compile(r"sort=summary\.elbo_final"))
    first = page.locator(f"{_testid('runs-table')} tbody tr").first
    expect(first).to_have_attribute("data-testid", f"run-row-{ids[best]}")
    expect(page.locator(_testid("runs-sort-elbo_final"))).to_contain_text("\u25bc")
    shots = [lab.shot(page, "runs-sorted")]
    page.locator(_testid("runs-sort-elbo_final")).click()  # again: ascending
    expect(page.locator(_testid("runs-sort-elbo_final"))).to_contain_text("\u25b2")
    page.locator(_testid("runs-filter-param")).fill("batch=1; config.group=1")
    page.locator(_testid("runs-filter-status")).select_option("finished")  # another control, not Apply
    expect(page).to_have_url(re.compile(r"param=config\.group%3D1"))
    expect(page.locator(_testid("runs-filter-param"))).to_have_value("batch=1; config.group=1")
    expect(page.locator(_testid("runs-range"))).to_have_attribute("data-total", "40")
    page.reload()  # the view is a link
    expect(page.locator(_testid("runs-filter-param"))).to_have_value("batch=1; config.group=1")
    expect(page.locator(_testid("runs-range"))).to_contain_text("of 40")
    page.goto(f"{lab.url}/#/runs?kind=training&param=batch%3D1&group=config.group&gmetric=elbo_final")
    groups = page.locator(f"{_testid('runs-groups-table')} tbody tr")
    expect(groups).to_have_count(3)
    expect(groups.first).to_contain_text("40")
    expect(page.locator(_testid("runs-groups-chart"))).to_have_attribute("data-groups", "3")
    shots.append(lab.shot(page, "runs-grouped"))
    return shots


def _page_and_filter(lab: Lab, page: Page, ids: list[int]) -> Path:
    """Pages 1, 2, 3 of 50 training runs each (oldest first): 50, 50, 20 runs, in order; then
    a status no run has, then a parameter value."""
    page.goto(f"{lab.url}/#/runs?kind=training&param=batch%3D1&order=oldest")
    table = page.locator(_testid("runs-table"))
    expect(table.locator("tbody tr")).to_have_count(50)
    expect(page.locator(_testid(f"run-row-{ids[0]}"))).to_be_visible()
    expect(page.locator(_testid("runs-prev"))).to_be_disabled()
    page.locator(_testid("runs-next")).click()
    expect(page.locator(_testid("runs-page"))).to_have_attribute("data-page", "2")
    expect(page.locator(_testid(f"run-row-{ids[50]}"))).to_be_visible()
    expect(page.locator(_testid(f"run-row-{ids[0]}"))).to_have_count(0)
    page.locator(_testid("runs-next")).click()
    expect(table.locator("tbody tr")).to_have_count(20)
    expect(page.locator(_testid("runs-next"))).to_be_disabled()
    expect(page.locator(_testid("runs-range"))).to_have_text("runs 101\u2013120 of 120")
    page.locator(_testid("runs-filter-status")).select_option("cancelled")
    expect(table).to_contain_text("no runs match")
    page.goto(f"{lab.url}/#/runs?kind=training&param=batch%3D1")
    page.locator(_testid("runs-filter-param")).fill("batch=1; samples=107")
    page.locator(_testid("runs-filters")).locator("button[type=submit]").click()
    expect(table.locator("tbody tr")).to_have_count(1)
    expect(page.locator(_testid(f"run-row-{ids[7]}"))).to_be_visible()
    return lab.shot(page, "runs-filtered")


def _compare(lab: Lab, page: Page, a: int, b: int) -> Path:
    """Tick two training runs, compare them: both ELBO curves on one chart."""
    page.goto(f"{lab.url}/#/runs?kind=training&param=batch%3D1&order=oldest")
    page.locator(_testid(f"run-select-{a}")).check()
    page.locator(_testid(f"run-select-{b}")).check()
    expect(page.locator(_testid("runs-compare"))).to_have_text("Compare selected (2)")
    page.locator(_testid("runs-compare")).click()
    expect(page).to_have_url(f"{lab.url}/#/compare?runs={a},{b}")
    chart = page.locator(_testid("compare-chart"))
    expect(chart).to_have_attribute("data-series", "2")
    expect(chart).to_have_attribute("data-points", "100")
    expect(page.locator(_testid("compare-table"))).to_contain_text(f"run #{b}")
    expect(page.locator(_testid("compare-params"))).to_contain_text("samples")
    # summary metrics against the baseline (the first run): the other run's difference
    expect(page.locator(_testid("compare-summary"))).to_contain_text(f"run #{a} (baseline)")
    expect(page.locator(_testid(f"delta-{b}-elbo_final"))).to_be_visible()
    return lab.shot(page, "compare")


def _seed_evaluation_run(store: TrialStore, files: Path) -> int:
    """A finished evaluation run: two methods' learning curves at 3 budgets and the expected max,
    with two figures (PNG) and a CSV among its files."""
    run = store.open_run(db.RunKind.EVALUATION, {"preset": "ci"}, seed=0)
    for method, scores in (("hma", (2.0, 5.0, 9.0)), ("mixture", (1.0, 3.0, 4.0))):
        for budget, score in zip((10, 30, 100), scores, strict=True):
            store.log_metric(run, f"score/{method}", score, budget, db.StepKind.ITERATION)
    store.log_metric(run, "expected_max", 12.0, 0, db.StepKind.ITERATION)
    for name in ("fig3_concepts.png", "fig6_controlled_push.png"):
        image = np.full((40, 60, 3), 200, np.uint8)
        assert cv2.imwrite(str(files / name), image)
        store.add_model_artifact(run, f"evaluation/{name[:4]}", files / name, {"cells": 6})
    (files / "curve.csv").write_text("method,budget,attempt,score\nhma,10,0,2.0\n")
    store.add_model_artifact(run, "evaluation/csv", files / "curve.csv", {"cells": 6})
    store.record_result(run, {"cells": 6, "samples_to_90": {"hma": 100, "mixture": None}})
    store.close_run(run, db.RunStatus.FINISHED)
    return run


def _check_job_forms(lab: Lab, page: Page) -> Path:
    """The jobs page: the training form checks the API's limits; the evaluation form too, or
    says it is not there yet when the API has no evaluation job."""
    page.locator(_testid("nav-jobs")).click()
    page.locator(_testid("training-form-iterations")).fill("5")
    page.locator(_testid("training-form-submit")).click()
    expect(page.locator(_testid("training-form-error"))).to_contain_text("ADVI iterations must be at least 100")
    if "/api/v1/jobs/evaluations" in page.request.get(f"{lab.url}/openapi.json").json()["paths"]:
        page.locator(_testid("evaluation-form-attempts")).fill("0")
        page.locator(_testid("evaluation-form-submit")).click()
        expect(page.locator(_testid("evaluation-form-error"))).to_contain_text("must be at least 1")
    else:
        expect(page.locator(_testid("evaluation-form-disabled"))).to_contain_text("learning-curve issue")
        expect(page.locator(_testid("evaluation-form-submit"))).to_be_disabled()
    assert [j["kind"] for j in page.request.get(f"{lab.url}/api/v1/jobs").json()].count("evaluation") == 0
    return lab.shot(page, "jobs")


def test_runs_page_through_many_runs_and_compare_two(lab: Lab, page: Page, tmp_path: Path) -> None:
    ids = _seed_training_runs(lab.store, 120, with_elbo=(3, 4))
    shots = [_page_and_filter(lab, page, ids), *_sort_group_and_keep_the_filter(lab, page, ids)]
    shots.append(_compare(lab, page, ids[3], ids[4]))

    # a training run's page plots its ELBO; the jobs page checks the training form's limits
    page.goto(f"{lab.url}/#/runs/{ids[4]}")
    expect(page.locator(_testid("metric-chart"))).to_have_attribute("data-points", "50")
    shots.append(lab.shot(page, "run-training"))
    page.goto(f"{lab.url}/#/runs/{_seed_evaluation_run(lab.store, tmp_path)}")
    expect(page.locator(_testid("learning-curve"))).to_have_attribute("data-series", "3")
    expect(page.locator(_testid("learning-curve"))).to_have_attribute("data-points", "8")
    # what it found is the run's own, from the database: no job of this lab ran it
    expect(page.locator(_testid("run-result"))).to_contain_text("samples_to_90")
    expect(page.locator(_testid("run-job"))).to_contain_text("recorded with run")
    # its figures are shown (the PNGs, fetched and decoded), its CSV only listed
    images = page.locator(f"{_testid('run-plots')} img")
    expect(images).to_have_count(2)
    expect(page.locator(_testid("run-artifacts-table"))).to_contain_text("evaluation/csv")
    for k in range(2):
        images.nth(k).scroll_into_view_if_needed()
        page.wait_for_function("img => img.complete && img.naturalWidth === 60", arg=images.nth(k).element_handle())
    shots.append(lab.shot(page, "run-evaluation"))
    shots.append(_check_job_forms(lab, page))
    _shots_written(shots)


def _seed_belief_game(store: TrialStore) -> tuple[int, list[int], np.ndarray]:
    """A finished game run of two towers that chose their blocks by the tower belief: three
    beliefs each (before the first push, after each of two pushes of the middle blocks of layers
    2 and 5), NaN above the 15 playable layers; the towers' ids and the last belief."""
    rng = np.random.default_rng(0)
    run = store.open_run(db.RunKind.GAME, {"choice": "belief", "choice_config": {"info_weight": 0.0}}, seed=1000)
    towers, loose = [], np.full(54, np.nan)
    for seed in (1000, 1001):
        tower = store.add_tower(run, TowerSpec.sample(seed))
        towers.append(tower)
        for k, layer in enumerate((None, 2, 5)):
            if layer is not None:
                store.append_push(run, tower, k - 1, synthetic_push(rng, 3, layer=layer))
            loose = np.full(54, np.nan)
            loose[:45] = rng.uniform(size=45)
            store.add_tower_belief(run, tower, k, loose)
    store.close_run(run, db.RunStatus.FINISHED)
    return run, towers, loose


def test_a_belief_game_run_shows_its_tower_belief_grid(lab: Lab, page: Page) -> None:
    run, towers, last = _seed_belief_game(lab.store)
    page.goto(f"{lab.url}/#/runs/{run}")
    expect(page.locator(_testid("run-tower-beliefs-card"))).to_be_visible()
    expect(page.locator(_testid("tower-beliefs"))).to_have_attribute("data-towers", "2")
    second = towers[1]
    grid = page.locator(_testid(f"tower-belief-grid-{second}"))
    expect(grid).to_have_attribute("data-pushes", "2")  # the last belief first
    cells = grid.locator(_testid("tb-cell"))
    expect(cells).to_have_count(54)
    shown = cells.evaluate_all(
        "cs => cs.map(c => [3 * Number(c.dataset.layer) + Number(c.dataset.position), c.dataset.p])"
    )
    by_index = {i: p for i, p in shown}
    assert [by_index[i] == "" for i in range(54)] == [i >= 45 for i in range(54)], "no belief above the playable"
    np.testing.assert_allclose([float(by_index[i]) for i in range(45)], last[:45])
    layers = [i // 3 for i, _ in shown]
    assert layers == sorted(layers, reverse=True) and layers[0] == 17, "the top layer first, layer 0 at the bottom"
    assert [i % 3 for i, _ in shown[-3:]] == [0, 1, 2], "left, middle, right"
    outlined = grid.locator('[data-pushed="1"]')
    expect(outlined).to_have_count(1)
    expect(outlined).to_have_attribute("data-layer", "5")
    expect(outlined).to_have_attribute("data-position", "1")
    expect(outlined).to_have_attribute(
        "title", re.compile(r"^layer 5, middle: P\(loose\) [0-9.]+ \(pushed last: max_distance\)$")
    )
    colour = grid.locator('[data-layer="0"][data-position="0"]').evaluate("c => getComputedStyle(c).backgroundColor")
    assert colour.startswith("rgb(") and colour != "rgba(0, 0, 0, 0)", "each block is coloured by its P(loose)"
    lab.shot(page, "run-tower-belief")

    slider = page.locator(_testid(f"tower-belief-k-{second}"))
    slider.fill("0")  # before the first push: nothing pushed yet
    expect(grid).to_have_attribute("data-pushes", "0")
    expect(grid.locator('[data-pushed="1"]')).to_have_count(0)
    expect(page.locator(_testid(f"tower-belief-label-{second}"))).to_have_text("before the first push")
    page.locator(_testid(f"tower-belief-next-{second}")).click()
    expect(grid).to_have_attribute("data-pushes", "1")
    expect(page.locator(_testid(f"tower-belief-label-{second}"))).to_contain_text(
        "after 1 push · last: layer 2, middle"
    )
    expect(page.locator(_testid(f"tower-belief-grid-{towers[0]}"))).to_have_attribute("data-pushes", "2")  # its own

    # a game run that chose at random shows no tower belief
    plain = lab.store.open_run(db.RunKind.GAME, {"choice": "random"})
    lab.store.close_run(plain, db.RunStatus.FINISHED)
    page.goto(f"{lab.url}/#/runs/{plain}")
    expect(page.locator(_testid("run-beliefs"))).to_contain_text("no beliefs")
    expect(page.locator(_testid("run-tower-beliefs-card"))).to_be_hidden()


def test_the_games_form_offers_the_block_choice(lab: Lab, page: Page) -> None:
    session = page.request.post(f"{lab.url}/api/v1/sessions", data={"kind": "sim", "seed": 0}).json()
    try:
        page.goto(f"{lab.url}/#/sessions/{session['id']}")
        choice = page.locator(_testid("games-form-choice"))
        expect(choice.locator("option")).to_have_text(["random", "belief"])
        expect(choice).to_have_value("random")
    finally:
        page.request.delete(f"{lab.url}/api/v1/sessions/{session['id']}")
