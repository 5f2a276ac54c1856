"""Person crops of estimator A's part detector: boxes, crop affines, crop <-> heatmap cells (numpy + OpenCV only)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:  # annotations only: this module needs numpy and OpenCV, not torch
    from pipeline.selfocc.front_end.part_detector import PartDetectorConfig

#: Padding of a box made from joints, as a fraction of the joints' extent on each side (the
#: joints' bounding box misses the top of the head, the hands and the feet).
JOINT_BOX_PAD = 0.10


# --------------------------------------------------------------------------- crops


def _check_box(box: Sequence[float], what: str = "box") -> tuple[float, float, float, float]:
    if len(box) != 4:
        raise ValueError(f"{what} must be (x0, y0, x1, y1), got {box!r}")
    x0, y0, x1, y1 = (float(v) for v in box)
    if not all(math.isfinite(v) for v in (x0, y0, x1, y1)) or x1 <= x0 or y1 <= y0:
        raise ValueError(f"{what} {(x0, y0, x1, y1)} must be finite with x1 > x0 and y1 > y0 (pixels)")
    return x0, y0, x1, y1


def crop_transform(box: Sequence[float], size: int = 128, margin: float = 0.15, rotation_deg: float = 0.0,
                   flip: bool = False) -> np.ndarray:
    """The 2x3 affine mapping full-image pixels to pixels of a square ``size`` x ``size`` crop.

    The crop is the square of side ``max(w, h) (1 + 2 margin)`` (full-image pixels) centred on
    the box centre ``c``; its outer edges map to the crop's outer edges (-0.5 and size - 0.5),
    so ``c`` maps to the crop centre ((size - 1) / 2, (size - 1) / 2):
    ``p_crop = s R (p - c) + (size - 1) / 2`` with ``s = size / side``. ``rotation_deg`` turns the
    image content by that angle about ``c`` (R = [[cos, -sin], [sin, cos]] in x-right / y-down
    pixel axes: positive angles rotate clockwise on screen); ``flip`` then mirrors the crop
    horizontally (x -> size - 1 - x). Both conventions are OpenCV's (pixel centres at integers),
    so ``cv2.warpAffine(image, M, (size, size))`` (:func:`warp_crop`) samples exactly this map.

    Args:
        box: (x0, y0, x1, y1) full-image pixels (see the module docstring).
        size: crop side in pixels.
        margin: fraction of the longer box side added on each side.
    """
    x0, y0, x1, y1 = _check_box(box)
    if size < 1:
        raise ValueError(f"crop_transform: size={size} must be >= 1")
    side = max(x1 - x0, y1 - y0) * (1.0 + 2.0 * margin)
    s = size / side
    cx, cy = (x0 + x1) / 2.0, (y0 + y1) / 2.0
    a = math.radians(rotation_deg)
    A = s * np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    half = (size - 1) / 2.0
    t = np.array([half, half]) - A @ np.array([cx, cy])
    M = np.concatenate([A, t[:, None]], axis=1)
    if flip:
        M = np.array([[-1.0, 0.0, size - 1.0], [0.0, 1.0, 0.0]]) @ np.vstack([M, [0.0, 0.0, 1.0]])
    return M


def invert_affine(M: np.ndarray) -> np.ndarray:
    """Inverse of a 2x3 affine (crop pixels -> full-image pixels for a :func:`crop_transform`)."""
    M = np.asarray(M, dtype=np.float64)
    if M.shape != (2, 3):
        raise ValueError(f"invert_affine: expected a 2x3 matrix, got {M.shape}")
    Ai = np.linalg.inv(M[:, :2])
    return np.concatenate([Ai, (-Ai @ M[:, 2])[:, None]], axis=1)


def apply_affine(M: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 2x3 affine to (..., 2) points (float64; NaN stays NaN)."""
    M = np.asarray(M, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    return p @ M[:, :2].T + M[:, 2]


def warp_crop(rgb: np.ndarray, M: np.ndarray, size: int = 128) -> np.ndarray:
    """The ``size`` x ``size`` crop of ``rgb`` (H, W, 3) under ``M`` (bilinear; black outside the image)."""
    return cv2.warpAffine(rgb, np.asarray(M, dtype=np.float64), (size, size), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))


def crop_to_cells(points: np.ndarray, config: PartDetectorConfig) -> np.ndarray:
    """Crop pixels (..., 2) -> heatmap cells (the cell-centre convention of ``heatmap_targets``)."""
    return (np.asarray(points, dtype=np.float64) + 0.5) / config.cell_px - 0.5


def cells_to_crop(cells: np.ndarray, config: PartDetectorConfig) -> np.ndarray:
    """Heatmap cells (..., 2) -> crop pixels (inverse of :func:`crop_to_cells`, as ``heatmap_to_pixels``)."""
    return (np.asarray(cells, dtype=np.float64) + 0.5) * config.cell_px - 0.5


def box_from_joints(joints_2d: np.ndarray, visible: np.ndarray | None = None,
                    pad: float = JOINT_BOX_PAD) -> tuple[float, float, float, float]:
    """Bounding box of the (visible) joints (pixels), padded by ``pad`` x its extent on each side.

    The box is at least 8 px wide and tall (a single joint or a line gives a small square).
    Raises ValueError when no joint is given/visible.
    """
    j = np.asarray(joints_2d, dtype=np.float64).reshape(-1, 2)
    ok = np.isfinite(j).all(axis=1)
    if visible is not None:
        ok &= np.asarray(visible).reshape(-1).astype(bool)
    if not ok.any():
        raise ValueError("box_from_joints: no visible joint to make a box from")
    lo, hi = j[ok].min(axis=0), j[ok].max(axis=0)
    ext = np.maximum(hi - lo, 8.0)
    c = (lo + hi) / 2.0
    half = ext * (0.5 + pad)
    return float(c[0] - half[0]), float(c[1] - half[1]), float(c[0] + half[0]), float(c[1] + half[1])


def box_from_coco(bbox: Sequence[float]) -> tuple[float, float, float, float]:
    """COCO ``[x, y, w, h]`` (image corner at (0, 0)) -> (x0, y0, x1, y1) in the OpenCV pixel convention."""
    x, y, w, h = (float(v) for v in bbox)
    return x - 0.5, y - 0.5, x + w - 0.5, y + h - 0.5


def box_from_mpii(center: Sequence[float], scale: float) -> tuple[float, float, float, float]:
    """MPII person ``objpos`` centre (pixels) and ``scale`` (person height / 200 px) -> a square box.

    The box is 200 ``scale`` pixels on a side around the centre (MPII's definition of the scale);
    the crop margin is added by :func:`crop_transform`.
    """
    cx, cy = float(center[0]), float(center[1])
    half = 100.0 * float(scale)
    return cx - half, cy - half, cx + half, cy + half


__all__ = [
    "JOINT_BOX_PAD", "apply_affine", "box_from_coco", "box_from_joints", "box_from_mpii", "cells_to_crop",
    "crop_to_cells", "crop_transform", "invert_affine", "warp_crop"
]
