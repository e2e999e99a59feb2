"""sideslip.files: a file or folder appears whole or not at all."""

from __future__ import annotations

from pathlib import Path

import pytest

from sideslip.files import atomic_folder, atomic_path


def test_atomic_path_renames_on_success_and_leaves_nothing_on_failure(tmp_path: Path) -> None:
    out = tmp_path / "a.json"
    with atomic_path(out) as tmp:
        tmp.write_text("one")
        assert tmp.parent == tmp_path and tmp.name.startswith(".a.json.") and not out.exists()
    assert out.read_text() == "one"
    with pytest.raises(RuntimeError), atomic_path(out, fsync=True) as tmp:
        tmp.write_text("two, half written")
        raise RuntimeError("the writer failed")
    assert out.read_text() == "one"  # the old file stands
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]


def test_atomic_path_names_its_temporary_by_stem_and_suffix(tmp_path: Path) -> None:
    with atomic_path(tmp_path / "d.npz", stem="d", suffix=".npz") as tmp:
        assert tmp.name.startswith(".d.") and tmp.suffix == ".npz"
        tmp.write_bytes(b"x")
    assert (tmp_path / "d.npz").read_bytes() == b"x"


def test_atomic_folder_replaces_an_old_folder_only_when_complete(tmp_path: Path) -> None:
    folder = tmp_path / "set"
    folder.mkdir()
    (folder / "old").write_text("old")
    (tmp_path / "set.tmp").mkdir()  # a killed run's leftover
    (tmp_path / "set.tmp" / "stale").write_text("stale")
    with pytest.raises(OSError), atomic_folder(folder) as tmp:
        (tmp / "new").write_text("half")
        raise OSError("disk full")
    assert sorted(p.name for p in folder.iterdir()) == ["old"]
    assert not (tmp_path / "set.tmp").exists()
    with atomic_folder(folder) as tmp:
        assert not tmp.exists() or not any(tmp.iterdir())
        tmp.mkdir(exist_ok=True)
        (tmp / "new").write_text("new")
    assert sorted(p.name for p in folder.iterdir()) == ["new"]
