"""The viser latency probe: its tower, viser's wire format decoded, and the pose latency timed
with a real websocket client."""

from __future__ import annotations

import math

import numpy as np
import viser
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from server.live.viser_view import ViserView
from server.ops.viser_latency import decode_window, measure_pose_latency, probe_tower
from tests.server.test_viser_view import _boxes

WAIT = 5.0


def test_probe_tower_is_a_tower() -> None:
    boxes, positions, quaternions = probe_tower(54)
    assert len(boxes) == 54
    assert positions[-1, 2] > positions[0, 2]
    np.testing.assert_allclose(np.linalg.norm(quaternions, axis=1), 1.0)


def test_pose_latency_with_a_real_websocket_client() -> None:
    with ViserView("127.0.0.1", 0) as view:
        result = measure_pose_latency(view, n_frames=30, rate=40.0, n_blocks=54, timeout=WAIT)
        probe_gone = view.node_name("latency-probe") is None
    assert result.frames == 30
    assert 1 <= result.received <= 30
    values = (result.p50, result.p95, result.max)
    assert all(math.isfinite(x) and x >= 0.0 for x in values)
    assert result.p50 <= result.p95 <= result.max
    assert probe_gone, "the probe's tower is removed"


def test_decode_window_reads_viser_messages() -> None:
    with ViserView("127.0.0.1", 0) as view:
        view.session_opened("s", _boxes(), 0.005)
        url = view.url.replace("http://", "ws://")
        protocol = [Subprotocol(f"viser-v{viser.__version__}")]
        with connect(url, subprotocols=protocol, proxy=None, open_timeout=WAIT) as ws:
            seen: list[dict[str, object]] = []
            for _ in range(50):  # the replay is a few windows; bounded
                seen += decode_window(ws.recv(timeout=WAIT))  # type: ignore[arg-type]
                if any(m["type"] == "ReplayDoneMessage" for m in seen):
                    break
    created = [m for m in seen if m["type"] == "BatchedMeshesMessage" and m["name"] == "/sessions/s/blocks"]
    assert len(created) == 1
    props = created[0]["props"]
    assert isinstance(props, dict)
    np.testing.assert_allclose(
        np.asarray(props["batched_scales"]).reshape(-1, 3), [b.size for b in _boxes()], rtol=1e-6
    )
