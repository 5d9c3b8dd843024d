"""The 3D tower of every live session, served by one viser server (a :class:`LiveSink`).

Each session's tower is a scene node ``/sessions/<id>`` placed along world x (one slot of
``ViserViewConfig.spacing`` metres per session, in order of opening) holding its blocks as one
batched mesh of unit cubes scaled to each block's size (one message per frame for the whole
tower, where one box node per block costs ~100 messages), the finger as a sphere, an outline
around the pushed block and a label with the session id. Frames are kept latest-only per
session and pushed by one publisher thread at most ``max_rate`` times a second per session, so
the physics threads only copy a reference and return. While a game chooses its blocks by a
belief over the tower, each block is coloured by its P(loose) (:meth:`ViserView.tower_belief`:
red stuck, amber unsure, green loose; blocks without a belief keep their wood), recoloured by
the same publisher.

Positions are metres in the world frame of each session's simulation; the viewer adds the slot
offset by translating the session node.
"""

from __future__ import annotations

import contextlib
import logging
import re
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import viser
from viser import BatchedMeshHandle, BoxHandle, IcosphereHandle

from jenga_core.concepts.concept import Concept
from jenga_core.concepts.plot import CONCEPT_COLOURS
from server.live.events import BlockBox, SampleEvent, TowerFrame

log = logging.getLogger(__name__)

RGB = tuple[int, int, int]


class ViewerPortError(RuntimeError):
    """viser could not bind the port it was asked for (it silently moves to another one)."""

    def __init__(self, host: str, asked: int, got: int) -> None:
        super().__init__(
            f"viser could not listen on {host}:{asked} (the port is taken); it moved to port {got}. "
            f"Free port {asked} or configure another viewer port."
        )
        self.host = host
        self.asked = asked
        self.got = got


def _hex_rgb(colour: str) -> RGB:
    """``"#rrggbb"`` to 0-255 RGB."""
    c = colour.lstrip("#")
    return (int(c[0:2], 16), int(c[2:4], 16), int(c[4:6], 16))


HALF = 0.5
"""The middle of the tower belief's ramp (the P(loose) it shows as ``unsure``)."""

DEFAULT_CAMERA = ((0.55, -0.6, 0.45), (0.0, 0.0, 0.13))
"""The camera's position and look-at point (metres) that frame the first slot's tower."""


@dataclass(frozen=True)
class ViserViewConfig:
    """How towers are laid out and drawn.

    ``spacing`` metres between neighbouring sessions' towers along world x; ``max_rate``
    pushes per second per session at most (frames in between are dropped, the latest is always
    shown); colours are 0-255 RGB; ``concept_colours`` by concept, default the paper's colours
    (:data:`jenga_core.concepts.plot.CONCEPT_COLOURS`, as the project's plots).
    """

    spacing: float = 0.25
    max_rate: float = 30.0
    wood: RGB = (204, 158, 102)
    highlight: RGB = (255, 140, 0)
    finger: RGB = (60, 90, 200)
    concept_colours: dict[Concept, RGB] = field(
        default_factory=lambda: {c: _hex_rgb(CONCEPT_COLOURS[c]) for c in Concept}
    )
    stuck: RGB = (220, 38, 38)
    unsure: RGB = (234, 179, 8)
    loose: RGB = (22, 163, 74)
    """The tower belief's ramp: P(loose) 0 is ``stuck``, 0.5 ``unsure``, 1 ``loose``, linear between."""
    label_height: float = 0.03
    """Metres above the tower's top where its label sits."""


def _unit_cube() -> tuple[np.ndarray, np.ndarray]:
    """Vertices (8, 3) and outward-facing triangles (12, 3) of a unit cube centred at 0."""
    v = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)], dtype=np.float32)
    # Vertex index = 4*ix + 2*iy + iz; each face as two counter-clockwise triangles seen from outside.
    f = np.array(
        [
            [0, 1, 3], [0, 3, 2],  # -x
            [4, 6, 7], [4, 7, 5],  # +x
            [0, 4, 5], [0, 5, 1],  # -y
            [2, 3, 7], [2, 7, 6],  # +y
            [0, 2, 6], [0, 6, 4],  # -z
            [1, 5, 7], [1, 7, 3],  # +z
        ],
        dtype=np.uint32,
    )  # fmt: skip
    return v, f


