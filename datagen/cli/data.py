"""``python -m datagen.data``: fetch, locate and verify the PoseSynth data set.

    python -m datagen.data fetch [--dest DIR] [--only GROUP ...] [--mirror URL] [--jobs N]
    python -m datagen.data where
    python -m datagen.data verify [--dir DIR] [--only GROUP ...] [--quick]

Exit status: 0 all good, 1 some files failed / are missing or wrong, 2 bad arguments
(or a malformed manifest), 130 interrupted (rerun ``fetch`` to resume).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from datagen.core.data.fetch import MIRROR_ENV, fetch, resolve_dest, resolve_mirror
from datagen.core.data.manifest import (
    MANIFEST_PATH,
    Entry,
    Manifest,
    ManifestError,
    load_manifest,
    parse_only,
    select,
    verify,
)
from datagen.core.data.progress import MIB
from datagen.core.paths import DATA_DIR_ENV, FETCH_COMMAND, data_dir, data_dir_origin

ORIGINS = {
    "env": f"${DATA_DIR_ENV}",
    "shared": "../shared/data next to the repository (development copy)",
    "xdg": "the per-user data folder ($XDG_DATA_HOME/posesynth/data)",
}


def _add_selection(p: argparse.ArgumentParser) -> None:
    p.add_argument("--only", action="extend", nargs="+", default=[], metavar="GROUP",
                   help="groups (mocap, bodies, images, fisheye) or path prefixes (images/mpii); "
                        "repeatable or comma-separated (default: everything)")
    p.add_argument("--manifest", type=Path, default=None,
                   help=f"manifest file (default: the committed {MANIFEST_PATH.name})")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m datagen.data``."""
    parser = argparse.ArgumentParser(prog="python -m datagen.data",
                                     description="Fetch, locate and verify the PoseSynth data set.")
    sub = parser.add_subparsers(dest="command", required=True)
    f = sub.add_parser("fetch", help="download the data set (resumable; checked by size and sha256)")
    f.add_argument("--dest", type=Path, default=None,
                   help=f"destination (default: ${DATA_DIR_ENV}, else $XDG_DATA_HOME/posesynth/data)")
    _add_selection(f)
    f.add_argument("--mirror", default=None,
                   help=f"fetch URL/<path> instead of the pinned GitHub URLs (default ${MIRROR_ENV}); "
                        "http(s)://, file:// or a folder")
    f.add_argument("--jobs", type=int, default=4, help="parallel downloads (default 4)")
    f.add_argument("--retries", type=int, default=3, help="retries per file after a network error (default 3)")
    f.add_argument("--timeout", type=float, default=60.0, help="socket timeout in seconds (default 60)")
    f.add_argument("--quiet", action="store_true", help="no progress output (failures are still listed)")
    sub.add_parser("where", help="print the data directory in use and whether it is complete")
    v = sub.add_parser("verify", help="check sizes and checksums of a data directory against the manifest")
    v.add_argument("--dir", type=Path, default=None, help="data directory (default: the one in use)")
    _add_selection(v)
    v.add_argument("--quick", action="store_true", help="sizes only, no checksums")
    return parser


def _load(path: Path | None, only: Sequence[str]) -> tuple[Manifest, list[Entry]]:
    manifest = load_manifest(path)
    return manifest, select(manifest.entries, parse_only(only))


def _cmd_fetch(args: argparse.Namespace) -> int:
    if args.jobs < 1 or args.retries < 0 or args.timeout <= 0:
        print("error: --jobs must be >= 1, --retries >= 0 and --timeout > 0", file=sys.stderr)
        return 2
    manifest, entries = _load(args.manifest, args.only)
    mirror = resolve_mirror(args.mirror)
    dest = resolve_dest(args.dest)
    print(f"fetching {len(entries)} files ({sum(e.size for e in entries) / MIB:.1f} MiB) into {dest}",
          file=sys.stderr)
    report = fetch(Manifest(manifest.url_template, tuple(entries)), dest,
                   mirror=mirror, jobs=args.jobs, retries=args.retries, timeout=args.timeout,
                   quiet=args.quiet)
    print(f"fetched {len(report.fetched)} files ({report.bytes_downloaded / MIB:.1f} MiB downloaded), "
          f"{len(report.skipped)} already in place, {len(report.failed)} failed: {dest}")
    if report.failed:
        print(f"error: {len(report.failed)} of {len(entries)} files failed (nothing was put in place for them):",
              file=sys.stderr)
        for failure in report.failed:
            print(f"  {failure}", file=sys.stderr)
        print("rerun the same command to retry; files already in place are skipped", file=sys.stderr)
        return 1
    if dest != data_dir():
        print(f"note: PoseSynth currently reads {data_dir()}; set {DATA_DIR_ENV}={dest} to use this copy")
    return 0


def _cmd_where(args: argparse.Namespace) -> int:
    root, origin = data_dir_origin()
    manifest = load_manifest()
    print(f"data directory: {root}")
    print(f"  chosen from:  {ORIGINS[origin]}")
    print(f"  manifest:     {len(manifest.entries)} files, {manifest.total_bytes / MIB:.1f} MiB")
    problems = verify(root, manifest.entries, checksum=False) if root.is_dir() else None
    if problems is None:
        print(f"  complete:     no - the folder does not exist; run `{FETCH_COMMAND}`")
        return 1
    bad = {e.path for e, _ in problems}
    for group in manifest.groups:
        members = [e for e in manifest.entries if e.group == group]
        ok = sum(e.path not in bad for e in members)
        print(f"  {group + ':':13} {ok}/{len(members)} files")
    if problems:
        command = FETCH_COMMAND + (f" --dest {root}" if origin == "shared" else "")
        print(f"  complete:     no - {len(problems)} files missing or of the wrong size; run `{command}`")
        return 1
    print("  complete:     yes (sizes checked; `python -m datagen.data verify` also checks checksums)")
    return 0


def _cmd_verify(args: argparse.Namespace) -> int:
    _manifest, entries = _load(args.manifest, args.only)
    root = Path(args.dir).expanduser().resolve() if args.dir is not None else data_dir()
    problems = verify(root, entries, checksum=not args.quick)
    for entry, why in problems:
        print(f"  {entry.path}: {why}")
    what = "size" if args.quick else "size and sha256"
    if problems:
        print(f"{root}: {len(problems)} of {len(entries)} files missing or wrong ({what} checked); "
              f"run `{FETCH_COMMAND}` to repair", file=sys.stderr)
        return 1
    print(f"{root}: all {len(entries)} files present, {what} ok")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    commands = {"fetch": _cmd_fetch, "where": _cmd_where, "verify": _cmd_verify}
    try:
        return commands[args.command](args)
    except (ManifestError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: rerun the same command to resume (unfinished files are kept in .partial/)",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
