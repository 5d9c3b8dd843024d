"""The viser 3D tower view: binding, towers per session, frames, colours, removal."""

from __future__ import annotations

import socket
import time
import urllib.request
from collections.abc import Iterator

import numpy as np
import pytest
from viser import BatchedMeshHandle, BoxHandle, IcosphereHandle, LabelHandle

from jenga_core.concepts.concept import Concept
from jenga_core.sim.blocks import BlockId
from server.live.events import BlockBox, TowerFrame
from server.live.viser_view import ViewerPortError, ViserView, ViserViewConfig
from tests.conftest import SettledTower

WAIT = 5.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _accepts(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(1.0)
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.fixture
def view() -> Iterator[ViserView]:
    v = ViserView("127.0.0.1", 0)
    yield v
    v.close()


def _boxes(n_layers: int = 4) -> list[BlockBox]:
    """Blocks whose sizes differ, so a size mix-up shows."""
    return [
        BlockBox(layer=i // 3, position=i % 3, size=(0.075 + 1e-4 * i, 0.025 - 1e-5 * i, 0.015 + 2e-5 * i))
        for i in range(3 * n_layers)
    ]


def _frame(
    n: int, shift: float = 0.0, pushed: int | None = None, belief: np.ndarray | None = None, stamp: float | None = None
) -> TowerFrame:
    rng = np.random.default_rng(n)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return TowerFrame(
        positions=rng.uniform(-0.05, 0.3, size=(n, 3)) + shift,
        quaternions=q,
        finger=np.array([0.01, -0.12 + shift, 0.05]),
        pushed=pushed,
        belief=belief,
        sim_time=shift,
        stamp=time.perf_counter() if stamp is None else stamp,
    )


def _show(view: ViserView, session: str, frame: TowerFrame) -> None:
    view.frame(session, frame)
    assert view.wait_until_sent(session, frame.stamp, WAIT)


def _blocks(view: ViserView, session: str) -> BatchedMeshHandle:
    node = view.node_name(session)
    assert node is not None
    h = view.server.scene.get_handle_by_name(f"{node}/blocks")
    assert isinstance(h, BatchedMeshHandle)
    return h


def _colours(view: ViserView, session: str) -> np.ndarray:
    return np.asarray(_blocks(view, session).batched_colors).reshape(-1, 3)


def test_binds_loopback_on_the_asked_port() -> None:
    port = _free_port()
    with ViserView("127.0.0.1", port) as v:
        assert v.port == port
        assert v.url == f"http://127.0.0.1:{port}"
        assert v.server.get_host() == "127.0.0.1"
        opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
        with opener.open(v.url + "/", timeout=WAIT) as page:
            assert page.status == 200
            assert b"<html" in page.read(4096).lower()
    assert not _accepts(port)


def test_taken_port_raises_and_closes_the_server() -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = int(taken.getsockname()[1])
        with pytest.raises(ViewerPortError) as err:
            ViserView("127.0.0.1", port)
    e = err.value
    assert e.asked == port
    assert e.got != port
    assert str(port) in str(e)
    assert str(e.got) in str(e)
    assert not _accepts(e.got)


def test_session_opened_builds_the_tower(view: ViserView) -> None:
    boxes = _boxes()
    view.session_opened("sim-1", boxes, finger_radius=0.006)
    assert view.node_name("sim-1") == "/sessions/sim-1"
    blocks = _blocks(view, "sim-1")
    assert np.asarray(blocks.batched_positions).reshape(-1, 3).shape == (len(boxes), 3)
    np.testing.assert_allclose(np.asarray(blocks.batched_scales).reshape(-1, 3), [b.size for b in boxes], rtol=1e-6)
    finger = view.server.scene.get_handle_by_name("/sessions/sim-1/finger")
    assert isinstance(finger, IcosphereHandle)
    assert finger.radius == pytest.approx(0.006)
    label = view.server.scene.get_handle_by_name("/sessions/sim-1/label")
    assert isinstance(label, LabelHandle)
    assert label.text == "sim-1"


def test_sessions_stand_side_by_side_and_rebuild_in_place(view: ViserView) -> None:
    spacing = ViserViewConfig().spacing
    view.session_opened("a", _boxes(2), 0.005)
    view.session_opened("b", _boxes(3), 0.005)
    root_a = view.server.scene.get_handle_by_name("/sessions/a")
    root_b = view.server.scene.get_handle_by_name("/sessions/b")
    assert root_a is not None and root_b is not None
    np.testing.assert_allclose(root_a.position, [0.0, 0.0, 0.0])
    np.testing.assert_allclose(root_b.position, [spacing, 0.0, 0.0])

    old = _blocks(view, "a")
    view.session_opened("a", _boxes(5), 0.005)
    new = _blocks(view, "a")
    assert new is not old
    assert np.asarray(new.batched_scales).reshape(-1, 3).shape == (15, 3)
    root_a = view.server.scene.get_handle_by_name("/sessions/a")
    assert root_a is not None
    np.testing.assert_allclose(root_a.position, [0.0, 0.0, 0.0])


def test_a_frame_moves_the_blocks_and_the_finger(view: ViserView) -> None:
    boxes = _boxes()
    view.session_opened("s", boxes, 0.005)
    f = _frame(len(boxes), shift=0.01)
    _show(view, "s", f)
    blocks = _blocks(view, "s")
    np.testing.assert_allclose(np.asarray(blocks.batched_positions).reshape(-1, 3), f.positions, atol=1e-6)
    np.testing.assert_allclose(np.asarray(blocks.batched_wxyzs).reshape(-1, 4), f.quaternions, atol=1e-6)
    finger = view.server.scene.get_handle_by_name("/sessions/s/finger")
    assert finger is not None
    np.testing.assert_allclose(finger.position, f.finger, atol=1e-9)
    assert finger.visible
    assert view.last_sent_stamp("s") == f.stamp


def test_the_latest_of_a_burst_of_frames_is_shown(view: ViserView) -> None:
    boxes = _boxes()
    view.session_opened("s", boxes, 0.005)
    frames = [_frame(len(boxes), shift=0.001 * k) for k in range(20)]
    for f in frames:
        view.frame("s", f)
    assert view.wait_until_sent("s", frames[-1].stamp, WAIT)
    np.testing.assert_allclose(
        np.asarray(_blocks(view, "s").batched_positions).reshape(-1, 3), frames[-1].positions, atol=1e-6
    )
    assert view.last_sent_stamp("s") == frames[-1].stamp


def test_frames_between_pushes_are_dropped() -> None:
    with ViserView("127.0.0.1", 0, ViserViewConfig(max_rate=4.0)) as v:
        boxes = _boxes()
        v.session_opened("s", boxes, 0.005)
        first = _frame(len(boxes))
        _show(v, "s", first)
        burst = [_frame(len(boxes), shift=0.001 * k) for k in range(1, 6)]
        for f in burst:  # well within the 0.25 s until the next push is allowed
            v.frame("s", f)
        assert v.wait_until_sent("s", burst[-1].stamp, WAIT)
        assert v.sent_count("s") == 2
        shown = np.asarray(_blocks(v, "s").batched_positions).reshape(-1, 3)
        np.testing.assert_allclose(shown, burst[-1].positions, atol=1e-6)


def _opened(view: ViserView, session: str) -> tuple[list[BlockBox], np.ndarray]:
    """A session's tower shown with one frame: its boxes and the colours it starts with."""
    boxes = _boxes()
    view.session_opened(session, boxes, 0.005)
    _show(view, session, _frame(len(boxes)))
    return boxes, _colours(view, session).copy()


def test_the_pushed_block_is_coloured_by_the_belief(view: ViserView) -> None:
    cfg = view.config
    boxes, base = _opened(view, "s")
    n = len(boxes)
    outline = view.server.scene.get_handle_by_name("/sessions/s/pushed")
    assert isinstance(outline, BoxHandle)
    assert not outline.visible

    f = _frame(n, pushed=4)
    _show(view, "s", f)
    colours = _colours(view, "s")
    assert tuple(colours[4]) == cfg.highlight
    np.testing.assert_array_equal(np.delete(colours, 4, axis=0), np.delete(base, 4, axis=0))
    assert outline.visible
    np.testing.assert_allclose(outline.position, f.positions[4], atol=1e-6)
    np.testing.assert_allclose(outline.dimensions, np.array(boxes[4].size) + 0.002, atol=1e-6)

    for concept in (Concept.EASY_MOVE, Concept.NO_MOVE, Concept.HARD_MOVE, Concept.NO_BLOCK):
        belief = np.full(len(Concept), 0.1)
        belief[int(concept)] = 0.7
        _show(view, "s", _frame(n, pushed=4, belief=belief))
        assert tuple(_colours(view, "s")[4]) == cfg.concept_colours[concept], concept

    _show(view, "s", _frame(n, pushed=None))
    np.testing.assert_array_equal(_colours(view, "s"), base)
    assert not outline.visible


def test_the_tower_belief_colours_the_blocks_it_knows(view: ViserView) -> None:
    cfg = view.config
    boxes, base = _opened(view, "s")
    n = len(boxes)
    ramp = view.loose_colours(np.array([0.0, 0.5, 1.0, 0.25]))
    assert [tuple(c) for c in ramp[:3]] == [cfg.stuck, cfg.unsure, cfg.loose]
    assert tuple(ramp[3]) == tuple(round((a + b) / 2) for a, b in zip(cfg.stuck, cfg.unsure, strict=True))

    loose = np.linspace(0.0, 1.0, n)
    loose[-3:] = np.nan  # the top layer: nothing believed
    view.tower_belief("s", loose)  # no frame follows: the belief alone is drawn
    assert view.wait_until_coloured("s", 1, WAIT)
    colours = _colours(view, "s")
    np.testing.assert_array_equal(colours[:-3], view.loose_colours(loose[:-3]))
    np.testing.assert_array_equal(colours[-3:], base[-3:])

    _show(view, "s", _frame(n, pushed=4))  # the pushed block keeps its own colour over the belief
    colours = _colours(view, "s")
    assert tuple(colours[4]) == cfg.highlight
    np.testing.assert_array_equal(
        np.delete(colours, 4, axis=0)[:-3], np.delete(view.loose_colours(loose[:-3]), 4, axis=0)
    )

    view.tower_belief("s", np.full(n - 1, 0.5))  # the wrong size, and an unknown session: ignored
    view.tower_belief("nobody", loose)
    view.tower_belief("s", np.full(n, 1.0))
    assert view.wait_until_coloured("s", 2, WAIT)
    assert {tuple(c) for c in np.delete(_colours(view, "s"), 4, axis=0)} == {cfg.loose}

    view.session_opened("s", boxes, 0.005)  # a new tower starts without a belief
    _show(view, "s", _frame(n))
    np.testing.assert_array_equal(_colours(view, "s"), base)
    assert not view.wait_until_coloured("s", 1, 0.05)


def test_the_concept_colours_are_distinct_and_not_the_wood() -> None:
    cfg = ViserViewConfig()
    colours = [cfg.concept_colours[c] for c in Concept]
    assert len(set(colours)) == len(Concept)
    assert cfg.wood not in colours
    assert cfg.highlight not in colours
    assert len({cfg.stuck, cfg.unsure, cfg.loose, cfg.wood, cfg.highlight}) == 5


def test_session_closed_removes_the_tower(view: ViserView) -> None:
    view.session_opened("s", _boxes(), 0.005)
    view.session_opened("t", _boxes(), 0.005)
    view.session_closed("s")
    scene = view.server.scene
    for child in ("", "/blocks", "/finger", "/label", "/pushed"):
        assert scene.get_handle_by_name(f"/sessions/s{child}") is None
    assert scene.get_handle_by_name("/sessions/t/blocks") is not None
    assert view.node_name("s") is None
    view.frame("s", _frame(12))  # a late frame of a closed session is ignored
    assert view.last_sent_stamp("s") is None


def test_bad_frames_never_raise(view: ViserView) -> None:
    view.session_opened("s", _boxes(), 0.005)
    good = _frame(12)
    _show(view, "s", good)
    wrong = _frame(9)
    view.frame("s", wrong)
    assert view.wait_until_sent("s", wrong.stamp, WAIT)
    np.testing.assert_allclose(
        np.asarray(_blocks(view, "s").batched_positions).reshape(-1, 3), good.positions, atol=1e-6
    )
    view.frame("nobody", good)
    view.session_closed("nobody")


def _sim_frame(tower: SettledTower) -> tuple[list[BlockBox], float, TowerFrame]:
    sim = tower.sim
    boxes = []
    for i, spec in enumerate(sim.spec.blocks):
        b = BlockId.from_index(i)
        boxes.append(BlockBox(layer=b.layer, position=int(b.position), size=(spec.length, spec.width, spec.height)))
    frame = TowerFrame(
        positions=sim.block_positions().copy(),
        quaternions=sim.block_quaternions().copy(),
        finger=sim.finger_position().copy(),
        pushed=BlockId.parse("L05M").index,
        belief=np.array([0.1, 0.1, 0.7, 0.1]),
        sim_time=sim.time,
        stamp=time.perf_counter(),
    )
    return boxes, float(sim.finger.radius), frame


def test_a_real_tower_frame(view: ViserView, tower: SettledTower) -> None:
    boxes, radius, frame = _sim_frame(tower)
    view.session_opened("sim", boxes, radius)
    _show(view, "sim", frame)
    blocks = _blocks(view, "sim")
    np.testing.assert_allclose(np.asarray(blocks.batched_positions).reshape(-1, 3), frame.positions, atol=1e-6)
    np.testing.assert_allclose(np.asarray(blocks.batched_scales).reshape(-1, 3), [b.size for b in boxes], rtol=1e-6)
    assert frame.pushed is not None
    assert tuple(_colours(view, "sim")[frame.pushed]) == view.config.concept_colours[Concept.EASY_MOVE]
