"""Atomic writes leave either the old file or the complete new one, never a partial file."""

from pathlib import Path

import pytest

from datagen.core.files import atomic_write, atomic_write_json


def test_write_replaces_completely(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "label.json"
    atomic_write_json(target, {"a": 1})
    atomic_write_json(target, {"a": 2})
    assert target.read_text() == '{\n "a": 2\n}\n'
    assert sorted(p.name for p in target.parent.iterdir()) == ["label.json"]
    assert target.stat().st_mode & 0o644 == 0o644  # readable by others, like any written file


def test_failed_write_keeps_old_content_and_leaves_no_temp(tmp_path: Path) -> None:
    target = tmp_path / "image.png"
    target.write_bytes(b"old")

    def half_write(tmp: Path) -> None:
        tmp.write_bytes(b"partial")
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError, match="No space left"):
        atomic_write(target, half_write)
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["image.png"]


def test_writer_that_writes_nothing_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(OSError, match="no data"):
        atomic_write(tmp_path / "x.exr", lambda tmp: None)
    assert list(tmp_path.iterdir()) == []


def test_nan_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        atomic_write_json(tmp_path / "x.json", {"x": float("nan")})
    assert list(tmp_path.iterdir()) == []
