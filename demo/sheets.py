"""Demo step 5: ``estimates_sheet.png``, a tile per (image, estimator) with the label's and the estimate's skeletons."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from datagen.render.draw import draw_skeleton
from demo.estimates import ESTIMATOR_NAMES, EstimateRecord
from demo.geometry import TILE

#: Estimates sheet: caption lines under each tile.
SHEET_CAPTION_LINES = 4
_GT_BGR = (240, 240, 240)
_EST_BGR = (40, 40, 255)


def _fit(rgb: np.ndarray, tile: int) -> tuple[np.ndarray, float, int, int]:
    """``rgb`` scaled into a tile x tile BGR square (aspect kept, centred): (tile, scale, x0, y0)."""
    H, W = rgb.shape[:2]
    s = min(tile / W, tile / H)
    w, h = max(1, round(W * s)), max(1, round(H * s))
    canvas = np.full((tile, tile, 3), 20, np.uint8)
    x0, y0 = (tile - w) // 2, (tile - h) // 2
    canvas[y0:y0 + h, x0:x0 + w] = cv2.resize(np.ascontiguousarray(rgb[:, :, ::-1]), (w, h),
                                              interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
    return canvas, s, x0, y0


def estimate_caption(rec: EstimateRecord) -> list[str]:
    """Caption lines of a tile: image and estimator; MPJPE; the lens (B: predicted / true f, k1, k2)."""
    lines = [f"{rec.sample_id or rec.image.name} {ESTIMATOR_NAMES[rec.estimator]}"]
    if rec.mpjpe_mm is not None:
        lines.append(f"MPJPE {rec.mpjpe_mm:.0f} mm (centred {rec.centred_mpjpe_mm:.0f})")
    else:
        lines.append("real photo: no label")
    if rec.estimator == "fisheye":
        pred = rec.estimate.get("predicted_camera") or rec.estimate["camera"]
        true = rec.label_camera or {}
        kp, kt = [*(pred.get("k") or []), 0.0, 0.0], [*(true.get("k") or []), 0.0, 0.0]
        lines.append(f"f {pred['fx']:.1f}/{true.get('fx', float('nan')):.1f} k1 {kp[0]:+.3f}/{kt[0]:+.3f}")
        lines.append(f"k2 {kp[1]:+.4f}/{kt[1]:+.4f} (pred/true)")
    else:
        lines.append("camera: the label's pinhole" if rec.label_camera else "camera: assumed by the CLI")
    return lines[:SHEET_CAPTION_LINES]


def estimate_tile(rec: EstimateRecord, tile: int = TILE) -> np.ndarray:
    """One tile (BGR): the image, the label's 2D skeleton (thin, light) and the estimate's (thick, red), caption."""
    from datagen.core.cameras import from_dict
    from datagen.dataset.contact_sheet import caption_height
    from datagen.dataset.estimate_file import skeleton_parents
    from datagen.dataset.reader import read_image

    canvas, s, x0, y0 = _fit(read_image(rec.image), tile)
    names = list(rec.estimate["joint_names"])
    parents = rec.estimate.get("parents") or skeleton_parents(names)

    def to_tile(uv: np.ndarray) -> np.ndarray:
        return (np.asarray(uv, float) + 0.5) * s - 0.5 + np.array([x0, y0])

    est_uv = rec.estimate.get("joints_2d")
    if est_uv is None:
        est_uv = from_dict(dict(rec.estimate["camera"])).project(np.asarray(rec.estimate["joints_3d_cam"], float))
    if rec.label_2d is not None:
        draw_skeleton(canvas, to_tile(rec.label_2d), rec.label_visible > 0, names, parents, _GT_BGR, 1, 1.5)
    draw_skeleton(canvas, to_tile(est_uv), np.ones(len(names), bool), names, parents, _EST_BGR, 3, 3.0)
    strip = np.full((caption_height(tile) + 14, tile, 3), 30, np.uint8)
    for i, line in enumerate(estimate_caption(rec)):
        cv2.putText(strip, line, (4, 14 + 14 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.36 * tile / 256, (235, 235, 235), 1,
                    cv2.LINE_AA)
    return np.vstack([canvas, strip])


def sheet_rows(records: list[EstimateRecord]) -> list[list[EstimateRecord]]:
    """The sheet's rows: A on the pinhole renders, B on the fisheye renders, A on the photo (empty rows dropped)."""
    rows = [[r for r in records if r.estimator == "selfocc" and r.sample_id is not None],
            [r for r in records if r.estimator == "fisheye" and r.sample_id is not None],
            [r for r in records if r.sample_id is None]]
    return [r for r in rows if r]


def estimates_sheet(records: list[EstimateRecord], dest: Path, tile: int = TILE) -> Path | None:
    """Write the estimates sheet (one tile per estimate, rows of :func:`sheet_rows`); None without estimates."""
    from datagen.core.files import atomic_write

    rows = sheet_rows(records)
    if not rows:
        return None
    tiles = [[estimate_tile(r, tile) for r in row] for row in rows]
    cell_h = tiles[0][0].shape[0]
    cols = max(len(r) for r in rows)
    sheet = np.full((len(rows) * cell_h, cols * tile, 3), 64, np.uint8)
    for i, row in enumerate(tiles):
        for j, t in enumerate(row):
            sheet[i * cell_h:(i + 1) * cell_h, j * tile:(j + 1) * tile] = t

    def write(tmp: Path) -> None:
        if not cv2.imwrite(str(tmp), sheet):
            raise OSError(f"{dest}: cv2.imwrite failed")

    return atomic_write(dest, write)


#: Largest size of the documentation copy of the estimates sheet (bytes).
DOCS_SHEET_MAX_BYTES = 300_000


def small_copy(png: Path, dest: Path, max_bytes: int = DOCS_SHEET_MAX_BYTES) -> Path:
    """``png`` scaled down (area averaging, halving the width until it fits) to a PNG under ``max_bytes``."""
    from datagen.core.files import atomic_write

    img = cv2.imread(str(png))
    if img is None:
        raise OSError(f"{png}: cannot read the sheet")
    scale = min(1.0, 1024 / img.shape[1])
    while True:
        small = cv2.resize(img, (max(1, round(img.shape[1] * scale)), max(1, round(img.shape[0] * scale))),
                           interpolation=cv2.INTER_AREA) if scale < 1 else img
        ok, data = cv2.imencode(".png", small, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        if not ok:
            raise OSError(f"{dest}: PNG encoding failed")
        if len(data) < max_bytes or small.shape[1] < 64:
            break
        scale *= 0.8
    return atomic_write(dest, lambda tmp: tmp.write_bytes(data.tobytes()))
