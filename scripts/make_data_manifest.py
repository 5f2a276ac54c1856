#!/usr/bin/env python3
"""Build ``datagen/core/data/manifest.json`` from the data directory's ``SOURCES.md``.

Usage::

    python scripts/make_data_manifest.py [SOURCES.md] [--out datagen/core/data/manifest.json] [--check]

Every Markdown table of SOURCES.md whose header has the columns ``file``, ``size``,
``source repo``, ``source path``, ``commit``, ``sha256`` and ``licence`` contributes one
manifest entry per row; other tables are ignored. Each row is validated (size an integer,
sha256 16 hex digits, commit 40 hex digits, repo owner/name, safe relative paths, no
duplicate file) and errors name the SOURCES.md line. Files in the data directory (the
folder of SOURCES.md) without a row, and rows whose file is absent there, are printed as
warnings. ``--check`` writes nothing and exits 1 if the output file differs.

Exit status: 0 ok, 1 invalid rows (or ``--check`` found a difference), 2 bad arguments.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import NamedTuple

REPO_ROOT = Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from datagen.core.data.manifest import (  # noqa: E402
    MANIFEST_PATH,
    URL_TEMPLATE,
    Entry,
    ManifestError,
    check_relpath,
    dumps_manifest,
    group_of,
)

#: Default SOURCES.md: the development data directory next to the repository.
DEFAULT_SOURCES = REPO_ROOT.parent / "shared" / "data" / "SOURCES.md"

#: SOURCES.md column -> Entry field.
COLUMNS = {"file": "path", "size": "size", "source repo": "repo", "source path": "source_path",
           "commit": "commit", "sha256": "sha256_16", "licence": "licence"}

_CELL_SPLIT = re.compile(r"(?<!\\)\|")
_SEPARATOR = re.compile(r"^\|?\s*:?-{3,}:?\s*(\|\s*:?-{3,}:?\s*)*\|?\s*$")
_SHA16 = re.compile(r"^[0-9a-f]{16}$")
_COMMIT = re.compile(r"^[0-9a-f]{40}$")
_REPO = re.compile(r"^[A-Za-z0-9_.-]+/[A-Za-z0-9_.-]+$")


class SourcesError(ValueError):
    """SOURCES.md has invalid rows (the message lists every one, with its line number)."""


class Row(NamedTuple):
    """One table row of SOURCES.md that names a file."""

    line: int
    section: str
    entry: Entry


def _cells(line: str) -> list[str]:
    body = line.strip()
    body = body[1:] if body.startswith("|") else body
    body = body[:-1] if body.endswith("|") and not body.endswith("\\|") else body
    return [c.strip().replace("\\|", "|").strip("`").strip() for c in _CELL_SPLIT.split(body)]


def _row_entry(cells: list[str], index: dict[str, int], where: str) -> tuple[Entry | None, list[str]]:
    errors: list[str] = []
    if len(cells) < max(index.values()) + 1:
        return None, [f"{where}: {len(cells)} cells, the header has at least {max(index.values()) + 1}"]
    val = {field: cells[index[col]] for col, field in COLUMNS.items()}
    try:
        check_relpath(val["path"], "file")
    except ManifestError as exc:
        errors.append(f"{where}: {exc}")
    try:
        check_relpath(val["source_path"], "source path")
    except ManifestError as exc:
        errors.append(f"{where}: {exc}")
    if not re.fullmatch(r"[0-9]+", val["size"]):
        errors.append(f"{where}: size {val['size']!r} is not an integer")
    if not _SHA16.match(val["sha256_16"].lower()):
        errors.append(f"{where}: sha256 {val['sha256_16']!r} is not 16 hex digits")
    if not _COMMIT.match(val["commit"].lower()):
        errors.append(f"{where}: commit {val['commit']!r} is not 40 hex digits")
    if not _REPO.match(val["repo"]):
        errors.append(f"{where}: source repo {val['repo']!r} is not a GitHub owner/name")
    if errors:
        return None, errors
    return Entry(path=val["path"], group=group_of(val["path"]), size=int(val["size"]),
                 sha256_16=val["sha256_16"].lower(), repo=val["repo"], commit=val["commit"].lower(),
                 source_path=val["source_path"], licence=val["licence"]), []


def parse_sources(path: Path) -> list[Row]:
    """Every file row of SOURCES.md; :class:`SourcesError` listing all invalid rows (``FILE:LINE: ...``)."""
    rows: list[Row] = []
    errors: list[str] = []
    seen: dict[str, int] = {}
    section = ""
    index: dict[str, int] | None = None
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        where = f"{path}:{number}"
        if line.startswith("#"):
            section, index = line.lstrip("#").strip(), None
            continue
        if not line.lstrip().startswith("|"):
            index = None
            continue
        if _SEPARATOR.match(line.strip()):
            continue
        cells = _cells(line)
        if index is None:  # a header row
            names = [c.lower() for c in cells]
            index = {c: names.index(c) for c in COLUMNS if c in names} if "file" in names else {}
            if index and len(index) != len(COLUMNS):
                errors.append(f"{where}: table header lacks column(s) "
                              f"{', '.join(c for c in COLUMNS if c not in index)}")
                index = {}
            continue
        if not index:
            continue  # a table without file rows
        entry, row_errors = _row_entry(cells, index, where)
        errors.extend(row_errors)
        if entry is None:
            continue
        if entry.path in seen:
            errors.append(f"{where}: {entry.path} already listed on line {seen[entry.path]}")
            continue
        seen[entry.path] = number
        rows.append(Row(number, section, entry))
    if errors:
        raise SourcesError(f"{len(errors)} invalid row(s) in {path}:\n  " + "\n  ".join(errors))
    return rows


def coverage(data_dir: Path, rows: list[Row]) -> tuple[list[str], list[str]]:
    """(files in ``data_dir`` without a row, rows whose file is absent); SOURCES.md itself is not a gap."""
    listed = {r.entry.path for r in rows}
    present = {p.relative_to(data_dir).as_posix() for p in data_dir.rglob("*") if p.is_file()}
    present.discard("SOURCES.md")
    return sorted(present - listed), sorted(listed - present)


def build(sources: Path) -> tuple[str, list[str]]:
    """The manifest text for ``sources`` and the coverage warnings (one line each)."""
    rows = parse_sources(sources)
    unlisted, absent = coverage(sources.parent, rows)
    warnings = [f"file without a SOURCES.md row (not in the manifest): {p}" for p in unlisted]
    warnings += [f"SOURCES.md row whose file is absent from {sources.parent}: {p}" for p in absent]
    return dumps_manifest([r.entry for r in rows], URL_TEMPLATE, "SOURCES.md"), warnings


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="make_data_manifest.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("sources", nargs="?", type=Path, default=DEFAULT_SOURCES,
                        help=f"SOURCES.md (default {DEFAULT_SOURCES})")
    parser.add_argument("--out", type=Path, default=MANIFEST_PATH, help=f"output (default {MANIFEST_PATH})")
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 if --out differs")
    args = parser.parse_args(argv)
    if not args.sources.is_file():
        print(f"error: {args.sources} not found", file=sys.stderr)
        return 2
    try:
        text, warnings = build(args.sources)
    except SourcesError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    if args.check:
        same = args.out.is_file() and args.out.read_text(encoding="utf-8") == text
        print(f"{args.out} is {'up to date' if same else 'OUT OF DATE: rerun scripts/make_data_manifest.py'}")
        return 0 if same else 1
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(args.out.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(args.out)
    n = text.count('"path": ')
    print(f"wrote {args.out} ({n} files)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
