"""Rerun streams of runs: one recording per run, live to a locally served web viewer, saved as .rrd.

Each run of the trial database gets its own ``rerun.RecordingStream`` (ids, timelines and
entities: :mod:`server.live.rerun_entities`; layout: :mod:`server.live.rerun_blueprint`). The
stream sends to two sinks at once: a gRPC client connection to the lab's one rerun gRPC server
(live; the server relays to every connected viewer and buffers for viewers that connect late),
and the file ``<rrd_dir>/run-<run_id>.rrd`` (saved; finalised, footer included, when the run
ends).

Threads: every rerun call is made by one writer thread that :class:`RerunLog` owns. The
``LiveSink`` methods only put the event on a queue (microseconds) and never raise; samples are
written in batches (``send_columns``), camera images drawn and compressed there
(:mod:`server.live.rerun_overlay`). :meth:`RerunLog.flush` waits until all that was handed in is
written.

Serving (:mod:`server.live.rerun_serving`): the gRPC server is rerun's own
(``rerun.GrpcServerSink``), in process, bound to ``host`` (loopback by default). The web viewer
is the SDK's own, served by the ``rerun`` binary of the same wheel as a child process bound to
``host`` (:mod:`server.live.rerun_viewer`). :meth:`RerunLog.close` stops both.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import rerun as rr
from rerun.components import TensorDataBatch

from server.live.events import BlockBox, CameraEvent, SampleEvent, TowerFrame
from server.live.rerun_blueprint import run_blueprint
from server.live.rerun_entities import (
    APPLICATION_ID,
    BELIEF_BARS,
    CAMERA,
    DISPLACEMENT,
    FORCE_X,
    FORCE_Y,
    MM_PER_M,
    PERTURBATION,
    PUSH_TIMELINE,
    SAMPLE_TIMELINE,
    belief_entity,
    recording_id,
)
from server.live.rerun_overlay import overlay_jpeg
from server.live.rerun_serving import RerunServing

log = logging.getLogger(__name__)

_MAX_BATCH = 4096
"""The most items the writer takes off its queue before it writes them."""
_MAX_PENDING_IMAGES = 32
"""Camera images queued for the writer beyond which new ones are dropped (counted)."""
RUN_FLUSH_TIMEOUT_S = 10.0
"""How long closing a run's recording waits for its sinks to take what was logged, seconds."""


# --- what the sink methods hand to the writer thread ---


@dataclass(frozen=True)
class _Start:
    """A run started: open its recording."""

    run_id: int
    kind: str
    session_id: str | None


@dataclass(frozen=True)
class _End:
    """A run ended with ``status``: close its recording (its file gets its footer)."""

    run_id: int
    status: str


@dataclass(frozen=True)
class _Barrier:
    """A flush: ``done`` is set once everything queued before it is written."""

    done: threading.Event = field(default_factory=threading.Event)


@dataclass(frozen=True)
class _Stop:
    """Closing: write what is queued, close the runs still open, end the writer thread."""


_Item = _Start | SampleEvent | CameraEvent | _End | _Barrier | _Stop


@dataclass
class _Run:
    """An open run's recording: its stream, its file, the concepts whose series are named."""

    stream: rr.RecordingStream
    path: Path
    concepts: set[str] = field(default_factory=set)
    camera: bool = False
    """Whether the run's blueprint shows the camera yet."""


