"""The data-set manifest: one entry per file of the data directory, pinned by commit and checksum.

``datagen/core/data/manifest.json`` is generated from the data directory's ``SOURCES.md`` by
``scripts/make_data_manifest.py`` and committed. Each entry names the file (``path``, relative
to the data directory), its ``group`` (the first path component: ``mocap``, ``bodies``, ...),
``size`` in bytes, ``sha256_16`` (the first 16 hex digits of its sha256), and where it comes
from: ``repo`` (GitHub owner/name), ``commit`` and ``source_path``, with its ``licence``. The
top-level ``url_template`` turns an entry into its pinned download URL.

Everything here is stdlib only (no numpy, no bpy) and never executes manifest content.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path, PurePosixPath, PureWindowsPath
from urllib.parse import quote

from datagen.core.files import load_json

#: The committed manifest.
MANIFEST_PATH = Path(__file__).resolve().parent / "manifest.json"

#: Raw GitHub URL of a file at a commit.
URL_TEMPLATE = "https://raw.githubusercontent.com/{repo}/{commit}/{source_path}"

#: Manifest format version.
FORMAT = 1

#: Folder under the destination that holds unfinished downloads.
PARTIAL_DIR = ".partial"

#: Entry keys, in the order they are written.
ENTRY_KEYS = ("path", "group", "size", "sha256_16", "repo", "commit", "source_path", "licence")

_SHA16 = re.compile(r"^[0-9a-f]{16}$")
_COMMIT = re.compile(r"^[0-9a-f]{40}$")
_REPO = re.compile(r"^[A-Za-z0-9_.-]+/[A-Za-z0-9_.-]+$")


class ManifestError(ValueError):
    """A manifest (or one of its entries) is malformed or unsafe."""


@dataclass(frozen=True)
class Entry:
    """One file of the data set."""

    path: str
    group: str
    size: int
    sha256_16: str
    repo: str
    commit: str
    source_path: str
    licence: str

    def url(self, url_template: str = URL_TEMPLATE, mirror: str | None = None) -> str:
        """Download URL: ``mirror/<path>`` if a mirror is given, else the pinned source URL."""
        if mirror is not None:
            return mirror.rstrip("/") + "/" + quote(self.path, safe="/")
        return url_template.format(repo=self.repo, commit=self.commit, source_path=quote(self.source_path, safe="/"))


@dataclass(frozen=True)
class Manifest:
    """A parsed manifest: the URL template and the entries, sorted by path."""

    url_template: str
    entries: tuple[Entry, ...]

    @property
    def groups(self) -> list[str]:
        """The group names, sorted."""
        return sorted({e.group for e in self.entries})

    @property
    def total_bytes(self) -> int:
        """Sum of the entries' sizes."""
        return sum(e.size for e in self.entries)


def check_relpath(path: str, what: str = "path") -> str:
    """Return ``path`` if it is a safe relative POSIX path, else raise :class:`ManifestError`.

    Refused: empty, absolute (POSIX or Windows, drive letters included), backslashes, NUL,
    empty / ``.`` / ``..`` components, and paths inside the ``.partial`` download folder.
    """
    if not isinstance(path, str) or not path:
        raise ManifestError(f"{what} {path!r}: must be a non-empty string")
    if "\\" in path or "\0" in path:
        raise ManifestError(f"{what} {path!r}: backslashes and NUL are not allowed")
    if PurePosixPath(path).is_absolute() or PureWindowsPath(path).is_absolute() or PureWindowsPath(path).drive:
        raise ManifestError(f"{what} {path!r}: absolute paths are not allowed")
    parts = path.split("/")
    if any(p in ("", ".", "..") for p in parts):
        raise ManifestError(f"{what} {path!r}: empty, '.' and '..' components are not allowed")
    if parts[0] == PARTIAL_DIR:
        raise ManifestError(f"{what} {path!r}: {PARTIAL_DIR}/ is reserved for unfinished downloads")
    return path


def group_of(path: str) -> str:
    """The group of a data-dir-relative path: its first component."""
    return path.split("/", 1)[0]


def entry_from_dict(raw: object, where: str = "entry") -> Entry:
    """Validate one raw manifest entry and build an :class:`Entry` (:class:`ManifestError` naming ``where``)."""
    if not isinstance(raw, dict):
        raise ManifestError(f"{where}: expected an object, got {type(raw).__name__}")
    missing = [k for k in ENTRY_KEYS if k not in raw]
    if missing:
        raise ManifestError(f"{where}: missing key(s) {', '.join(missing)}")
    path = check_relpath(raw["path"], f"{where}: path")
    check_relpath(raw["source_path"], f"{where}: source_path")
    size = raw["size"]
    if not isinstance(size, int) or isinstance(size, bool) or size < 0:
        raise ManifestError(f"{where} ({path}): size {size!r} is not a non-negative integer")
    if not isinstance(raw["sha256_16"], str) or not _SHA16.match(raw["sha256_16"]):
        raise ManifestError(f"{where} ({path}): sha256_16 {raw['sha256_16']!r} is not 16 lowercase hex digits")
    if not isinstance(raw["commit"], str) or not _COMMIT.match(raw["commit"]):
        raise ManifestError(f"{where} ({path}): commit {raw['commit']!r} is not 40 lowercase hex digits")
    if not isinstance(raw["repo"], str) or not _REPO.match(raw["repo"]):
        raise ManifestError(f"{where} ({path}): repo {raw['repo']!r} is not a GitHub owner/name")
    if raw["group"] != group_of(path):
        raise ManifestError(f"{where} ({path}): group {raw['group']!r} is not the first path component")
    if not isinstance(raw["licence"], str):
        raise ManifestError(f"{where} ({path}): licence must be a string")
    return Entry(**{k: raw[k] for k in ENTRY_KEYS})


