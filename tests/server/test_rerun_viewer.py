"""The web viewer child: ready on its "Hosting" line, with the port that line names; an exit or
silence before it is an error that quotes the child's last lines, and the child is stopped.

A shell script stands in for the ``rerun`` binary (its analytics step exits 0), so these tests
start no viewer; the real one is started by ``test_rerun_log``'s served-viewer test."""

from __future__ import annotations

import os
import time
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import pytest

from server.live import rerun_viewer
from server.live.rerun_viewer import (
    RerunLogError,
    RerunPortInUseError,
    WebViewerProcess,
    replay_url,
    rerun_binary,
    viewer_link,
)

GRPC = "rerun+http://127.0.0.1:9876/proxy"


def fake_rerun(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, body: str) -> Path:
    """A ``rerun`` stand-in running ``body`` (sh) for everything but ``analytics disable``; its
    process id and arguments are written to ``pid`` and ``args`` in ``tmp_path``."""
    script = tmp_path / "rerun"
    script.write_text(
        f'#!/bin/sh\n[ "$1" = analytics ] && exit 0\necho $$ > {tmp_path}/pid\necho "$@" > {tmp_path}/args\n{body}\n'
    )
    script.chmod(0o755)
    monkeypatch.setattr(rerun_viewer, "rerun_binary", lambda: script)
    return script


def start(tmp_path: Path, port: int = 0, timeout_s: float = 10.0) -> WebViewerProcess:
    return WebViewerProcess("127.0.0.1", port, GRPC, timeout_s, tmp_path / "config")


def test_the_viewer_is_ready_on_its_hosting_line_with_the_port_it_names(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fake_rerun(
        tmp_path,
        monkeypatch,
        "echo 'starting up'\n"
        "printf '\\033[32mINFO\\033[0m Hosting a web-viewer at http://127.0.0.1:43210?url=x\\n'\n"
        "echo 'serving'\n"
        "exec sleep 60",
    )
    viewer = start(tmp_path)
    try:
        assert viewer.port == 43210
        assert (tmp_path / "args").read_text().split() == [
            "--web-viewer",
            "--bind",
            "127.0.0.1",
            "--web-viewer-port",
            "0",
            GRPC,
        ]
        assert (tmp_path / "config").is_dir()
        proc = viewer._proc
        assert proc.poll() is None
    finally:
        viewer.close()
    assert proc.poll() is not None
    viewer.close()  # closing again does nothing


def test_a_viewer_that_exits_saying_its_port_is_taken_raises_port_in_use(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fake_rerun(tmp_path, monkeypatch, "echo 'Error: Address already in use (os error 98)'\nexit 1")
    with pytest.raises(RerunPortInUseError) as raised:
        start(tmp_path, port=9090)
    assert (raised.value.what, raised.value.port) == ("web viewer", 9090)


def test_a_viewer_that_exits_before_hosting_raises_with_its_last_lines(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fake_rerun(tmp_path, monkeypatch, "for i in 1 2 3 4 5 6 7; do echo line $i; done\nexit 2")
    with pytest.raises(RerunLogError, match=r"exited: line 3 \| line 4 \| line 5 \| line 6 \| line 7$"):
        start(tmp_path)


def test_a_silent_viewer_is_stopped_at_the_timeout(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fake_rerun(tmp_path, monkeypatch, "echo 'still loading'\nexec sleep 60")
    started = time.monotonic()
    with pytest.raises(RerunLogError, match=r"did not start within 0.5 s: still loading") as raised:
        start(tmp_path, timeout_s=0.5)
    assert time.monotonic() - started < 5.0
    assert not isinstance(raised.value, RerunPortInUseError)
    with pytest.raises(ProcessLookupError):  # the child was stopped (and reaped)
        os.kill(int((tmp_path / "pid").read_text()), 0)


def test_the_rerun_binary_is_the_wheels() -> None:
    binary = rerun_binary()
    assert binary.is_file()
    assert "rerun_cli" in binary.parts


def test_replay_url_opens_the_rrd_url_in_the_viewer() -> None:
    rrd = "http://127.0.0.1:8000/api/runs/3/rerun.rrd"
    url = replay_url("http://127.0.0.1:9090/", rrd)
    parts = urlsplit(url)
    assert (parts.scheme, parts.netloc, parts.path) == ("http", "127.0.0.1:9090", "/")
    assert parse_qs(parts.query) == {"url": [rrd]}


def test_a_viewer_link_lists_each_url_and_none_gives_the_bare_page() -> None:
    url = viewer_link("http://h:1", GRPC, "http://h:2/a.rrd")
    assert parse_qs(urlsplit(url).query) == {"url": [GRPC, "http://h:2/a.rrd"]}
    assert viewer_link("http://h:1/") == "http://h:1/"