def _bar_chart_rows(values: np.ndarray) -> pa.Array | None:
    """``values`` (rows, bars) as one arrow column of rerun tensors, one 1-D tensor per row.

    rerun 0.41 converts one tensor per call in Python (~0.7 ms); this builds the column of a
    whole batch at once. None if rerun's tensor type is not the one this was written for (the
    caller then logs row by row).
    """
    data_type = TensorDataBatch._ARROW_DATATYPE
    try:
        n_rows, n_bars = values.shape
        shape_t, names_t, buffer_t = (data_type.field(i).type for i in range(3))
        row_starts = pa.array(np.arange(n_rows + 1, dtype=np.int32))
        shape = pa.ListArray.from_arrays(row_starts, pa.array(np.full(n_rows, n_bars, dtype=np.uint64))).cast(shape_t)
        names = pa.nulls(n_rows, type=names_t)
        variants = [buffer_t.field(i).name for i in range(buffer_t.num_fields)]
        f64 = variants.index("F64")
        children = [pa.nulls(0, type=buffer_t.field(i).type) for i in range(buffer_t.num_fields)]
        bar_starts = pa.array(np.arange(n_rows + 1, dtype=np.int32) * n_bars)
        flat = pa.array(np.ascontiguousarray(values, dtype=np.float64).ravel())
        children[f64] = pa.ListArray.from_arrays(bar_starts, flat).cast(buffer_t.field(f64).type)
        type_ids = pa.array(np.full(n_rows, buffer_t.type_codes[f64], dtype=np.int8))
        offsets = pa.array(np.arange(n_rows, dtype=np.int32))
        buffer = pa.Array.from_buffers(
            buffer_t, n_rows, [None, type_ids.buffers()[1], offsets.buffers()[1]], children=children
        )
        rows = pa.StructArray.from_arrays([shape, names, buffer], fields=[data_type.field(i) for i in range(3)])
    except (AttributeError, KeyError, ValueError, TypeError, pa.ArrowException):
        return None
    return rows if rows.type == data_type else None