def parse_manifest(raw: object, where: str = "manifest") -> Manifest:
    """Validate a decoded manifest.json object (duplicate paths are refused)."""
    if not isinstance(raw, dict) or not isinstance(raw.get("files"), list):
        raise ManifestError(f"{where}: expected an object with a 'files' list")
    template = raw.get("url_template", URL_TEMPLATE)
    if not isinstance(template, str) or not template.startswith("https://"):
        raise ManifestError(f"{where}: url_template {template!r} must be an https:// URL template")
    entries = [entry_from_dict(e, f"{where}: files[{i}]") for i, e in enumerate(raw["files"])]
    seen: set[str] = set()
    for e in entries:
        if e.path in seen:
            raise ManifestError(f"{where}: {e.path} is listed twice")
        seen.add(e.path)
    return Manifest(template, tuple(sorted(entries, key=lambda e: e.path)))


def load_manifest(path: str | Path | None = None) -> Manifest:
    """Read and validate a manifest file (default: the committed ``datagen/core/data/manifest.json``)."""
    path = Path(path) if path is not None else MANIFEST_PATH

    def fail(kind: str, _path: Path, exc: Exception) -> None:
        if kind == "missing":
            raise ManifestError(f"{path}: manifest not found") from exc
        if kind == "invalid":
            raise ManifestError(f"{path}: not valid JSON ({exc})") from exc

    raw = load_json(path, fail)
    return parse_manifest(raw, str(path))


def as_manifest(source: Manifest | Sequence[Entry] | str | Path | None) -> Manifest:
    """A :class:`Manifest` from a manifest, a list of entries, a manifest file path or None (the committed one)."""
    if isinstance(source, Manifest):
        return source
    if source is None or isinstance(source, (str, Path)):
        return load_manifest(source)
    entries = [entry_from_dict(asdict(e), f"entry {i}") if isinstance(e, Entry) else entry_from_dict(e, f"entry {i}")
               for i, e in enumerate(source)]
    return Manifest(URL_TEMPLATE, tuple(sorted(entries, key=lambda e: e.path)))


def parse_only(values: Iterable[str] | None) -> list[str]:
    """Flatten repeatable / comma-separated ``--only`` values into a list of selectors."""
    out: list[str] = []
    for value in values or ():
        out.extend(v.strip().strip("/") for v in value.split(",") if v.strip().strip("/"))
    return out


def select(entries: Iterable[Entry], only: Sequence[str] | None) -> list[Entry]:
    """Entries whose group, or path prefix (``images/mpii``), is one of ``only``; all if ``only`` is empty.

    A selector that matches nothing raises :class:`ValueError` listing the groups.
    """
    entries = list(entries)
    if not only:
        return entries
    chosen: list[Entry] = []
    for sel in only:
        hits = [e for e in entries if e.group == sel or e.path == sel or e.path.startswith(sel + "/")]
        if not hits:
            groups = ", ".join(sorted({e.group for e in entries}))
            raise ValueError(f"--only {sel!r} matches no file of the manifest (groups: {groups}; "
                             "a path prefix such as images/mpii also works)")
        chosen.extend(hits)
    unique = {e.path: e for e in chosen}
    return [unique[p] for p in sorted(unique)]


def sha256_16(path: Path, chunk: int = 1 << 20) -> str:
    """First 16 hex digits of the sha256 of a file."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()[:16]


def check_file(root: Path, entry: Entry, checksum: bool = True) -> str | None:
    """None if ``root/entry.path`` is a file with the entry's size (and checksum), else what is wrong."""
    path = root / entry.path
    if not path.is_file():
        return "missing"
    size = path.stat().st_size
    if size != entry.size:
        return f"size {size} bytes, expected {entry.size}"
    if checksum:
        got = sha256_16(path)
        if got != entry.sha256_16:
            return f"sha256 {got}..., expected {entry.sha256_16}..."
    return None


def verify(root: str | Path, entries: Iterable[Entry], checksum: bool = True) -> list[tuple[Entry, str]]:
    """Every entry not in place under ``root`` with its size (and checksum), with the reason."""
    root = Path(root)
    problems = []
    for entry in entries:
        why = check_file(root, entry, checksum)
        if why is not None:
            problems.append((entry, why))
    return problems


def dumps_manifest(entries: Iterable[Entry], url_template: str = URL_TEMPLATE, source: str = "SOURCES.md") -> str:
    """Serialize a manifest deterministically: sorted by path, one entry per line."""
    entries = sorted(entries, key=lambda e: e.path)
    groups: dict[str, dict[str, int]] = {}
    for e in entries:
        g = groups.setdefault(e.group, {"files": 0, "bytes": 0})
        g["files"] += 1
        g["bytes"] += e.size
    head = {
        "format": FORMAT,
        "generated_from": source,
        "generator": "scripts/make_data_manifest.py",
        "url_template": url_template,
        "total_files": len(entries),
        "total_bytes": sum(e.size for e in entries),
        "groups": {k: groups[k] for k in sorted(groups)},
    }
    lines = ["{"]
    lines += [f"  {json.dumps(k)}: {json.dumps(v, ensure_ascii=False)}," for k, v in head.items()]
    lines.append('  "files": [')
    rows = [json.dumps({k: getattr(e, k) for k in ENTRY_KEYS}, ensure_ascii=False) for e in entries]
    lines += [f"    {row}," for row in rows[:-1]] + ([f"    {rows[-1]}"] if rows else [])
    lines += ["  ]", "}"]
    return "\n".join(lines) + "\n"
