"""The skeleton drawer: joints and bones on an image, sub-pixel (cv2 fixed point), coloured by side."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np


def _colour(name: str) -> tuple[int, int, int]:
    if name.startswith(("l_", "Left")):
        return (255, 170, 60)  # BGR: blue-ish for the left side
    if name.startswith(("r_", "Right")):
        return (60, 90, 255)  # red-ish for the right side
    return (90, 230, 90)


def draw_skeleton(canvas: np.ndarray, uv: np.ndarray, ok: np.ndarray, names: Sequence[str],
                  parents: Sequence[int], colour: tuple[int, int, int] | None = None, thickness: int = 2,
                  radius: float = 3.0, joint_colours: Sequence[tuple[int, int, int]] | None = None,
                  hollow: Sequence[bool] | np.ndarray | None = None) -> None:
    """Draw bones and joints (pixels, OpenCV convention) on ``canvas`` in place.

    A bone joins joint ``j`` to ``parents[j]`` when both are ``ok`` (and finite); bones first, then
    the joints, each in index order. ``colour`` (BGR): one colour for everything (default: by side,
    from the joint names); ``thickness``: bone width in pixels; ``radius``: joint dots in pixels
    (0: none); ``joint_colours``: a colour per joint for the dots instead; ``hollow``: per joint,
    a 1-pixel ring instead of a filled dot.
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
            dot = joint_colours[j] if joint_colours is not None else colour or _colour(names[j])
            cv2.circle(canvas, tuple(map(int, pts[j])), round(radius * (1 << shift)), dot,
                       1 if hollow is not None and hollow[j] else -1, cv2.LINE_AA, shift)


def parents_by_name(names: Sequence[str], ref_names: Sequence[str], ref_parents: Sequence[int]) -> list[int]:
    """Parent index of each of ``names`` in ``names``: its direct parent in the reference skeleton
    (``ref_names``, ``ref_parents``, e.g. the canonical one), or -1 when that parent is not in ``names``."""
    idx = {n: i for i, n in enumerate(names)}
    ref = {n: i for i, n in enumerate(ref_names)}
    out = []
    for n in names:
        p = ref_parents[ref[n]] if n in ref else -1
        out.append(idx.get(ref_names[p], -1) if p >= 0 else -1)
    return out
