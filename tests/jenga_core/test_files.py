"""Files besides the database are written whole or not at all (see test_full_disk.py for the
same on a really full disk)."""

from __future__ import annotations

import errno
from pathlib import Path

import pytest

from jenga_core.files import DiskUnavailable, atomic_path, refused, staged_folder, write_text


def _listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def test_a_write_that_fails_leaves_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    path = write_text(tmp_path / "a" / "notes.txt", "old")
    with pytest.raises(RuntimeError, match="half way"), atomic_path(path) as tmp:
        assert tmp.parent == path.parent and tmp.suffix == ".txt" and tmp != path
        tmp.write_text("half")
        raise RuntimeError("half way")
    assert path.read_text() == "old" and _listing(tmp_path) == ["a", "a/notes.txt"]
    write_text(path, "new")
    assert path.read_text() == "new" and _listing(tmp_path) == ["a", "a/notes.txt"]


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EROFS, errno.EDQUOT])
def test_a_refusing_disk_is_a_store_unavailable_naming_the_file(tmp_path: Path, code: int) -> None:
    path = tmp_path / "fig.png"
    expected = pytest.raises(DiskUnavailable, match=r"fig\.png cannot be written .*free disk space")
    with expected as caught, atomic_path(path) as tmp:
        tmp.write_bytes(b"\x89PNG")
        raise OSError(code, "refused")
    assert refused(caught.value) is not None and not path.exists() and _listing(tmp_path) == []
    with pytest.raises(FileNotFoundError), atomic_path(path):  # any other error passes through unchanged
        raise FileNotFoundError(errno.ENOENT, "gone")
    assert refused(ValueError("x")) is None


def test_a_staged_folder_moves_in_whole_or_not_at_all(tmp_path: Path) -> None:
    folder = tmp_path / "models" / "m"
    with pytest.raises(RuntimeError), staged_folder(folder) as staging:
        (staging / "one.json").write_text("1")
        raise RuntimeError("the second file failed")
    assert _listing(tmp_path) == ["models"]  # no folder, no staging left
    with staged_folder(folder) as staging:
        (staging / "one.json").write_text("1")
        (staging / "two.npz").write_bytes(b"2")
    assert _listing(tmp_path / "models") == ["m", "m/one.json", "m/two.npz"]
