"""The lab's live rerun: one gRPC server in this process and the web viewer connected to it.

The gRPC server is rerun's own (``rerun.GrpcServerSink`` on a recording that carries no data,
:data:`~server.live.rerun_entities.SERVER_RECORDING_ID`): run recordings connect to it as
clients, and it relays them to every viewer that connects, buffering up to a memory limit for
viewers that connect late. The web viewer is the ``rerun`` binary's, a child process
(:mod:`server.live.rerun_viewer`) whose page connects to that server. Both bind ``host``
(loopback by default), so nothing is reachable from elsewhere unless asked for.
"""

from __future__ import annotations

import contextlib
import logging
from pathlib import Path

import rerun as rr

from server.live.ports import is_port_number, port_free, wait_listening, wait_released
from server.live.rerun_entities import APPLICATION_ID, SERVER_RECORDING_ID
from server.live.rerun_viewer import RerunLogError, RerunPortInUseError, WebViewerProcess, viewer_link

log = logging.getLogger(__name__)

SERVER_STOP_TIMEOUT_S = 5.0
"""How long closing waits for the gRPC server to send what it holds, and then to let go of its
port, seconds."""


class RerunServing:
    """The gRPC server on ``host:grpc_port`` and the web viewer on ``host:web_port`` (0: a port
    the viewer picks, read back from :attr:`web_port`), started in that order; ``memory_limit``
    how much the server buffers for late viewers (rerun's size syntax, e.g. ``"512MiB"``; the
    oldest data goes first); ``timeout_s`` how long each may take to start, seconds;
    ``config_dir`` the viewer child's own config folder.

    Raises ValueError for a ``grpc_port`` that is no port, :class:`RerunPortInUseError` if a
    port is taken, :class:`RerunLogError` if the server or the viewer does not start; what was
    started by then is stopped first.
    """

    grpc_url: str
    """The gRPC server, ``rerun+http://<host>:<grpc_port>/proxy``."""
    web_port: int
    """The port the web viewer serves on."""

    def __init__(
        self, host: str, *, grpc_port: int, web_port: int, memory_limit: str, timeout_s: float, config_dir: Path
    ) -> None:
        self.host = host
        self._server: rr.RecordingStream | None = None
        self._web: WebViewerProcess | None = None
        self._grpc_port = grpc_port
        try:
            self.grpc_url = self._start_server(memory_limit, timeout_s)
            self._web = self._start_web_viewer(web_port, timeout_s, config_dir)
        except BaseException:
            self.close()
            raise
        self.web_port = self._web.port

    def _start_server(self, memory_limit: str, timeout_s: float) -> str:
        host, port = self.host, self._grpc_port
        if not is_port_number(port):
            raise ValueError(f"grpc_port must be a port number (1..65535), got {port}")
        if not port_free(host, port):
            raise RerunPortInUseError("gRPC server", host, port)
        server = rr.RecordingStream(APPLICATION_ID, recording_id=SERVER_RECORDING_ID, send_properties=False)
        sink = rr.GrpcServerSink(host, port, server_memory_limit=memory_limit)
        server.set_sinks(sink)
        self._server = server
        # rerun does not say when the server listens: a connection tells
        if not wait_listening(host, port, timeout_s):
            raise RerunLogError(f"the rerun gRPC server did not listen on {host}:{port} within {timeout_s} s")
        return str(sink.uri)

    def _start_web_viewer(self, port: int, timeout_s: float, config_dir: Path) -> WebViewerProcess:
        if port and not port_free(self.host, port):
            raise RerunPortInUseError("web viewer", self.host, port)
        return WebViewerProcess(self.host, port, self.grpc_url, timeout_s, config_dir)

    @property
    def viewer_base(self) -> str:
        """The web viewer's origin, ``http://<host>:<web_port>`` (an IPv6 host in brackets)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.web_port}"

    @property
    def viewer_url(self) -> str:
        """The page a browser (iframe) opens to watch runs live: the web viewer connected to the
        gRPC server (``?url=rerun+http://.../proxy``)."""
        return viewer_link(self.viewer_base, self.grpc_url)

    def close(self) -> None:
        """Stop the web viewer, then the gRPC server, and wait until the server's port is free
        (a warning if it is not within :data:`SERVER_STOP_TIMEOUT_S`); idempotent."""
        if self._web is not None:
            self._web.close()
            self._web = None
        if self._server is not None:
            with contextlib.suppress(Exception):
                self._server.flush(timeout_sec=SERVER_STOP_TIMEOUT_S)
            self._server.disconnect()  # shuts the gRPC server down, on its own thread
            self._server = None
            if not wait_released(self.host, self._grpc_port, SERVER_STOP_TIMEOUT_S):
                log.warning("the rerun gRPC server still holds %s:%s", self.host, self._grpc_port)
