"""How long a physics step's pose takes to reach a connected viser client (``jenga bench server``).

:func:`measure_pose_latency` opens a probe tower on a :class:`~server.live.viser_view.ViserView`,
connects a websocket client speaking viser's own wire protocol (the one its browser client
speaks), drives frames whose block 0 x position encodes the frame's ordinal, and times each
frame from ``TowerFrame.stamp`` (``time.perf_counter()`` when the "physics step" ended) to the
client having received and decoded the pose update that carries it. Client and server run in
this process, so both ends read the same clock.

viser 1.1.1's wire format (``viser/infra/_infra.py``, ``_message_producer``): each websocket
binary message is one window of messages: 8 bytes little-endian msgpack size, 8 bytes
compressed size, the zstd-compressed msgpack ``{"messages": [...], "timestampSec": ...,
"binaryBufferLengths": [...]}``, then the raw numpy buffers, each 8-byte aligned, that the
messages reference by ``{"__binary_index": i, "dtype": "<f4"}`` placeholders. The client offers
the subprotocol ``viser-v<version>``; the server closes on a version mismatch.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any

import msgspec.msgpack
import numpy as np
import viser
import websockets.exceptions
import zstandard
from websockets.sync.client import ClientConnection, connect
from websockets.typing import Subprotocol

from server.live.events import BlockBox, TowerFrame
from server.live.viser_view import ViserView

_STEP = 1e-4
"""Metres of block 0's x per frame ordinal (exact enough in float32 for 10^4 frames)."""


@dataclass(frozen=True)
class PoseLatency:
    """Seconds from a frame's physics stamp to its pose at the client, over the received frames.

    ``frames`` driven at ``rate`` Hz, ``received`` of them reached the client (the view drops
    frames above its ``max_rate``; the latest always arrives).
    """

    p50: float
    p95: float
    max: float
    frames: int
    received: int
    rate: float


