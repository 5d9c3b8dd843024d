"""What test_full_disk.py runs on a really full filesystem: ``python -m tests.jenga_core.store.full_disk
DIR PART``, with DIR a small tmpfs of its own (in a user and mount namespace). It fills the disk
with a filler file, does the part's writes, frees the filler again, and prints one JSON object of
what it saw (the test asserts on it). Not a test module itself: it needs the namespace."""

from __future__ import annotations

import errno
import json
import sqlite3
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from fastapi.testclient import TestClient
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from jenga_core.bench.store import synthetic_push
from jenga_core.files import atomic_path, write_text
from jenga_core.models.hma import HMAModel
from jenga_core.models.model_file import write_model_file
from jenga_core.sim.tower import TowerSpec
from jenga_core.store import schema as db
from jenga_core.store.errors import StoreUnavailable
from jenga_core.store.store import TrialStore
from server.app import create_app
from server.settings import Settings

CHUNK = 1 << 16


class Filler:
    """A file that takes every free block of its filesystem but ``leave`` bytes."""

    def __init__(self, folder: Path) -> None:
        self.path = folder / "filler.bin"

    def fill(self, leave: int = 0) -> int:
        """Grow the filler until the disk refuses, then give back ``leave`` bytes; returns its size."""
        with self.path.open("ab", buffering=0) as fh:  # unbuffered: nothing left to flush on close
            try:
                while fh.write(b"\0" * CHUNK):
                    pass
            except OSError as exc:
                if exc.errno != errno.ENOSPC:
                    raise
        size = self.path.stat().st_size
        if leave:
            size = max(0, size - leave)
            self.path.write_bytes(b"") if size == 0 else _truncate(self.path, size)
        return size

    def free(self) -> None:
        self.path.unlink(missing_ok=True)


def _truncate(path: Path, size: int) -> None:
    with path.open("r+b") as fh:
        fh.truncate(size)


def _integrity(db: Path) -> str:
    with sqlite3.connect(db) as con:
        return str(con.execute("PRAGMA integrity_check").fetchone()[0])


def _refusal(call: Callable[[], object]) -> tuple[str, str] | None:
    """(the exception's type name, its message) if ``call`` raised, else None."""
    try:
        call()
    except Exception as exc:
        return type(exc).__name__, str(exc)
    return None


def store_part(folder: Path) -> dict[str, Any]:
    """The trial database on a full disk: appends until it refuses, reads, integrity, room again."""

    path = folder / "jenga.db"
    store = TrialStore.open(f"sqlite:///{path}")
    run = store.open_run(db.RunKind.EXPLORATION, {"towers": 1}, seed=0)
    tower = store.add_tower(run, TowerSpec.sample(0))
    rng = np.random.default_rng(0)
    for k in range(10):
        store.append_push(run, tower, k, synthetic_push(rng, 10))
    committed = store.count_samples(run)
    filler = Filler(folder)
    filler.fill()
    refused: tuple[str, str] | None = None
    attempts = 0
    for k in range(10, 2000):  # the WAL takes what the filler left, then the disk refuses
        attempts += 1
        try:
            store.append_push(run, tower, k, synthetic_push(rng, 50))
        except StoreUnavailable as exc:
            refused = (type(exc).__name__, str(exc))
            break
        committed = store.count_samples(run)
    kept = store.count_samples(run)
    states = len(store.run_samples(run).state)
    integrity_full = _integrity(path)
    filler.free()
    store.append_push(run, tower, 5000, synthetic_push(rng, 7))
    after = store.count_samples(run)
    store.close()
    return {
        "attempts": attempts,
        "refused": refused,
        "committed_before_refusal": committed,
        "kept": kept,
        "states_read": states,
        "integrity_full": integrity_full,
        "integrity_after": _integrity(path),
        "after_room_again": after,
    }


