from __future__ import annotations

from pathlib import Path

import pytest

from rdc.fsutil import atomic_path, write_text_atomic


def test_file_appears_only_when_complete(tmp_path: Path) -> None:
    final = tmp_path / "sub" / "a.txt"
    with atomic_path(final) as tmp:
        tmp.write_text("hello")
        assert not final.exists()
        assert tmp.parent == final.parent
    assert final.read_text() == "hello"
    assert list(final.parent.iterdir()) == [final]


def test_folder_replaces_the_old_one_only_when_complete(tmp_path: Path) -> None:
    final = tmp_path / "model"
    final.mkdir()
    (final / "old.txt").write_text("old")
    with atomic_path(final) as tmp:
        tmp.mkdir()
        (tmp / "new.txt").write_text("new")
        assert (final / "old.txt").exists()
    assert [p.name for p in final.iterdir()] == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model"]


def test_an_exception_leaves_the_old_output_and_no_temporary(tmp_path: Path) -> None:
    final = tmp_path / "a.txt"
    write_text_atomic(final, "old")
    with pytest.raises(RuntimeError), atomic_path(final) as tmp:
        tmp.write_text("half")
        raise RuntimeError("killed")
    assert final.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


def test_writing_nothing_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError), atomic_path(tmp_path / "x.txt"):
        pass
    assert not (tmp_path / "x.txt").exists()


def test_stale_temporaries_of_a_killed_attempt_are_removed(tmp_path: Path) -> None:
    stale = tmp_path / ".out.abc123.tmp"
    stale.mkdir()
    (stale / "half.txt").write_text("half")
    write_text_atomic(tmp_path / "out", "done")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