def decode_window(raw: bytes) -> list[dict[str, Any]]:
    """One websocket message of viser's server to its messages, as dicts with a ``"type"``
    (the message class name); binary placeholders become numpy arrays (flat, in their dtype)."""
    view = memoryview(raw)
    n_inner = int.from_bytes(view[0:8], "little")
    n_compressed = int.from_bytes(view[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(view[16 : 16 + n_compressed], max_output_size=n_inner)
    payload = msgspec.msgpack.decode(inner)
    buffers: list[memoryview] = []
    offset = 16 + n_compressed
    for length in payload["binaryBufferLengths"]:
        offset += (8 - offset % 8) % 8
        buffers.append(view[offset : offset + length])
        offset += length
    return [_resolve(m, buffers) for m in payload["messages"]]


def _resolve(value: Any, buffers: list[memoryview]) -> Any:
    if isinstance(value, dict):
        if "__binary_index" in value and "dtype" in value:
            return np.frombuffer(buffers[value["__binary_index"]], dtype=np.dtype(value["dtype"]))
        return {k: _resolve(v, buffers) for k, v in value.items()}
    if isinstance(value, list):
        return [_resolve(v, buffers) for v in value]
    return value


def probe_tower(n_blocks: int = 54) -> tuple[list[BlockBox], np.ndarray, np.ndarray]:
    """A regular tower of ``n_blocks`` (3 per layer, alternating 90 degrees): its boxes, block
    centres (n, 3) metres and orientations (n, 4) wxyz, world frame."""
    length, width, height = 0.075, 0.025, 0.015
    boxes: list[BlockBox] = []
    positions = np.zeros((n_blocks, 3))
    quaternions = np.zeros((n_blocks, 4))
    for i in range(n_blocks):
        layer, pos = divmod(i, 3)
        boxes.append(BlockBox(layer=layer, position=pos, size=(length, width, height)))
        off = (pos - 1) * width
        positions[i] = (0.0, off, height * (layer + 0.5)) if layer % 2 == 0 else (off, 0.0, height * (layer + 0.5))
        yaw = 0.0 if layer % 2 == 0 else np.pi / 2
        quaternions[i] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
    return boxes, positions, quaternions


class _ProbeClient:
    """A viser websocket client on its own thread, timing the arrival of the probe's poses."""

    def __init__(self, url: str, blocks_node: str, n_frames: int, timeout: float) -> None:
        self.blocks_node = blocks_node
        self.arrived = np.full(n_frames, np.nan)
        self._replay_done = False
        self._ready = threading.Event()
        """Set when viser's replay of the scene ended (the probe tower is there) or the connection did."""
        self.last_arrived = threading.Event()
        self.error: BaseException | None = None
        self._ws: ClientConnection = connect(
            url,
            subprotocols=[Subprotocol(f"viser-v{viser.__version__}")],
            compression=None,
            max_size=None,
            proxy=None,
            open_timeout=timeout,
            close_timeout=timeout,
        )
        self._thread = threading.Thread(target=self._run, name="viser-latency-client", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            while True:
                raw = self._ws.recv()
                assert isinstance(raw, bytes)
                messages = decode_window(raw)
                now = time.perf_counter()
                for m in messages:
                    self._take(m, now)
        except websockets.exceptions.ConnectionClosed:
            pass
        except BaseException as e:
            self.error = e
        finally:
            self._ready.set()
            self.last_arrived.set()

    def wait_replayed(self, timeout: float) -> bool:
        """Wait (at most ``timeout`` seconds) for viser's replay of the scene to the client to end
        (its ``ReplayDoneMessage``): whether it did, the connection still open and unbroken."""
        return self._ready.wait(timeout) and self._replay_done and self.error is None

    def _take(self, m: dict[str, Any], now: float) -> None:
        kind = m.get("type")
        if kind == "ReplayDoneMessage":
            self._replay_done = True
            self._ready.set()
        elif kind == "SceneNodeUpdateMessage" and m.get("name") == self.blocks_node:
            positions = m.get("updates", {}).get("batched_positions")
            if positions is None:
                return
            k = round(float(positions[0]) / _STEP)
            if 0 <= k < len(self.arrived) and np.isnan(self.arrived[k]):
                self.arrived[k] = now
                if k == len(self.arrived) - 1:
                    self.last_arrived.set()

    def close(self) -> None:
        self._ws.close()
        self._thread.join(timeout=5.0)


def measure_pose_latency(
    view: ViserView,
    *,
    n_frames: int = 200,
    rate: float = 50.0,
    n_blocks: int = 54,
    timeout: float = 10.0,
    session_id: str = "latency-probe",
) -> PoseLatency:
    """Drive ``n_frames`` frames of a probe tower at ``rate`` Hz through ``view`` and time each
    one from its stamp to a real websocket client having decoded its pose.

    Bounded: connecting, the replay and the last frame's arrival each wait at most ``timeout``
    seconds. Raises RuntimeError when the client saw nothing of the probe.
    """
    boxes, positions, quaternions = probe_tower(n_blocks)
    view.session_opened(session_id, boxes, 0.005)
    node = view.node_name(session_id)
    assert node is not None
    ws_url = view.url.replace("http://", "ws://", 1)
    client = _ProbeClient(ws_url, f"{node}/blocks", n_frames, timeout)
    stamps = np.full(n_frames, np.nan)
    try:
        if not client.wait_replayed(timeout):
            raise RuntimeError(f"the viser client got no replay from {ws_url}: {client.error!r}")
        t0 = time.perf_counter()
        for k in range(n_frames):
            time.sleep(max(0.0, t0 + k / rate - time.perf_counter()))  # frame k is due at t0 + k / rate
            p = positions.copy()
            p[0, 0] = k * _STEP
            stamps[k] = time.perf_counter()
            view.frame(
                session_id,
                TowerFrame(p, quaternions, np.array([0.0, -0.1, 0.05]), 4, None, k / rate, float(stamps[k])),
            )
        client.last_arrived.wait(timeout)
    finally:
        client.close()
        view.session_closed(session_id)
    if client.error is not None:
        raise RuntimeError(f"the viser client failed: {client.error!r}")
    latency = client.arrived - stamps
    got = latency[np.isfinite(latency)]
    if got.size == 0:
        raise RuntimeError("no pose of the probe reached the viser client")
    return PoseLatency(
        p50=float(np.percentile(got, 50)),
        p95=float(np.percentile(got, 95)),
        max=float(got.max()),
        frames=n_frames,
        received=int(got.size),
        rate=rate,
    )
