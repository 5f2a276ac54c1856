"""Download the data set: resumable, checked, atomic (stdlib ``urllib`` only).

Each file is streamed to ``DEST/.partial/<path>.part``; an interrupted download resumes with
an HTTP ``Range: bytes=N-`` request (a server that ignores it and answers 200 restarts the
file). A complete ``.part`` is checked against the manifest's size and sha256 prefix and only
then moved into place with ``os.replace``. Files already in place with the right size and
checksum are skipped, so rerunning a killed fetch completes it. A checksum mismatch, a
missing file (HTTP 404) or a network error that outlasts the retries is reported as a
:class:`Failure` naming the file, the URL and why; the other files are still fetched.
"""

from __future__ import annotations

import http.client
import os
import queue
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO
from urllib.error import HTTPError, URLError
from urllib.parse import urlsplit
from urllib.request import Request, build_opener

from datagen.core.data.manifest import PARTIAL_DIR, Entry, Manifest, as_manifest, check_file, select, sha256_16
from datagen.core.data.progress import Progress
from datagen.core.paths import DATA_DIR_ENV, xdg_data_dir

#: Environment variable naming a mirror (``URL/<path>`` is fetched instead of the GitHub URL).
MIRROR_ENV = "POSESYNTH_DATA_MIRROR"

#: Read size of the download loop.
CHUNK = 1 << 16

USER_AGENT = "posesynth-data-fetch/1"


@dataclass(frozen=True)
class Failure:
    """A file that could not be fetched."""

    path: str
    url: str
    reason: str

    def __str__(self) -> str:
        return f"{self.path}: {self.reason} (URL {self.url})"


@dataclass
class FetchReport:
    """What :func:`fetch` did: files fetched, skipped (already in place) and failed."""

    dest: Path
    fetched: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: list[Failure] = field(default_factory=list)
    bytes_downloaded: int = 0

    @property
    def ok(self) -> bool:
        """True when no file failed."""
        return not self.failed


class _RetryError(Exception):
    """A transient error: try again (the .part keeps what arrived)."""


class _FatalError(Exception):
    """An error retrying will not fix."""


class _RangeRefusedError(Exception):
    """The server answered 416 to a Range request."""


class _StoppedError(Exception):
    """The fetch was interrupted."""


@dataclass
class _Settings:
    retries: int
    backoff: float
    timeout: float
    stop: threading.Event
    progress: Progress
    downloaded: list[int] = field(default_factory=lambda: [0])
    lock: threading.Lock = field(default_factory=threading.Lock)


def resolve_dest(dest: str | Path | None = None) -> Path:
    """The fetch destination: ``dest``, else ``$POSESYNTH_DATA_DIR``, else the XDG data directory."""
    if dest is not None:
        return Path(dest).expanduser().resolve()
    env = os.environ.get(DATA_DIR_ENV)
    return Path(env).expanduser().resolve() if env else xdg_data_dir()


def resolve_mirror(mirror: str | None = None) -> str | None:
    """The mirror base URL: ``mirror``, else ``$POSESYNTH_DATA_MIRROR``, else None (the pinned GitHub URLs).

    A plain folder path becomes a ``file://`` URL; only http, https and file URLs are accepted
    (:class:`ValueError` otherwise).
    """
    mirror = mirror if mirror is not None else (os.environ.get(MIRROR_ENV) or None)
    if mirror is None:
        return None
    if "://" not in mirror:
        return Path(mirror).expanduser().resolve().as_uri()
    scheme = urlsplit(mirror).scheme.lower()
    if scheme not in ("http", "https", "file"):
        raise ValueError(f"mirror {mirror!r}: only http://, https:// and file:// URLs (or a folder) are supported")
    return mirror.rstrip("/")


def _open(url: str, offset: int, timeout: float) -> Any:
    headers = {"User-Agent": USER_AGENT}
    if offset:
        headers["Range"] = f"bytes={offset}-"
    try:
        return build_opener().open(Request(url, headers=headers), timeout=timeout)
    except HTTPError as exc:
        exc.close()
        if exc.code == 404:
            raise _FatalError("not found (HTTP 404)") from exc
        if exc.code == 416:
            raise _RangeRefusedError() from exc
        if exc.code in (408, 425, 429) or exc.code >= 500:
            raise _RetryError(f"HTTP {exc.code} {exc.reason}") from exc
        raise _FatalError(f"HTTP {exc.code} {exc.reason}") from exc
    except URLError as exc:
        if isinstance(exc.reason, FileNotFoundError):
            raise _FatalError("not found") from exc
        raise _RetryError(f"network error: {exc.reason}") from exc
    except (OSError, http.client.HTTPException) as exc:
        raise _RetryError(f"network error: {exc!r}") from exc


