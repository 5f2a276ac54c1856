"""The skeleton drawer: joints and bones on an image, sub-pixel (cv2 fixed point), coloured by side."""

from __future__ import annotations

import cv2
import numpy as np


def _colour(name: str) -> tuple[int, int, int]:
    if name.startswith(("l_", "Left")):
        return (255, 170, 60)  # BGR: blue-ish for the left side
    if name.startswith(("r_", "Right")):
        return (60, 90, 255)  # red-ish for the right side
    return (90, 230, 90)


def draw_skeleton(canvas: np.ndarray, uv: np.ndarray, ok: np.ndarray, names: list[str],
                  parents: list[int], colour: tuple[int, int, int] | None = None, thickness: int = 2,
                  radius: float = 3.0) -> None:
    """Draw bones and joints (pixels, OpenCV convention) on ``canvas`` in place.

    ``colour`` (BGR): one colour for everything (default: by side, from the joint names);
    ``thickness``: bone width in pixels; ``radius``: joint dots in pixels (0: none).
    """
    shift = 4  # sub-pixel drawing: cv2 takes fixed-point coordinates with 4 fractional bits
    uv = np.asarray(uv, dtype=np.float64)
    ok = np.asarray(ok, dtype=bool) & np.isfinite(uv).all(axis=1) & (np.abs(np.nan_to_num(uv)) < 1e5).all(axis=1)
    pts = np.round(np.nan_to_num(uv) * (1 << shift)).astype(np.int64)
    for j, p in enumerate(parents):
        if p >= 0 and ok[j] and ok[p]:
            cv2.line(canvas, tuple(map(int, pts[p])), tuple(map(int, pts[j])), colour or _colour(names[j]),
                     thickness, cv2.LINE_AA, shift)
    if radius > 0:
        for j in np.flatnonzero(ok):
            cv2.circle(canvas, tuple(map(int, pts[j])), round(radius * (1 << shift)), colour or _colour(names[j]),
                       -1, cv2.LINE_AA, shift)
