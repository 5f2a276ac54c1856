"""Images -> a video file, to make a clip of rendered frames for ``python -m pipeline estimate``.

    python -m datagen.cli.video out/ext/images --out out/ext.mp4 [--fps 30]

The images of a folder (PNG/JPEG, sorted by name; all of one size) are written with cv2.VideoWriter
(:func:`datagen.render.video.write_video`): ``.mp4`` as MPEG-4 Part 2 (``mp4v``), ``.avi`` as Motion
JPEG (``MJPG``). Frame k of the video is the k-th image.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from datagen.render.video import CODECS, write_video

#: Image suffixes read from the folder.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


def images_to_video(folder: str | Path, out: str | Path, fps: float = 30.0) -> tuple[Path, int]:
    """Write the folder's images (sorted by name) as a video at ``fps``; (the video, its frame count).

    Raises ValueError naming the folder or the image that is missing, unreadable or of another size.
    """
    folder, out = Path(folder), Path(out)
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES) if folder.is_dir() else []
    if not files:
        raise ValueError(f"{folder}: no images ({', '.join(IMAGE_SUFFIXES)}) in this folder")
    return write_video(files, out, fps)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line (module docstring); exit status 1 with one ``error:`` line on bad input."""
    parser = argparse.ArgumentParser(prog="python -m datagen.cli.video", description=__doc__.split("\n")[0])
    parser.add_argument("folder", type=Path, help="folder of images (e.g. a dataset's images/)")
    parser.add_argument("--out", type=Path, required=True, help=f"video file to write ({', '.join(CODECS)})")
    parser.add_argument("--fps", type=float, default=30.0, help="frames per second (default 30)")
    args = parser.parse_args(argv)
    try:
        path, n = images_to_video(args.folder, args.out, args.fps)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {path}: {n} frames at {args.fps:g} fps")
    return 0


if __name__ == "__main__":
    sys.exit(main())
