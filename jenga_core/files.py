"""Files a run writes besides the database (models, figures, CSV tables): whole or not at all.

Every such file is written to a temporary name beside its destination, flushed to disk and then
renamed onto it (:func:`atomic_path`), so a reader, a crash or a full disk never leaves half a
file under the real name: the destination holds the old file or the whole new one. A folder of
files that belong together (a model) is written to a staging folder and moved in only once every
file is whole (:func:`staged_folder`). A write the
disk refuses (no space left, over quota, read-only, file too large) removes the temporary file
and comes out as :class:`DiskUnavailable` with what to do (the database's own error for the same
fault, ``StoreUnavailable``, is one too); any other error passes through unchanged, also leaving
nothing. The module sits below every other (the science writes its figures and models through it
without the database package).
"""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


class DiskUnavailable(Exception):  # noqa: N818 - reads as the state of the disk
    """The disk refuses writes (full, over quota, read-only): what met it left nothing behind."""


REFUSALS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EFBIG})
"""The errno values of a disk that refuses a write (rather than a bad path or a bug)."""


def refused(exc: BaseException) -> OSError | None:
    """The OSError of a disk that refuses writes that ``exc`` is or was raised from, else None."""
    seen: BaseException | None = exc
    while seen is not None:
        if isinstance(seen, OSError) and seen.errno in REFUSALS:
            return seen
        seen = seen.__cause__ or seen.__context__
    return None


def _temporary(path: Path) -> Path:
    # the suffix stays last: writers such as matplotlib choose the format from it
    return path.with_name(f".{path.stem}.{os.getpid()}-{threading.get_ident()}.tmp{path.suffix}")


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _unavailable(path: Path, cause: OSError) -> DiskUnavailable:
    return DiskUnavailable(
        f"{path} cannot be written ({cause.strerror}): free disk space in the data directory or make it"
        " writable; nothing of this file was kept"
    )


@contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary path beside ``path`` (same folder, same suffix) to write the whole file to.

    On leaving the block without an error the file is flushed to disk and renamed onto ``path``
    (its folder is created first). On an error it is removed, and ``path`` is as it was. Raises
    :class:`DiskUnavailable` when the disk refuses the write.
    """
    path = Path(path)
    tmp = _temporary(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        yield tmp
        _fsync(tmp)
        os.replace(tmp, path)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if (cause := refused(exc)) is not None:
            raise _unavailable(path, cause) from exc
        raise


@contextmanager
def staged_folder(folder: Path) -> Iterator[Path]:
    """A new empty staging folder beside ``folder`` to write a set of files to.

    On leaving the block without an error every file is flushed and moved into ``folder``
    (created), one rename each, replacing files of the same names; on an error the staging folder
    is removed and ``folder`` is as it was. Only plain files at the staging folder's top level
    are moved. Raises :class:`DiskUnavailable` when the disk refuses.
    """
    folder = Path(folder)
    staging: Path | None = None
    try:
        folder.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{folder.name}-", suffix=".staging", dir=folder.parent))
        yield staging
        files = sorted(p for p in staging.iterdir() if p.is_file())
        for path in files:
            _fsync(path)
        folder.mkdir(exist_ok=True)
        for path in files:
            os.replace(path, folder / path.name)
    except BaseException as exc:
        if (cause := refused(exc)) is not None:  # named for the folder, not the staging file
            raise _unavailable(folder, cause) from exc
        raise
    finally:
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)


def write_text(path: Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` whole or not at all (see :func:`atomic_path`); returns ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)
