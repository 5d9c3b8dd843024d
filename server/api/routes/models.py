"""``/api/v1/models``: bring a trained HMA model into the lab as a zip of its three files.

The body is the zip itself (``Content-Type: application/zip``), at most ``MAX_UPLOAD_BYTES``:
exactly ``concepts.json``, ``dynamics.npz`` and ``manifest.json`` at its root, each at most
``MAX_FILE_BYTES`` unpacked. Nothing in it is executed or unpickled: the files are read as
JSON and as an npz with ``allow_pickle=False`` (``HMAModel.load``) before anything is kept.
An accepted model is recorded as a finished training run (``params.source = "upload"``) with
its files as artifacts, so ``POST /jobs/games`` plays it by that run's id.
"""

from __future__ import annotations

import hashlib
import io
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import Any

from fastapi import APIRouter, HTTPException, Request, Response
from fastapi.concurrency import run_in_threadpool

from jenga_core.experiments.train import MODEL_ARTIFACTS
from jenga_core.files import refused
from jenga_core.models.hma import HMAModel
from jenga_core.store import schema as db
from jenga_core.store.errors import StoreUnavailable
from jenga_core.store.store import TrialStore
from server.api.deps import SettingsDep, StoreDep
from server.api.location import located, set_location
from server.api.schemas import ErrorOut, ModelUploadOut

router = APIRouter(prefix="/models", tags=["models"])

MAX_UPLOAD_BYTES = 8 * 2**20
"""The largest zip taken (the shipped model is about 140 KB)."""
MAX_FILE_BYTES = 16 * 2**20
"""The largest file unpacked from it (a zip bomb stops here)."""
NAMES = {name for _, name in MODEL_ARTIFACTS}

_ERRORS: dict[int | str, dict[str, Any]] = {
    400: {"model": ErrorOut, "description": "not an HMA model zip (what is wrong is said)"},
    413: {"model": ErrorOut, "description": "larger than the lab takes"},
    415: {"model": ErrorOut, "description": "not sent as application/zip"},
    503: {"model": ErrorOut, "description": "the data directory or the database refuses writes (disk full, read-only)"},
}
_BODY = {
    "requestBody": {
        "required": True,
        "content": {"application/zip": {"schema": {"type": "string", "format": "binary"}}},
    }
}


async def _body(request: Request) -> bytes:
    """The request body, refused once it passes ``MAX_UPLOAD_BYTES`` (read no further)."""
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > MAX_UPLOAD_BYTES:
        raise HTTPException(413, f"the upload is {int(declared)} bytes; the lab takes {MAX_UPLOAD_BYTES} at most")
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > MAX_UPLOAD_BYTES:
            raise HTTPException(413, f"the upload passes {MAX_UPLOAD_BYTES} bytes, the most the lab takes")
        chunks.append(chunk)
    return b"".join(chunks)


def _unpack(data: bytes, folder: Path) -> None:
    """Write the zip's three model files into ``folder``; HTTP 400 saying why if it is not one."""
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile as exc:
        raise HTTPException(400, f"the upload is not a zip file: {exc}") from exc
    with archive:
        names = {info.filename for info in archive.infolist()}
        if names != NAMES:
            raise HTTPException(400, f"the zip must hold exactly {sorted(NAMES)} at its root, not {sorted(names)[:10]}")
        for info in archive.infolist():
            if info.file_size > MAX_FILE_BYTES:
                raise HTTPException(
                    413, f"{info.filename} unpacks to {info.file_size} bytes (at most {MAX_FILE_BYTES})"
                )
            with archive.open(info) as src, (folder / info.filename).open("wb") as dst:
                copied = 0
                while block := src.read(2**16):
                    copied += len(block)
                    if copied > MAX_FILE_BYTES:  # the header lied about the size
                        raise HTTPException(413, f"{info.filename} unpacks past {MAX_FILE_BYTES} bytes")
                    dst.write(block)


def _accept(data: bytes, store: TrialStore, models_dir: Path) -> ModelUploadOut:
    """Check the zip and record its model (blocking file work: run off the event loop)."""
    digest = hashlib.sha256(data).hexdigest()
    staging: Path | None = None
    try:
        models_dir.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix="upload-", dir=models_dir))
        _unpack(data, staging)
        try:
            model = HMAModel.load(staging)
        except (OSError, ValueError, KeyError) as exc:
            raise HTTPException(400, f"the zip's files are not a model this lab reads: {exc}") from exc
        run_id = store.open_run(db.RunKind.TRAINING, {"source": "upload", "sha256": digest}, seed=None)
        folder = models_dir / f"upload-run-{run_id}"
        staging.rename(folder)
    except BaseException as exc:
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)
        if refused(exc):
            raise StoreUnavailable(
                f"the uploaded model cannot be kept ({exc}): free disk space in the data directory;"
                " nothing of it was kept"
            ) from exc
        raise
    with store.closing(run_id):
        for artifact, name in MODEL_ARTIFACTS:
            store.add_model_artifact(run_id, artifact, (folder / name).resolve(), {"source": "upload"})
    return ModelUploadOut(run_id=run_id, sha256=digest, concepts=sorted(c.label for c in model.concepts.concepts))


@router.post(
    "",
    status_code=201,
    response_model=ModelUploadOut,
    responses={**_ERRORS, **located(201, "the model's training run: `Location` is its path")},
    openapi_extra=_BODY,
)
async def upload_model(request: Request, response: Response, store: StoreDep, settings: SettingsDep) -> ModelUploadOut:
    """Take a trained HMA model (a zip of its three files); record it as a training run."""
    kind = request.headers.get("content-type", "").split(";")[0].strip()
    if kind != "application/zip":
        raise HTTPException(415, f"send the model as a zip (Content-Type: application/zip), not {kind!r}")
    data = await _body(request)
    accepted = await run_in_threadpool(_accept, data, store, settings.models_dir)
    set_location(request, response, "get_run", run_id=accepted.run_id)
    return accepted
