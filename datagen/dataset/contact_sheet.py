"""Contact sheet of a dataset: images with their 2D joints, bones, mask outline and a caption.

    python -m datagen.contact_sheet OUT --out sheet.png [--n 16] [--cols 4] [--tile 256]

Each tile shows one sample: the image (scaled to the tile, aspect kept), the labelled 2D joints
coloured by visibility (2 visible: filled green; 1 occluded: hollow orange; 0 outside the
image: not drawn), the bones between joints that are both drawn (canonical parents, matched by
joint name), the face keypoints (nose, eyes, ears; label_version 2) as smaller dots with the same
colours and no bones, the outline of the person mask (white) and, under the image, a caption: sample id,
camera model and rig; k1/k2 for a fisheye (f and the horizontal field of view for a pinhole);
clip and frame. Samples are spread evenly over the dataset's ids.

Pixels follow the OpenCV convention; scaling by s maps u to (u + 0.5) s - 0.5.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from datagen.core.files import atomic_write
from datagen.dataset.layout import DatasetError, label_path, relative_to_root
from datagen.dataset.reader import existing_ids, read_image, read_label, read_mask
from datagen.mocap import canonical_joints, canonical_parents
from datagen.render.draw import draw_skeleton, parents_by_name

#: Caption lines under each image.
CAPTION_LINES = 3
_VISIBLE_BGR = (60, 220, 60)
_OCCLUDED_BGR = (0, 160, 255)
_BONE_BGR = (255, 200, 80)
_OUTLINE_BGR = (255, 255, 255)
_CAPTION_BG = (30, 30, 30)
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def _font_scale(tile_w: int) -> float:
    return max(0.3, 0.36 * tile_w / 256)


def caption_height(tile_w: int) -> int:
    """Height in pixels of the caption strip under a tile ``tile_w`` pixels wide."""
    (_, h), base = cv2.getTextSize("Ag", _FONT, _font_scale(tile_w), 1)
    return CAPTION_LINES * (h + base + 3) + 4


def caption(label: dict[str, Any]) -> list[str]:
    """The caption lines of one label: id/model/rig, lens parameters, clip/frame."""
    cam = label["camera"]
    model = cam.get("model", "?")
    line1 = f"{label['id']} {model} {cam.get('rig', '')}".rstrip()
    if model == "pinhole":
        width = label.get("width") or cam.get("width") or 0
        hfov = math.degrees(2 * math.atan2(width / 2, cam["fx"])) if width else float("nan")
        line2 = f"f={cam['fx']:.1f}px hfov={hfov:.1f}deg"
    else:
        k = [*(cam.get("k") or []), 0.0, 0.0][:2]
        line2 = f"k1={k[0]:+.4f} k2={k[1]:+.4f} f={cam['fx']:.1f}"
    motion = label.get("motion") or {}
    source = str(motion.get("source", "?"))
    line3 = f"{Path(source).name} frame {motion.get('frame', '?')}"
    return [line1, line2, line3]


def draw_tile(label: dict[str, Any], rgb: np.ndarray, mask: np.ndarray | None, tile_w: int,
              tile_h: int) -> np.ndarray:
    """One tile (BGR uint8, ``tile_h + caption_height(tile_w)`` x ``tile_w``) for a sample."""
    H, W = rgb.shape[:2]
    s = min(tile_w / W, tile_h / H)
    w, h = max(1, round(W * s)), max(1, round(H * s))
    tile = np.zeros((tile_h + caption_height(tile_w), tile_w, 3), np.uint8)
    tile[tile_h:] = _CAPTION_BG
    x0, y0 = (tile_w - w) // 2, (tile_h - h) // 2
    img = cv2.resize(np.ascontiguousarray(rgb[:, :, ::-1]), (w, h), interpolation=cv2.INTER_AREA if s < 1
                     else cv2.INTER_LINEAR)
    if mask is not None:
        m = cv2.resize((mask > 0).astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
        contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(img, contours, -1, _OUTLINE_BGR, 1, cv2.LINE_AA)
    names = label["joint_names"]
    vis = np.asarray(label["visibility"])
    uv = (np.asarray(label["joints_2d"], dtype=np.float64) + 0.5) * s - 0.5
    draw_skeleton(img, uv, vis > 0, names, parents_by_name(names, canonical_joints(), canonical_parents()),
                  colour=_BONE_BGR, thickness=1, radius=max(2.0, tile_w / 90),
                  joint_colours=[_VISIBLE_BGR if v == 2 else _OCCLUDED_BGR for v in vis], hollow=vis == 1)
    face = list(label.get("keypoint_names") or [])
    if face:
        fvis = np.asarray(label["keypoint_visibility"])
        fuv = (np.asarray(label["keypoints_2d"], dtype=np.float64) + 0.5) * s - 0.5
        draw_skeleton(img, fuv, fvis > 0, face, [-1] * len(face), radius=max(1.2, tile_w / 160),
                      joint_colours=[_VISIBLE_BGR if v == 2 else _OCCLUDED_BGR for v in fvis], hollow=fvis == 1)
    tile[y0:y0 + h, x0:x0 + w] = img
    scale = _font_scale(tile_w)
    (_, th), base = cv2.getTextSize("Ag", _FONT, scale, 1)
    y = tile_h + 2
    for line in caption(label):
        y += th + base + 3
        cv2.putText(tile, line, (3, y - base), _FONT, scale, (235, 235, 235), 1, cv2.LINE_AA)
    return tile


def select_ids(ids: Sequence[str], n: int) -> list[str]:
    """``n`` ids spread evenly over ``ids`` (all of them when there are at most ``n``)."""
    if n <= 0:
        raise ValueError(f"n={n} must be positive")
    if len(ids) <= n:
        return list(ids)
    picks = np.unique(np.round(np.linspace(0, len(ids) - 1, n)).astype(int))
    return [ids[i] for i in picks]


def render_contact_sheet(out_dir: str | Path, n: int = 16, cols: int = 4, tile: int | None = None) -> np.ndarray:
    """The contact sheet (BGR uint8) of up to ``n`` samples of dataset ``out_dir``.

    ``tile``: tile width in pixels (default: the widest selected image); tiles have the
    aspect of the largest selected image plus a caption strip. The sheet has
    ``min(cols, k)`` columns and ``ceil(k / that)`` rows for k selected samples.
    """
    out = Path(out_dir)
    ids = select_ids(existing_ids(out), n)
    if not ids:
        raise DatasetError("no labels: nothing to draw", out / "labels")
    samples = []
    for sid in ids:
        label = read_label(label_path(out, sid))
        rgb = read_image(relative_to_root(out, label["image"]))
        mask_file = relative_to_root(out, label["mask"])
        samples.append((label, rgb, read_mask(mask_file) if mask_file.is_file() else None))
    max_w = max(s[1].shape[1] for s in samples)
    max_h = max(s[1].shape[0] for s in samples)
    tile_w = int(tile) if tile else max_w
    tile_h = max(1, round(max_h * tile_w / max_w))
    ncols = max(1, min(cols, len(samples)))
    nrows = math.ceil(len(samples) / ncols)
    cell_h = tile_h + caption_height(tile_w)
    sheet = np.full((nrows * cell_h, ncols * tile_w, 3), 64, np.uint8)
    for k, (label, rgb, mask) in enumerate(samples):
        r, c = divmod(k, ncols)
        sheet[r * cell_h:(r + 1) * cell_h, c * tile_w:(c + 1) * tile_w] = draw_tile(label, rgb, mask, tile_w, tile_h)
    for c in range(1, ncols):  # thin separators
        sheet[:, c * tile_w] = 0
    for r in range(1, nrows):
        sheet[r * cell_h] = 0
    return sheet


def contact_sheet(out_dir: str | Path, dest_png: str | Path, n: int = 16, cols: int = 4,
                  tile: int | None = None) -> Path:
    """Write the contact sheet of dataset ``out_dir`` to ``dest_png`` (atomically); see :func:`render_contact_sheet`."""
    sheet = render_contact_sheet(out_dir, n, cols, tile)

    def write(tmp: Path) -> None:
        if not cv2.imwrite(str(tmp), sheet):
            raise OSError(f"{dest_png}: cv2.imwrite failed")

    return atomic_write(dest_png, write)