def _announced_size(headers: Any, partial: bool, offset: int) -> int | None:
    """The full file size the response announces (Content-Range total or offset + Content-Length), if any."""
    if partial:
        total = (headers.get("Content-Range") or "").rpartition("/")[2]
        return int(total) if total.isdigit() else None
    length = headers.get("Content-Length") if headers is not None else None
    return offset + int(length) if length and length.isdigit() else None


def _transfer(url: str, part: Path, offset: int, size: int, s: _Settings) -> None:
    """Append the bytes from ``offset`` on to ``part`` (or rewrite it if the server ignores Range)."""
    resp = _open(url, offset, s.timeout)
    with resp:
        status = getattr(resp, "status", None) or 200  # file:// responses have no status
        if offset and status == 206:
            content_range = resp.headers.get("Content-Range", "")
            if not content_range.startswith(f"bytes {offset}-"):
                part.unlink(missing_ok=True)
                s.progress.add_bytes(-offset)
                raise _RetryError(f"server answered Range bytes={offset}- with Content-Range {content_range!r}")
            mode, written = "ab", offset
        elif status in (200, 206):
            if offset:  # the server ignored the Range header: start the file again
                s.progress.add_bytes(-offset)
            mode, written = "wb", 0
        else:
            raise _FatalError(f"unexpected HTTP status {status}")
        total = _announced_size(resp.headers, mode == "ab", written)
        if total is not None and total != size:
            part.unlink(missing_ok=True)
            s.progress.add_bytes(-written)
            raise _FatalError(f"size mismatch: the server's file has {total} bytes, expected {size}; nothing written")
        read = getattr(resp, "read1", resp.read)  # read1: whatever has arrived, so a stop is seen promptly
        with open(part, mode) as f:
            while written <= size:
                try:
                    chunk = read(CHUNK)
                except (OSError, http.client.HTTPException) as exc:
                    raise _RetryError(f"connection lost after {written} of {size} bytes: {exc!r}") from exc
                if not chunk:
                    break
                if s.stop.is_set():
                    raise _StoppedError()
                f.write(chunk)
                written += len(chunk)
                s.progress.add_bytes(len(chunk))
                with s.lock:
                    s.downloaded[0] += len(chunk)
    if written > size:
        part.unlink(missing_ok=True)
        s.progress.add_bytes(-written)
        raise _FatalError(f"size mismatch: the server sent more than the expected {size} bytes")
    if written < size:
        raise _RetryError(f"connection closed after {written} of {size} bytes")


def _fetch_one(entry: Entry, url: str, dest: Path, s: _Settings) -> str:
    """Fetch one file into place; returns ``"fetched"`` or ``"skipped"``; raises :class:`_FatalError`."""
    if check_file(dest, entry) is None:
        s.progress.add_bytes(entry.size)
        return "skipped"
    part = dest / PARTIAL_DIR / (entry.path + ".part")
    part.parent.mkdir(parents=True, exist_ok=True)
    attempt, restarted, resumed = 0, False, False
    while True:
        have = part.stat().st_size if part.is_file() else 0
        if have > entry.size:
            part.unlink()
            have = 0
        if have:
            s.progress.add_bytes(have)
        resumed = resumed or have > 0
        try:
            if have < entry.size:
                _transfer(url, part, have, entry.size, s)
        except _RetryError as exc:
            s.progress.add_bytes(-(part.stat().st_size if part.is_file() else 0))
            attempt += 1
            if attempt > s.retries:
                raise _FatalError(f"{exc} (gave up after {s.retries} retries)") from exc
            if s.stop.wait(s.backoff * 2 ** (attempt - 1)):
                raise _StoppedError() from exc
            continue
        except _RangeRefusedError as exc:
            s.progress.add_bytes(-have)
            part.unlink(missing_ok=True)
            if restarted:
                raise _FatalError(f"the server refused the range bytes={have}- (HTTP 416)") from exc
            restarted = True
            continue
        got = sha256_16(part)
        if got != entry.sha256_16:
            part.unlink()
            s.progress.add_bytes(-entry.size)
            if resumed and not restarted:  # the resumed bytes may be stale: start once from scratch
                restarted, resumed = True, False
                continue
            raise _FatalError(f"checksum mismatch: expected sha256 {entry.sha256_16}..., got {got}...; nothing written")
        final = dest / entry.path
        final.parent.mkdir(parents=True, exist_ok=True)
        os.replace(part, final)
        return "fetched"