_CUBE_VERTICES, _CUBE_FACES = _unit_cube()
_NODE_SAFE = re.compile(r"[^A-Za-z0-9_.-]")


@dataclass
class _Tower:
    """One session's scene nodes and publishing state (guarded by ``ViserView._lock``)."""

    node: str
    slot: int
    n_blocks: int
    sizes: np.ndarray
    base_colours: np.ndarray
    blocks: BatchedMeshHandle
    finger: IcosphereHandle
    outline: BoxHandle
    pending: TowerFrame | None = None
    last_push: float = -np.inf
    last_stamp: float | None = None
    sent: int = 0
    colour_key: tuple[int | None, RGB | None, int] = (None, None, 0)
    outlined: int | None = None
    pushed_colour: RGB | None = None
    """The colour of the block being pushed (``outlined``), when one is."""
    loose: np.ndarray | None = None
    """The game's belief over the tower (P(loose) by block), if it keeps one."""
    beliefs: int = 0
    """How many beliefs :attr:`loose` has taken (the colours follow the latest)."""
    recolour: bool = False
    """A belief came that the blocks do not show yet."""


class ViserView:
    """A :class:`~server.live.events.LiveSink` showing every live session's tower in 3D.

    ``host``, ``port``: where the viser server listens (``port=0``: a free port, read it back
    from :attr:`port`). Raises :class:`ViewerPortError` when viser ends up on another port than
    the one asked (it moves to the next free one when the port is taken).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8081, config: ViserViewConfig | None = None) -> None:
        self.config = config or ViserViewConfig()
        # viser prints its address and "Server stopped" to stdout whatever ``verbose`` says; stdout
        # belongs to the commands' --json object, so those lines go to stderr
        with contextlib.redirect_stdout(sys.stderr):
            self._server = viser.ViserServer(host=host, port=port, verbose=False)
        got = self._server.get_port()
        if port not in (0, got):
            with contextlib.redirect_stdout(sys.stderr):
                self._server.stop()
            raise ViewerPortError(host, port, got)
        # a collapsible panel, so that it never hides the tower in a small dashboard frame;
        # no share button (it would offer a public tunnel)
        self._server.gui.configure_theme(control_layout="collapsible", show_share_button=False)
        self._host = host
        self._port = got
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        """Notified when a frame is queued, a tower closes or the view closes (publisher waits)."""
        self._sent = threading.Condition(self._lock)
        """Notified after each push (``wait_until_sent`` waits)."""
        self._towers: dict[str, _Tower] = {}
        self._closed = False
        scene = self._server.scene
        scene.set_up_direction("+z")
        scene.add_grid("/ground", width=2.0, height=2.0, cell_size=0.05, section_size=0.25)
        self._server.initial_camera.position, self._server.initial_camera.look_at = DEFAULT_CAMERA
        self._publisher = threading.Thread(target=self._publish_loop, name="viser-view-publisher", daemon=True)
        self._publisher.start()

    # -- public -------------------------------------------------------------------------
    @property
    def server(self) -> viser.ViserServer:
        """The underlying viser server (its scene holds the towers' handles)."""
        return self._server

    @property
    def port(self) -> int:
        """The port viser listens on."""
        return self._port

    @property
    def url(self) -> str:
        """``http://host:port``: the viewer page (and, as ``ws://``, its websocket)."""
        return f"http://{self._host}:{self._port}"

    def camera_for(self, session_id: str) -> tuple[tuple[float, float, float], tuple[float, float, float]] | None:
        """Where a camera framing that session's tower stands and looks (metres, world frame):
        the view's default framing moved to the tower's slot; None if the tower is not shown."""
        with self._lock:
            tower = self._towers.get(session_id)
            if tower is None:
                return None
            x = tower.slot * self.config.spacing
        (px, py, pz), (lx, ly, lz) = DEFAULT_CAMERA
        return (px + x, py, pz), (lx + x, ly, lz)

    def node_name(self, session_id: str) -> str | None:
        """The scene node of that session's tower (``/sessions/<id>``), or None if not shown."""
        with self._lock:
            tower = self._towers.get(session_id)
            return None if tower is None else tower.node

    def last_sent_stamp(self, session_id: str) -> float | None:
        """``TowerFrame.stamp`` of the latest frame of that session pushed to viser, or None."""
        with self._lock:
            tower = self._towers.get(session_id)
            return None if tower is None else tower.last_stamp

    def sent_count(self, session_id: str) -> int:
        """How many frames of that session's current tower were pushed to viser (0 if none)."""
        with self._lock:
            tower = self._towers.get(session_id)
            return 0 if tower is None else tower.sent

    def wait_until_sent(self, session_id: str, stamp: float, timeout: float) -> bool:
        """Wait (at most ``timeout`` seconds) until a frame stamped ``stamp`` or later of that
        session was pushed; False on timeout or if the session is gone."""
        return self._wait_for(session_id, lambda t: t.last_stamp is not None and t.last_stamp >= stamp, timeout)

    def wait_until_coloured(self, session_id: str, beliefs: int, timeout: float) -> bool:
        """Wait (at most ``timeout`` seconds) until that session's blocks show the colours of its
        current tower's ``beliefs``-th belief (:meth:`tower_belief`) or a later one; False on
        timeout or if the session is gone."""
        return self._wait_for(session_id, lambda t: t.colour_key[2] >= beliefs, timeout)

    def _wait_for(self, session_id: str, done: Callable[[_Tower], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        with self._lock:
            while True:
                tower = self._towers.get(session_id)
                if tower is None or self._closed:
                    return False
                if done(tower):
                    return True
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._sent.wait(left)

    def close(self) -> None:
        """Stop publishing and stop the viser server. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._changed.notify_all()
            self._sent.notify_all()
        self._publisher.join(timeout=5.0)
        with contextlib.redirect_stdout(sys.stderr):
            self._server.stop()

    def __enter__(self) -> ViserView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- LiveSink -----------------------------------------------------------------------
    def session_opened(self, session_id: str, boxes: list[BlockBox], finger_radius: float) -> None:
        """Build (or rebuild) the session's tower: one box per block, the finger, a label."""
        try:
            with self._lock:
                if self._closed:
                    return
                old = self._towers.pop(session_id, None)
                if old is not None:
                    self._server.scene.remove_by_name(old.node)
                slot = old.slot if old is not None else self._free_slot()
                node = old.node if old is not None else self._free_node(session_id)
                self._towers[session_id] = self._build(node, slot, session_id, boxes, finger_radius)
                self._server.flush()
        except Exception:
            log.exception("viser view: could not show session %s", session_id)

    def frame(self, session_id: str, frame: TowerFrame) -> None:
        """Keep ``frame`` as the session's latest; the publisher pushes it (at most
        ``config.max_rate`` per second per session)."""
        try:
            with self._lock:
                tower = self._towers.get(session_id)
                if tower is None or self._closed:
                    return
                tower.pending = frame
                self._changed.notify_all()
        except Exception:
            log.exception("viser view: dropped a frame of session %s", session_id)

    def session_closed(self, session_id: str) -> None:
        """Remove the session's tower."""
        try:
            with self._lock:
                tower = self._towers.pop(session_id, None)
                if tower is None or self._closed:
                    return
                self._server.scene.remove_by_name(tower.node)
                self._server.flush()
                self._changed.notify_all()
                self._sent.notify_all()
        except Exception:
            log.exception("viser view: could not remove session %s", session_id)

    def tower_belief(self, session_id: str, loose: np.ndarray) -> None:
        """Colour the session's blocks by ``loose`` (P(loose) by block index, NaN: the wood):
        kept as the latest and drawn by the publisher, as a frame is."""
        try:
            shown = np.array(loose, dtype=np.float64).ravel()
            with self._lock:
                tower = self._towers.get(session_id)
                if tower is None or self._closed:
                    return
                if shown.shape != (tower.n_blocks,):
                    log.warning("viser view: a belief of %d blocks for a tower of %d", len(shown), tower.n_blocks)
                    return
                tower.loose, tower.beliefs, tower.recolour = shown, tower.beliefs + 1, True
                self._changed.notify_all()
        except Exception:
            log.exception("viser view: dropped a tower belief of session %s", session_id)

    def run_started(self, run_id: int, kind: str, session_id: str | None) -> None:
        """Nothing: the 3D view follows frames only."""

    def sample(self, event: SampleEvent) -> None:
        """Nothing: the 3D view follows frames only."""

    def run_ended(self, run_id: int, status: str) -> None:
        """Nothing: the 3D view follows frames only."""

    # -- building -----------------------------------------------------------------------
    def _free_slot(self) -> int:
        used = {t.slot for t in self._towers.values()}
        return next(i for i in range(len(used) + 1) if i not in used)

    def _free_node(self, session_id: str) -> str:
        base = f"/sessions/{_NODE_SAFE.sub('_', session_id) or '_'}"
        used = {t.node for t in self._towers.values()}
        node, k = base, 1
        while node in used:
            k += 1
            node = f"{base}-{k}"
        return node

    def _build(self, node: str, slot: int, session_id: str, boxes: list[BlockBox], finger_radius: float) -> _Tower:
        cfg = self.config
        scene = self._server.scene
        n = len(boxes)
        sizes = np.array([b.size for b in boxes], dtype=np.float32).reshape(n, 3)
        base = np.empty((n, 3), dtype=np.uint8)
        for i, b in enumerate(boxes):
            shade = 13 * ((b.layer + b.position) % 3)  # as the simulation's own shading
            base[i] = [max(0, c - shade) for c in cfg.wood]
        # Before the first frame the blocks stand where their layers would be: stacked at x=y=0.
        top = 0.0
        guess = np.zeros((n, 3), dtype=np.float32)
        if n:
            layers = np.array([b.layer for b in boxes])
            heights = {int(layer): float(sizes[layers == layer, 2].max()) for layer in np.unique(layers)}
            bottoms = np.cumsum([0.0] + [heights[k] for k in sorted(heights)])
            z_of = {k: bottoms[i] + heights[k] / 2 for i, k in enumerate(sorted(heights))}
            guess[:, 2] = [z_of[int(layer)] for layer in layers]
            top = float(bottoms[-1])
        scene.add_frame(node, show_axes=False, position=(slot * cfg.spacing, 0.0, 0.0))
        blocks = scene.add_batched_meshes_simple(
            f"{node}/blocks",
            _CUBE_VERTICES,
            _CUBE_FACES,
            batched_wxyzs=np.tile(np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32), (n, 1)),
            batched_positions=guess,
            batched_scales=sizes,
            batched_colors=base,
            lod="off",
            flat_shading=True,
        )
        finger = scene.add_icosphere(
            f"{node}/finger", radius=finger_radius, color=cfg.finger, subdivisions=2, visible=False
        )
        outline = scene.add_box(f"{node}/pushed", color=cfg.highlight, wireframe=True, visible=False)
        scene.add_label(
            f"{node}/label", session_id, position=(0.0, 0.0, top + cfg.label_height), anchor="bottom-center"
        )
        return _Tower(node, slot, n, sizes, base, blocks, finger, outline)

    # -- publishing ---------------------------------------------------------------------
    def _publish_loop(self) -> None:
        interval = 1.0 / self.config.max_rate
        with self._lock:
            while not self._closed:
                now = time.perf_counter()
                due: list[_Tower] = []
                wait: float | None = None
                for tower in self._towers.values():
                    if tower.pending is None and not tower.recolour:
                        continue
                    left = tower.last_push + interval - now
                    if left <= 0:
                        due.append(tower)
                    else:
                        wait = left if wait is None else min(wait, left)
                if not due:
                    self._changed.wait(wait)
                    continue
                try:
                    with self._server.atomic():
                        for tower in due:
                            self._push_pending(tower, now)
                    # Send now rather than at viser's next 1/60 s window.
                    self._server.flush()
                except Exception:
                    log.exception("viser view: publishing failed")
                self._sent.notify_all()

    def _push_pending(self, tower: _Tower, now: float) -> None:
        frame, tower.pending = tower.pending, None
        # Keep to the push schedule (one slot per interval) while frames keep coming: counting
        # the next interval from the actual push time would let the wake-up delays add up, and
        # a stream at the rate cap would drift to a whole interval of lag.
        due = tower.last_push + 1.0 / self.config.max_rate
        tower.last_push = due if now - due < 1.0 / self.config.max_rate else now
        if frame is not None:
            try:
                self._push(tower, frame)
            except Exception:
                log.exception("viser view: could not push a frame to %s", tower.node)
            tower.last_stamp = frame.stamp
            tower.sent += 1
        try:
            self._recolour(tower)
        except Exception:
            log.exception("viser view: could not colour the blocks of %s", tower.node)

    def _push(self, tower: _Tower, frame: TowerFrame) -> None:
        n = tower.n_blocks
        positions = np.asarray(frame.positions, dtype=np.float32)
        quaternions = np.asarray(frame.quaternions, dtype=np.float32)
        if positions.shape != (n, 3) or quaternions.shape != (n, 4):
            log.warning("viser view: frame of %d blocks for a tower of %d at %s", len(positions), n, tower.node)
            return
        tower.blocks.batched_positions = positions
        tower.blocks.batched_wxyzs = quaternions
        finger = np.asarray(frame.finger, dtype=np.float64)
        if finger.shape == (3,):
            tower.finger.position = finger
            tower.finger.visible = True
        pushed = frame.pushed if frame.pushed is not None and 0 <= frame.pushed < n else None
        tower.pushed_colour = None if pushed is None else self._pushed_colour(frame.belief)
        if pushed is None:
            tower.outline.visible = False
        else:
            if pushed != tower.outlined:
                sx, sy, sz = (float(s) + 0.002 for s in tower.sizes[pushed])
                tower.outline.dimensions = (sx, sy, sz)
            tower.outline.position = positions[pushed]
            tower.outline.wxyz = quaternions[pushed]
            tower.outline.visible = True
        tower.outlined = pushed

    def _recolour(self, tower: _Tower) -> None:
        """Send the blocks' colours if they changed: the wood, or each block's P(loose) on the
        belief's ramp; the pushed block in its own colour over either."""
        tower.recolour = False
        pushed = tower.outlined
        key = (pushed, tower.pushed_colour, tower.beliefs)
        if key == tower.colour_key:
            return
        colours = tower.base_colours.copy()
        if tower.loose is not None:
            known = ~np.isnan(tower.loose)
            colours[known] = self.loose_colours(tower.loose[known])
        if pushed is not None and tower.pushed_colour is not None:
            colours[pushed] = tower.pushed_colour
        tower.blocks.batched_colors = colours
        tower.colour_key = key

    def loose_colours(self, loose: np.ndarray) -> np.ndarray:
        """Each P(loose) of ``loose`` (n,) on the ramp: (n, 3) 0-255 RGB, stuck to unsure to loose."""
        cfg = self.config
        p = np.clip(np.asarray(loose, dtype=np.float64), 0.0, 1.0)[:, None]
        stuck, unsure, loose_end = (np.array(c, dtype=np.float64) for c in (cfg.stuck, cfg.unsure, cfg.loose))
        low = stuck + (unsure - stuck) * (2 * p)
        high = unsure + (loose_end - unsure) * (2 * p - 1)
        return np.rint(np.where(p < HALF, low, high)).astype(np.uint8)

    def _pushed_colour(self, belief: np.ndarray | None) -> RGB:
        """The highlight colour with no belief, else the most likely concept's colour."""
        if belief is None:
            return self.config.highlight
        b = np.asarray(belief, dtype=np.float64).ravel()
        if b.size == 0 or not np.all(np.isfinite(b)):
            return self.config.highlight
        k = int(np.argmax(b))
        if k >= len(Concept):
            return self.config.highlight
        return self.config.concept_colours[Concept(k)]
