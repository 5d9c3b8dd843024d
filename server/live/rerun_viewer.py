"""The rerun web viewer: the SDK's own, served by the ``rerun`` binary as a child process.

The rerun-sdk wheel embeds the web viewer (no internet) and ships the ``rerun`` binary of the
same version (:func:`rerun_binary`); ``rerun --web-viewer --bind <host>`` serves it on ``host``
and its page connects to the gRPC server it is given. Not ``rerun.serve_web_viewer``: in
rerun-sdk 0.41 it binds 0.0.0.0 (it takes no host) and cannot be stopped before the process
exits.

The child says it is serving with a line ``Hosting a web-viewer at http://<host>:<port>`` on its
log output; :class:`WebViewerProcess` reads that output line by line and is ready when the line
comes, with the port it serves on (the one asked for, or the one it picked for 0).
"""

from __future__ import annotations

import importlib.util
import logging
import os
import queue
import re
import subprocess
import sys
import threading
import time
import weakref
from pathlib import Path
from urllib.parse import urlencode

log = logging.getLogger(__name__)

STOP_TIMEOUT_S = 5.0
"""How long the child may take to exit after SIGTERM, and after SIGKILL, seconds."""
TAIL_LINES = 5
"""How many of the child's last lines an error quotes."""

_HOSTING = re.compile(r"Hosting a web-viewer at http://[^\s:]+:(\d+)")
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


class RerunLogError(RuntimeError):
    """The rerun server or web viewer could not start."""


class RerunPortInUseError(RerunLogError):
    """A port the rerun server or web viewer needs is taken."""

    def __init__(self, what: str, host: str, port: int) -> None:
        super().__init__(f"rerun {what} cannot listen on {host}:{port}: the port is already in use")
        self.what = what
        self.host = host
        self.port = port


def rerun_binary() -> Path:
    """The ``rerun`` binary of the installed rerun-sdk wheel (same version as the SDK)."""
    spec = importlib.util.find_spec("rerun_cli")
    if spec is None or spec.origin is None:
        raise RerunLogError("the rerun binary of rerun-sdk is missing: no rerun_cli package")
    name = "rerun.exe" if sys.platform.startswith("win") else "rerun"
    path = Path(spec.origin).parent / name
    if not path.is_file():
        raise RerunLogError(f"the rerun binary of rerun-sdk is missing at {path}")
    return path


def viewer_link(viewer_base: str, *urls: str) -> str:
    """A web viewer page opening ``urls`` (a ``rerun+http://.../proxy`` gRPC server, an http(s)
    URL of an .rrd file, ...): the viewer reads each from a ``url`` query parameter."""
    query = urlencode([("url", url) for url in urls])
    return f"{viewer_base.rstrip('/')}/?{query}" if query else f"{viewer_base.rstrip('/')}/"


def replay_url(viewer_base: str, rrd_http_url: str) -> str:
    """The web viewer page that opens a saved run: ``viewer_base`` is the web viewer's origin
    (e.g. ``http://127.0.0.1:9090``, ``RerunLog.viewer_base``), ``rrd_http_url`` where the
    .rrd is served. The browser fetches the file from the viewer's page, so a server on another
    origin must answer it with ``Access-Control-Allow-Origin`` (CORS)."""
    return viewer_link(viewer_base, rrd_http_url)


class WebViewerProcess:
    """The SDK's web viewer served by the ``rerun`` binary on ``host:port``, a child process whose
    page connects to the gRPC server ``connect_to``; ``port`` 0 lets it pick one (read back from
    :attr:`port`). ``config_dir`` is the child's own config folder (created), where usage
    analytics are switched off before it starts: a lab viewer sends nothing anywhere.

    The constructor returns once the child reports that it serves; it waits at most
    ``timeout_s`` seconds for each of its two steps (switching analytics off, then the
    "Hosting" line). Raises :class:`RerunPortInUseError` if the child exits
    saying its port is in use, :class:`RerunLogError` if it exits otherwise or does not report
    in time (the child is stopped first). :meth:`close` stops it; so does garbage collection.
    """

    def __init__(self, host: str, port: int, connect_to: str, timeout_s: float, config_dir: Path) -> None:
        env = {
            **os.environ,
            # The binary opens a browser on the viewer page; a browser command that does nothing
            # keeps it from doing so (webbrowser crate: $BROWSER).
            "BROWSER": "true",
            # its "Hosting" line is an info message of this module; everything else only above info
            "RUST_LOG": "warn,re_sdk::web_viewer=info",
            "XDG_CONFIG_HOME": str(config_dir),
        }
        config_dir.mkdir(parents=True, exist_ok=True)
        binary = str(rerun_binary())
        subprocess.run(
            [binary, "analytics", "disable"],
            env=env,
            stdin=subprocess.DEVNULL,
            capture_output=True,
            timeout=timeout_s,
            check=True,
        )
        self._proc = subprocess.Popen(
            [binary, "--web-viewer", "--bind", host, "--web-viewer-port", str(port), connect_to],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            env=env,
            text=True,
            errors="replace",
        )
        self._finalizer = weakref.finalize(self, _stop_process, self._proc)
        self._startup: queue.SimpleQueue[str | None] = queue.SimpleQueue()
        self._reader = threading.Thread(target=self._read, name="rerun-web-viewer-log", daemon=True)
        self._reader.start()
        try:
            self.port = self._wait_hosting(host, port, timeout_s)
        except BaseException:
            self.close()
            raise

    def _read(self) -> None:
        """The reader thread: the child's output, one line at a time, ANSI colours removed. Lines
        up to the "Hosting" line go to the starting thread (then None if the child exits first);
        later ones go to the debug log, so the pipe never fills and stalls the child."""
        stdout = self._proc.stdout
        assert stdout is not None
        hosting = False
        for raw in stdout:
            line = _ANSI.sub("", raw.rstrip())
            if hosting:
                if line:
                    log.debug("rerun web viewer: %s", line)
                continue
            self._startup.put(line)
            hosting = _HOSTING.search(line) is not None
        if not hosting:
            self._startup.put(None)

    def _wait_hosting(self, host: str, port: int, timeout_s: float) -> int:
        """The port in the child's "Hosting" line, its output read line by line for at most
        ``timeout_s`` seconds."""
        deadline = time.monotonic() + timeout_s
        lines: list[str] = []
        while True:
            try:
                line = self._startup.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                raise RerunLogError(
                    f"the rerun web viewer did not start within {timeout_s} s: {_tail(lines)}"
                ) from None
            if line is None:
                tail = _tail(lines)
                if "in use" in tail:
                    raise RerunPortInUseError("web viewer", host, port)
                raise RerunLogError(f"the rerun web viewer exited: {tail}")
            lines.append(line)
            found = _HOSTING.search(line)
            if found:
                return int(found.group(1))

    def close(self) -> None:
        """Stop the child (SIGTERM, then SIGKILL after :data:`STOP_TIMEOUT_S`); idempotent."""
        self._finalizer()


def _tail(lines: list[str]) -> str:
    """The last non-blank ones of ``lines`` (at most :data:`TAIL_LINES`), joined for an error."""
    return " | ".join(line for line in lines[-TAIL_LINES:] if line.strip())


def _stop_process(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=STOP_TIMEOUT_S)
    if proc.stdout is not None:
        proc.stdout.close()
