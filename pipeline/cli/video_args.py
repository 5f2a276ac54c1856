"""The `estimate` options both estimators share for many inputs (folders, globs, videos: pipeline.common.video)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from pipeline.common.temporal import DEFAULT_POLYORDER, DEFAULT_WINDOW
from pipeline.common.video import SequenceOptions

#: Help of ``--image`` (both estimators).
IMAGE_HELP = ("input: an image (PNG/JPEG; a relative path not found here is looked up in the data directory), "
              "a folder or glob of images (one estimate file each into the --out folder), or a video / "
              "image-sequence pattern such as frames/%%04d.png (one sequence file)")


def add_video_arguments(p: argparse.ArgumentParser, batch_size: int) -> None:
    """Add ``--batch-size``, ``--smooth-window``, ``--smooth-order``, ``--fps``, ``--no-progress``."""
    g = p.add_argument_group("folders and videos")
    g.add_argument("--batch-size", type=int, default=batch_size, help="frames per batch (default %(default)s)")
    g.add_argument("--smooth-window", type=int, default=DEFAULT_WINDOW,
                   help="videos: Savitzky-Golay window in frames (odd; 0 = no smoothing; default %(default)s); "
                        "the raw joints are kept next to the smoothed ones")
    g.add_argument("--smooth-order", type=int, default=DEFAULT_POLYORDER,
                   help="videos: polynomial degree of the smoothing (default %(default)s)")
    g.add_argument("--fps", type=float, default=None,
                   help="frames per second (default: the video's; 30 for an image-sequence pattern)")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")


def sequence_options(args: argparse.Namespace) -> SequenceOptions:
    """The :class:`SequenceOptions` of parsed arguments (ValueError for impossible ones)."""
    w, o = int(args.smooth_window), int(args.smooth_order)
    if w > 1 and (w % 2 == 0 or o < 0 or o >= w):
        raise ValueError(f"--smooth-window {w} --smooth-order {o}: the window must be odd and larger than the order")
    if args.batch_size < 1:
        raise ValueError(f"--batch-size {args.batch_size}: must be at least 1")
    return SequenceOptions(batch_size=int(args.batch_size), window=w, polyorder=o, progress=not args.no_progress,
                           fps=args.fps)


def report_images(written: int, skipped: int, errors: list[str], out: Any) -> int:
    """Print the outcome of a folder / glob run; exit code 0, or 2 when an image failed (the rest are kept)."""
    for e in errors:
        print(f"error: {e}", file=sys.stderr)
    print(f"wrote {written} estimate files into {out}" + (f" ({skipped} already there, skipped)" if skipped else "")
          + (f"; {len(errors)} images failed" if errors else ""))
    return 2 if errors else 0


def report_sequence(seq: dict[str, Any], out: Any) -> int:
    """Print the outcome of a video run (frames per status); exit code 0."""
    counts = ", ".join(f"{v} {k}" for k, v in seq["counts"].items() if v)
    print(f"wrote {out}: {seq['frame_count']} frames ({counts}) at {seq['fps']:g} fps")
    return 0