def _worker(todo: queue.SimpleQueue[Entry], done: queue.SimpleQueue[tuple[Entry, str | None, str | None]],
            root: Path, s: _Settings, url_template: str, base: str | None) -> None:
    """Fetch entries from ``todo`` until it is empty (or the fetch stops); put (entry, outcome, error) on ``done``."""
    while not s.stop.is_set():
        try:
            entry = todo.get_nowait()
        except queue.Empty:
            return
        try:
            done.put((entry, _fetch_one(entry, entry.url(url_template, base), root, s), None))
        except _StoppedError:
            return
        except _FatalError as exc:
            done.put((entry, None, str(exc)))
        except OSError as exc:  # writing here failed (disk full, permissions, ...)
            done.put((entry, None, f"local error: {exc}"))
        except Exception as exc:  # never leave the main thread waiting
            done.put((entry, None, f"internal error: {exc!r}"))


def _next_result(done: queue.SimpleQueue[tuple[Entry, str | None, str | None]]) -> tuple[Entry, str | None, str | None]:
    while True:  # short waits keep Ctrl-C responsive
        try:
            return done.get(timeout=0.25)
        except queue.Empty:
            continue


def _remove_empty_dirs(root: Path) -> None:
    if not root.is_dir():
        return
    for folder, _dirs, _files in os.walk(root, topdown=False):  # children before their parents
        try:
            os.rmdir(folder)
        except OSError:
            pass


def fetch(source: Manifest | Sequence[Entry] | str | Path | None = None, dest: str | Path | None = None, *,
          only: Sequence[str] | None = None, mirror: str | None = None, jobs: int = 4, retries: int = 3,
          backoff: float = 1.0, timeout: float = 60.0, stream: TextIO | None = None, bar: bool | None = None,
          quiet: bool = False) -> FetchReport:
    """Fetch the files of a manifest into ``dest`` and return what happened.

    Args:
        source: a :class:`Manifest`, a list of entries, a manifest.json path, or None for the
            committed ``datagen/core/data/manifest.json``.
        dest: destination folder (default :func:`resolve_dest`: ``$POSESYNTH_DATA_DIR`` or the
            XDG data directory).
        only: groups (``mocap``, ``bodies``, ...) or path prefixes to fetch; all if empty.
        mirror: base URL fetched as ``mirror/<path>`` (default ``$POSESYNTH_DATA_MIRROR``, else the
            pinned raw GitHub URLs).
        jobs: parallel downloads.
        retries: retries of a file after a network error (with exponential ``backoff`` seconds).
        timeout: socket timeout in seconds.
        stream, bar, quiet: progress output (default stderr; a bar only on a terminal).

    Raises:
        ManifestError: the manifest is malformed or names an unsafe path.
        ValueError: ``only`` matches nothing, ``jobs`` < 1 or the mirror is not a supported URL.
        KeyboardInterrupt: after stopping the downloads (their ``.part`` files resume next time).
    """
    manifest = as_manifest(source)
    entries = select(manifest.entries, list(only or ()))
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    base = resolve_mirror(mirror)
    root = resolve_dest(dest)
    report = FetchReport(root)
    progress = Progress(sum(e.size for e in entries), len(entries), stream, bar, quiet=quiet)
    s = _Settings(retries, backoff, timeout, threading.Event(), progress)
    root.mkdir(parents=True, exist_ok=True)
    todo: queue.SimpleQueue[Entry] = queue.SimpleQueue()
    for entry in entries:
        todo.put(entry)
    done: queue.SimpleQueue[tuple[Entry, str | None, str | None]] = queue.SimpleQueue()
    workers = [threading.Thread(target=_worker, args=(todo, done, root, s, manifest.url_template, base),
                                name=f"fetch-{i}", daemon=True) for i in range(min(jobs, len(entries)))]
    for w in workers:
        w.start()
    try:
        for _ in entries:
            entry, outcome, error = _next_result(done)
            if error is not None:
                failure = Failure(entry.path, entry.url(manifest.url_template, base), error)
                report.failed.append(failure)
                progress.message(f"FAILED {failure}")
                progress.file_done(failed=True)
                continue
            (report.skipped if outcome == "skipped" else report.fetched).append(entry.path)
            progress.file_done()
    except BaseException:  # Ctrl-C: stop the (daemon) workers; their .part files resume next time
        s.stop.set()
        deadline = time.monotonic() + 2.0
        for w in workers:
            w.join(max(0.0, deadline - time.monotonic()))
        progress.close()
        raise
    for w in workers:
        w.join()
    progress.close()
    _remove_empty_dirs(root / PARTIAL_DIR)
    report.fetched.sort()
    report.skipped.sort()
    report.failed.sort(key=lambda f: f.path)
    report.bytes_downloaded = s.downloaded[0]
    return report