class RerunLog:
    """The rerun ``LiveSink``: one recording per run, live and saved (see the module docstring).

    ``rrd_dir`` where the .rrd files of runs are written (created); ``host`` the address the
    gRPC server and the web viewer bind (loopback by default); ``grpc_port`` the gRPC server's
    port (an explicit one: rerun reports no port it picked); ``web_port`` the web viewer's port
    (0: a free one, read back from :attr:`web_port`);
    ``serve`` False: no server, no viewer, no ports, only the .rrd files;
    ``server_memory_limit`` how much the gRPC server buffers for viewers that connect late (the
    oldest data goes first); ``max_pending_samples`` samples queued for the writer beyond which
    new samples are dropped (counted in :attr:`dropped_samples`) rather than stall the physics;
    ``linger_s`` how long the writer gathers samples into one batch (the live plots lag by as
    much; rerun's cost is per call, so batches keep the writer's CPU low);
    ``start_timeout_s`` how long the server and viewer may take to start.

    Raises ``RerunPortInUseError`` if a port is taken, ``RerunLogError`` if the server or viewer
    does not start (both of :mod:`server.live.rerun_viewer`), ValueError for a ``grpc_port``
    that is no port.
    """

    def __init__(
        self,
        rrd_dir: Path,
        *,
        host: str = "127.0.0.1",
        grpc_port: int = 9876,
        web_port: int = 9090,
        serve: bool = True,
        server_memory_limit: str = "512MiB",
        max_pending_samples: int = 100_000,
        linger_s: float = 0.2,
        start_timeout_s: float = 10.0,
    ) -> None:
        self.rrd_dir = Path(rrd_dir)
        self.rrd_dir.mkdir(parents=True, exist_ok=True)
        self.host = host
        self.serve = serve
        self._max_pending = max_pending_samples
        self._linger_s = linger_s
        self._queue: queue.SimpleQueue[_Item] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._pending = 0
        self._dropped = 0
        self._pending_images = 0
        self._dropped_images = 0
        self._closed = False
        self._runs: dict[int, _Run] = {}
        self._serving = (
            RerunServing(
                host,
                grpc_port=grpc_port,
                web_port=web_port,
                memory_limit=server_memory_limit,
                timeout_s=start_timeout_s,
                config_dir=self.rrd_dir / ".rerun-config",
            )
            if serve
            else None
        )
        self._writer = threading.Thread(target=self._write_loop, name="rerun-log-writer", daemon=True)
        self._writer.start()

    @property
    def grpc_url(self) -> str | None:
        """The gRPC server, ``rerun+http://<host>:<port>/proxy`` (None when not serving)."""
        return self._serving.grpc_url if self._serving is not None else None

    @property
    def web_port(self) -> int | None:
        """The port the web viewer serves on (None when not serving)."""
        return self._serving.web_port if self._serving is not None else None

    @property
    def viewer_base(self) -> str | None:
        """The web viewer's origin, ``http://<host>:<web_port>`` (None when not serving)."""
        return self._serving.viewer_base if self._serving is not None else None

    @property
    def viewer_url(self) -> str | None:
        """The page a browser (iframe) opens to watch runs live: the web viewer connected to the
        gRPC server (``?url=rerun+http://.../proxy``). None when not serving."""
        return self._serving.viewer_url if self._serving is not None else None

    def rrd_path(self, run_id: int) -> Path:
        """Where run ``run_id``'s recording is saved (complete once the run ended and
        :meth:`flush` returned)."""
        return self.rrd_dir / f"run-{run_id}.rrd"

    @property
    def dropped_samples(self) -> int:
        """Samples dropped because the writer fell ``max_pending_samples`` behind."""
        return self._dropped

    @property
    def dropped_images(self) -> int:
        """Camera images dropped because the writer had fallen behind."""
        return self._dropped_images

    # --- LiveSink ---

    def session_opened(self, session_id: str, boxes: list[BlockBox], finger_radius: float) -> None:
        """Nothing: the tower is viser's (rerun shows a run's traces)."""

    def frame(self, session_id: str, frame: TowerFrame) -> None:
        """Nothing: the tower is viser's (rerun shows a run's traces)."""

    def session_closed(self, session_id: str) -> None:
        """Nothing: the tower is viser's (rerun shows a run's traces)."""

    def run_started(self, run_id: int, kind: str, session_id: str | None) -> None:
        """Open run ``run_id``'s recording (live and to its .rrd file)."""
        self._put(_Start(run_id, kind, session_id))

    def sample(self, event: SampleEvent) -> None:
        """Log one push sample of a running run."""
        with self._lock:
            if self._closed:
                return
            if self._pending >= self._max_pending:
                self._dropped += 1
                return
            self._pending += 1
        self._queue.put(event)

    def camera(self, event: CameraEvent) -> None:
        """Log a robot session's camera image with its segmentation (``camera/overlay``); the
        overlay is drawn and compressed on the writer thread."""
        with self._lock:
            if self._closed:
                return
            if self._pending_images >= _MAX_PENDING_IMAGES:
                self._dropped_images += 1
                return
            self._pending_images += 1
        self._queue.put(event)

    def run_ended(self, run_id: int, status: str) -> None:
        """Close run ``run_id``'s recording: flush it and finalise its .rrd file."""
        self._put(_End(run_id, status))

    def _put(self, item: _Item) -> None:
        with self._lock:
            if self._closed:
                return
        self._queue.put(item)

    # --- flushing, closing ---

    def flush(self, timeout_s: float = 10.0) -> bool:
        """Wait until everything handed in so far is written (runs that ended: their files
        complete). False if that took longer than ``timeout_s`` or the log is closed."""
        with self._lock:
            if self._closed:
                return False
        barrier = _Barrier()
        self._queue.put(barrier)
        return barrier.done.wait(timeout_s)

    def close(self, timeout_s: float = 10.0) -> None:
        """Write what is queued, close the recordings of runs still open (their files are
        finalised), stop the web viewer and the gRPC server. Later sink calls are ignored."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._queue.put(_Stop())
        self._writer.join(timeout_s)
        if self._writer.is_alive():
            log.error("rerun writer did not finish within %s s", timeout_s)
        if self._serving is not None:
            self._serving.close()

    def __enter__(self) -> RerunLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- the writer thread ---

    def _write_loop(self) -> None:
        """Take what comes for up to ``linger_s`` after the first item (a flush or close ends
        the wait), then write it: rerun's per-call cost is paid per batch, not per sample."""
        stop = False
        while not stop:
            items = [self._queue.get()]
            deadline = time.monotonic() + self._linger_s
            while len(items) < _MAX_BATCH and not isinstance(items[-1], _Barrier | _Stop):
                try:
                    items.append(self._queue.get(timeout=max(0.0, deadline - time.monotonic())))
                except queue.Empty:
                    break
            stop = self._write_items(items)

    def _write_items(self, items: list[_Item]) -> bool:
        """Write one drained batch in order; samples go in per-run batches. True on _Stop."""
        pending: dict[int, list[SampleEvent]] = {}
        n_samples = n_images = 0
        stop = False
        for item in items:
            if isinstance(item, SampleEvent):
                pending.setdefault(item.run_id, []).append(item)
                n_samples += 1
                continue
            if isinstance(item, CameraEvent):
                n_images += 1
                self._guard(self._write_camera, item)
                continue
            if isinstance(item, _Start):
                self._guard(self._write_samples, item.run_id, pending.pop(item.run_id, []))
                self._guard(self._open_run, item)
            elif isinstance(item, _End):
                self._guard(self._write_samples, item.run_id, pending.pop(item.run_id, []))
                self._guard(self._close_run, item.run_id, item.status)
            elif isinstance(item, _Stop):
                stop = True
            else:
                for run_id in list(pending):
                    self._guard(self._write_samples, run_id, pending.pop(run_id))
                item.done.set()
        for run_id in list(pending):
            self._guard(self._write_samples, run_id, pending.pop(run_id))
        if stop:
            for run_id in list(self._runs):
                self._guard(self._close_run, run_id, "interrupted")
        with self._lock:
            self._pending -= n_samples
            self._pending_images -= n_images
        return stop

    def _guard(self, fn: Callable[..., None], *args: object) -> None:
        """Call ``fn``: a failure is logged, never raised into the writer loop."""
        try:
            fn(*args)
        except Exception:
            log.exception("rerun log: %s failed", fn.__name__)

    def _open_run(self, start: _Start) -> None:
        if start.run_id in self._runs:
            self._close_run(start.run_id, "restarted")
        path = self.rrd_path(start.run_id)
        stream = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id(start.run_id))
        sinks: list[rr.GrpcSink | rr.FileSink] = [rr.FileSink(path)]
        if self.grpc_url is not None:
            sinks.append(rr.GrpcSink(self.grpc_url))
        stream.set_sinks(*sinks, default_blueprint=run_blueprint())
        stream.send_recording_name(f"run {start.run_id} ({start.kind})")
        stream.send_property(
            "run", rr.AnyValues(run_id=start.run_id, kind=start.kind, session_id=start.session_id or "")
        )
        for entity, name in ((FORCE_X, "fx (N)"), (FORCE_Y, "fy (N)")):
            stream.log(entity, rr.SeriesLines(names=name), static=True)
        stream.log(DISPLACEMENT, rr.SeriesLines(names="block displacement (mm)"), static=True)
        stream.log(PERTURBATION, rr.SeriesLines(names="tower perturbation (mm)"), static=True)
        self._runs[start.run_id] = _Run(stream=stream, path=path)

    def _close_run(self, run_id: int, status: str) -> None:
        run = self._runs.pop(run_id, None)
        if run is None:
            return
        try:
            run.stream.send_property("outcome", rr.AnyValues(status=status))
            run.stream.flush(timeout_sec=RUN_FLUSH_TIMEOUT_S)
        finally:
            run.stream.disconnect()  # closes the gRPC connection; the file gets its footer

    def _write_camera(self, event: CameraEvent) -> None:
        run = self._runs.get(event.run_id)
        if run is None:  # an image of a run nobody opened (or one already closed): nothing to add it to
            log.debug("rerun log: camera image of run %s, which is not open", event.run_id)
            return
        stream = run.stream
        if not run.camera:
            stream.send_blueprint(run_blueprint(camera=True))
            run.camera = True
        jpeg = overlay_jpeg(event.patch, event.labels, event.tracked)
        stream.set_time(SAMPLE_TIMELINE, sequence=event.global_sample)
        stream.set_time(PUSH_TIMELINE, sequence=event.push)
        stream.log(CAMERA, rr.EncodedImage(contents=jpeg, media_type="image/jpeg"))

    def _write_samples(self, run_id: int, events: list[SampleEvent]) -> None:
        if not events:
            return
        run = self._runs.get(run_id)
        if run is None:  # samples of a run nobody opened: open it rather than lose them
            log.warning("rerun log: samples of run %s before run_started", run_id)
            self._open_run(_Start(run_id, "unknown", None))
            run = self._runs[run_id]
        stream = run.stream
        samples = np.fromiter((e.global_sample for e in events), dtype=np.int64, count=len(events))
        pushes = np.fromiter((e.push for e in events), dtype=np.int64, count=len(events))
        forces = np.array([e.force for e in events], dtype=np.float64).reshape(len(events), 2)
        times = [rr.TimeColumn(SAMPLE_TIMELINE, sequence=samples), rr.TimeColumn(PUSH_TIMELINE, sequence=pushes)]
        columns = {
            FORCE_X: forces[:, 0],
            FORCE_Y: forces[:, 1],
            DISPLACEMENT: np.array([e.displacement for e in events]) * MM_PER_M,
            PERTURBATION: np.array([e.perturbation for e in events]) * MM_PER_M,
        }
        for entity, values in columns.items():
            stream.send_columns(entity, indexes=times, columns=rr.Scalars.columns(scalars=values))
        with_belief = [(i, e) for i, e in enumerate(events) if e.belief is not None]
        if not with_belief:
            return
        groups: dict[tuple[str, ...], list[int]] = {}
        for i, e in with_belief:
            groups.setdefault(e.concepts, []).append(i)
        for concepts, rows in groups.items():
            self._write_beliefs(run, concepts, [events[i] for i in rows], samples[rows], pushes[rows])

    def _write_beliefs(
        self,
        run: _Run,
        concepts: tuple[str, ...],
        events: list[SampleEvent],
        samples: np.ndarray,
        pushes: np.ndarray,
    ) -> None:
        stream = run.stream
        beliefs = np.array([e.belief for e in events], dtype=np.float64).reshape(len(events), -1)
        times = [rr.TimeColumn(SAMPLE_TIMELINE, sequence=samples), rr.TimeColumn(PUSH_TIMELINE, sequence=pushes)]
        for k, concept in enumerate(concepts[: beliefs.shape[1]]):
            entity = belief_entity(concept)
            if concept not in run.concepts:
                stream.log(entity, rr.SeriesLines(names=concept), static=True)
                run.concepts.add(concept)
            stream.send_columns(entity, indexes=times, columns=rr.Scalars.columns(scalars=beliefs[:, k]))
        rows = _bar_chart_rows(beliefs)
        if rows is not None:
            stream.send_columns(BELIEF_BARS, indexes=times, columns=rr.BarChart.columns(values=rows))
            return
        for row in range(len(events)):  # one row per call: rerun's own tensor converter takes one
            stream.send_columns(
                BELIEF_BARS,
                indexes=[
                    rr.TimeColumn(SAMPLE_TIMELINE, sequence=samples[row : row + 1]),
                    rr.TimeColumn(PUSH_TIMELINE, sequence=pushes[row : row + 1]),
                ],
                columns=rr.BarChart.columns(values=beliefs[row]),
            )
