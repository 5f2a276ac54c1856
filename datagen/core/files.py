"""Atomic file writes: write a temporary file next to the target, fsync, then rename; and the one JSON reader.

A reader (or a resumed run) never sees a half-written file under the final name:
if the write fails (disk full, permission, interrupt), the temporary file is
removed and the previous content of the target, if any, is untouched.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _umask()  # read once at import: os.umask is process-wide and not thread-safe


def atomic_write(path: str | Path, write: Callable[[Path], None], keep_suffix: bool = True) -> Path:
    """Call ``write(tmp_path)`` and move the result to ``path`` atomically.

    ``write`` must create ``tmp_path`` (e.g. ``cv2.imwrite``). The temporary file is hidden
    (``.STEM.RANDOM.tmp.SUFFIX``) and, with ``keep_suffix``, keeps the target's suffix so that
    writers that choose a format by extension work; without it (``.STEM.RANDOM.tmp``) no glob
    for the target's extension can pick up a half-written file. After the rename the folder is
    fsynced too, so the new name survives a power loss.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = f".tmp{path.suffix}" if keep_suffix else ".tmp"
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        write(tmp)
        if not tmp.exists() or tmp.stat().st_size == 0:
            raise OSError(f"{path}: writer produced no data")
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600 files; use the usual mode
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        if exc.errno is None and _disk_full(path.parent):
            # writers such as cv2.imwrite report a full disk only as "nothing written"
            raise OSError(errno.ENOSPC, f"{path}: no space left on the device ({exc})") from exc
        raise
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    return path


def _disk_full(folder: Path, reserve: int = 64 * 1024) -> bool:
    try:
        return shutil.disk_usage(folder).free < reserve
    except OSError:  # pragma: no cover
        return False


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # pragma: no cover - e.g. platforms without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return atomic_write(path, lambda tmp: tmp.write_bytes(data), keep_suffix=False)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, obj: Any, indent: int | None = 1) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically (NaN/Infinity are refused)."""
    return atomic_write_text(path, json.dumps(obj, indent=indent, allow_nan=False) + "\n")


def load_json(path: str | Path, on_error: Callable[[str, Path, Exception], None] | None = None, *,
              object_pairs_hook: Callable[[list[tuple[str, Any]]], Any] | None = None) -> Any:
    """The parsed JSON file ``path`` (UTF-8): the one JSON file reader.

    On a failure ``on_error(kind, path, exc)`` is called inside the ``except`` block, with ``kind``
    "missing" (FileNotFoundError), "unreadable" (another OSError or UnicodeDecodeError) or
    "invalid" (json.JSONDecodeError); it raises the caller's own error (with the caller's
    message and chaining). When it returns, or without ``on_error``, the original exception
    propagates. ``object_pairs_hook`` goes to :func:`json.loads`.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        if on_error is not None:
            on_error("missing", path, exc)
        raise
    except (OSError, UnicodeDecodeError) as exc:
        if on_error is not None:
            on_error("unreadable", path, exc)
        raise
    try:
        return json.loads(text, object_pairs_hook=object_pairs_hook)
    except json.JSONDecodeError as exc:
        if on_error is not None:
            on_error("invalid", path, exc)
        raise


def read_json(path: str | Path, error: type[Exception] = ValueError, what: str = "JSON") -> Any:
    """The parsed JSON file ``path``; a missing or unreadable file raises ``error`` naming it.

    ``what`` says what the file should be in the message ("JSON camera spec", ...).
    """

    def fail(kind: str, path: Path, exc: Exception) -> None:
        if kind == "missing":
            raise error(f"{path}: file not found") from None
        raise error(f"{path}: not readable {what} ({exc})") from None

    return load_json(path, fail)
