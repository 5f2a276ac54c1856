"""Shared text-file helpers for the readers."""

from __future__ import annotations

from pathlib import Path

from datagen.mocap.errors import MocapError


def read_lines(path: Path) -> list[str]:
    """Read a text file as a list of lines (LF, CRLF or CR endings; UTF-8 or Latin-1).

    Raises:
        MocapError: missing, unreadable or empty file (message names the file).
    """
    if not path.exists():
        raise MocapError("file not found", path)
    if not path.is_file():
        raise MocapError("not a regular file", path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise MocapError(f"cannot read file: {exc.strerror or exc}", path) from None
    if not raw.strip():
        raise MocapError("file is empty", path, line=1)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    if text.startswith("\ufeff"):
        text = text[1:]
    return text.replace("\r\n", "\n").replace("\r", "\n").split("\n")


def parse_float(tok: str, path: Path, line: int, what: str) -> float:
    """``float(tok)`` that must be finite, else a MocapError naming file and line."""
    try:
        v = float(tok)
    except ValueError:
        raise MocapError(f"{what}: {tok!r} is not a number", path, line=line) from None
    if v != v or v in (float("inf"), float("-inf")):
        raise MocapError(f"{what}: {tok!r} is not a finite number", path, line=line)
    return v
