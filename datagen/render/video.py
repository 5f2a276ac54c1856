"""Image files -> a video file (cv2.VideoWriter): the one video writer of datagen.

``.mp4`` / ``.mov`` as MPEG-4 Part 2 (``mp4v``), ``.avi`` as Motion JPEG (``MJPG``). Frame k of the
video is the k-th image. Used by ``python -m datagen.cli.video`` (a folder of images) and by the
sequence renderer (each sequence's preview, ``OUT/sequences/SEQID.mp4``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2

#: FourCC per video suffix.
CODECS = {".mp4": "mp4v", ".avi": "MJPG", ".mov": "mp4v"}


def write_video(files: Sequence[str | Path], out: str | Path, fps: float = 30.0) -> tuple[Path, int]:
    """Write the image ``files`` (in this order, all of one size) as a video at ``fps`` frames per second;
    returns (the video, its frame count).

    Raises ValueError naming the image that is unreadable or of another size, or a bad suffix of ``out``.
    """
    out = Path(out)
    codec = CODECS.get(out.suffix.lower())
    if codec is None:
        raise ValueError(f"--out {out}: the suffix must be one of {', '.join(CODECS)}")
    if not files:
        raise ValueError(f"{out}: no images to write")
    out.parent.mkdir(parents=True, exist_ok=True)
    writer = None
    try:
        for p in files:
            bgr = cv2.imread(str(p), cv2.IMREAD_COLOR)
            if bgr is None:
                raise ValueError(f"{p}: not a readable image")
            if writer is None:
                size = (bgr.shape[1], bgr.shape[0])
                writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*codec), float(fps), size)
                if not writer.isOpened():
                    raise ValueError(f"--out {out}: cv2.VideoWriter cannot write it")
            elif (bgr.shape[1], bgr.shape[0]) != size:
                raise ValueError(f"{p}: is {bgr.shape[1]}x{bgr.shape[0]}, the first image {size[0]}x{size[1]}")
            writer.write(bgr)
    finally:
        if writer is not None:
            writer.release()
    return out, len(files)
