"""Contact sheet of a retarget (bpy-free): source and retargeted skeletons side by side, frame by frame."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from datagen import mocap
from datagen.retarget.transfer import Retargeted


def _draw(canvas: np.ndarray, P: np.ndarray, parents: list[int], colour: tuple[int, int, int],
          to_px: Any) -> None:
    uv = to_px(P)
    for j, p in enumerate(parents):
        if p >= 0:
            cv2.line(canvas, tuple(uv[p]), tuple(uv[j]), colour, 2, cv2.LINE_AA, 4)
    for j in range(len(P)):
        cv2.circle(canvas, tuple(uv[j]), 2 << 4, colour, -1, cv2.LINE_AA, 4)


def contact_sheet(result: Retargeted, frames: int = 6, tile: int = 220, title: str = "source") -> np.ndarray:
    """Front and side views of source (orange, scaled by the leg ratio) vs retargeted (blue) skeletons."""
    src_names, src = result.canonical_names, result.source_canonical * result.scale_ratio
    tgt_names, tgt = result.target_canonical()
    parents_all = mocap.canonical_parents()
    canon = mocap.canonical_joints()
    sp = [src_names.index(canon[p]) if p >= 0 and canon[p] in src_names else -1
          for p in (parents_all[canon.index(n)] for n in src_names)]
    tp = [tgt_names.index(canon[p]) if p >= 0 and canon[p] in tgt_names else -1
          for p in (parents_all[canon.index(n)] for n in tgt_names)]
    picks = np.linspace(0, result.num_frames - 1, frames).round().astype(int)
    rows = []
    for axis, label in ((0, "front (x-z)"), (1, "side (y-z)")):
        tiles = []
        for f in picks:
            canvas = np.full((tile, tile, 3), 250, np.uint8)
            both = np.concatenate([src[f], tgt[f]])
            centre = 0.5 * (both.min(0) + both.max(0))
            span = max(np.ptp(both[:, [axis, 2]], axis=0).max(), 0.5) * 1.15

            def to_px(P: np.ndarray, centre: np.ndarray = centre, span: float = span,
                      axis: int = axis) -> np.ndarray:
                x = (P[:, axis] - centre[axis]) / span * tile + tile / 2
                y = (centre[2] - P[:, 2]) / span * tile + tile / 2
                return np.round(np.stack([x, y], 1) * 16).astype(np.int64)

            _draw(canvas, src[f], sp, (40, 140, 255), to_px)
            _draw(canvas, tgt[f], tp, (200, 90, 20), to_px)
            cv2.putText(canvas, f"frame {f} {label}", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (30, 30, 30), 1,
                        cv2.LINE_AA)
            tiles.append(canvas)
        rows.append(np.hstack(tiles))
    sheet = np.vstack(rows)
    legend = np.full((22, sheet.shape[1], 3), 255, np.uint8)
    cv2.putText(legend, f"orange: {title} scaled x{result.scale_ratio:.3f}   "
                f"blue: retargeted onto {result.rig.name}", (4, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.42,
                (30, 30, 30), 1, cv2.LINE_AA)
    return np.vstack([legend, sheet])