def files_part(folder: Path) -> dict[str, Any]:
    """Model files, a model folder, a figure and an overwrite on a full disk: refused whole, nothing left."""
    shipped = Path(__file__).resolve().parents[3] / "data" / "models" / "hma-default"
    model = HMAModel.load(shipped)
    old = write_text(folder / "notes.txt", "old")
    filler = Filler(folder)
    filler.fill(leave=8192)  # room for a little, not for a whole model or figure

    fig = Figure(figsize=(8, 6), dpi=200)
    FigureCanvasAgg(fig)
    fig.add_subplot().imshow(np.random.default_rng(0).random((400, 400)))

    def figure() -> None:
        with atomic_path(folder / "figs" / "fig.png") as tmp:
            fig.savefig(tmp)

    out: dict[str, Any] = {
        "model_file": _refusal(
            lambda: write_model_file(folder / "m.npz", "test", 1, {}, {"w": np.ones((400, 400))}, fields=False)
        ),
        "model_folder": _refusal(lambda: model.save(folder / "models" / "hma")),
        "figure": _refusal(figure),
        "overwrite": _refusal(lambda: write_text(old, "new" * 100_000)),
    }
    out["left"] = sorted(
        str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file() and p.name != "filler.bin"
    )
    out["old_text"] = old.read_text()
    filler.free()
    model.save(folder / "models" / "hma")  # room again: the same writes succeed
    out["saved_after"] = sorted(p.name for p in (folder / "models" / "hma").iterdir())
    out["reloaded"] = len(HMAModel.load(folder / "models" / "hma").concepts.clusters) == len(model.concepts.clusters)
    return out


def server_part(folder: Path) -> dict[str, Any]:
    """An exploration job on a server whose disk fills mid-run: the job fails saying why, what it
    committed reads back, the database is intact, and once there is room a new job finishes."""
    wait_s = 240.0
    filler = Filler(folder)
    out: dict[str, Any] = {}
    with TestClient(create_app(Settings(data_dir=folder / "lab", viewers=False))) as client:
        app = client.app
        r = client.post("/api/v1/sessions", json={"kind": "sim", "seed": 0})
        sid = r.json()["id"]
        app.state.sessions.get(sid).ready.result(timeout=wait_s)  # type: ignore[attr-defined]
        filler.fill(leave=192 * 1024)  # a few pushes' room
        job = client.post("/api/v1/jobs/explorations", json={"session_id": sid, "towers": 4, "seed": 3}).json()
        ended = app.state.jobs.get(job["id"]).ended.wait(wait_s)  # type: ignore[attr-defined]
        view = app.state.jobs.get(job["id"]).view()  # type: ignore[attr-defined]
        run = client.get(f"/api/v1/runs/{job['run_id']}")
        samples = client.get(f"/api/v1/runs/{job['run_id']}/samples", params={"limit": 10_000})
        out |= {
            "ended": ended,
            "status": view["status"],
            "error": view["error"],
            "run_status": run.json()["status"] if run.status_code == 200 else run.status_code,
            "samples_api": samples.status_code,
            "samples_counted": app.state.store.count_samples(job["run_id"]),  # type: ignore[attr-defined]
            "session": client.get(f"/api/v1/sessions/{sid}").json()["status"],
            "integrity_full": _integrity(folder / "lab" / "jenga.db"),
        }
        out["samples_read"] = len(samples.json()["state"]) if samples.status_code == 200 else None
        filler.free()
        again = client.post(
            "/api/v1/jobs/explorations", json={"session_id": sid, "towers": 1, "seed": 4, "max_pushes": 2}
        ).json()
        app.state.jobs.get(again["id"]).ended.wait(wait_s)  # type: ignore[attr-defined]
        out["again"] = app.state.jobs.get(again["id"]).view()["status"]  # type: ignore[attr-defined]
    out["integrity_after"] = _integrity(folder / "lab" / "jenga.db")
    return out


PARTS = {"store": store_part, "files": files_part, "server": server_part}

if __name__ == "__main__":
    where, part = Path(sys.argv[1]), sys.argv[2]
    print(json.dumps(PARTS[part](where)))
