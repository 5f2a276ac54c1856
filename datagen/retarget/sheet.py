"""Contact sheet of a retarget (bpy-free): source and retargeted skeletons side by side, frame by frame."""

from __future__ import annotations

import cv2
import numpy as np

from datagen import mocap
from datagen.render.draw import draw_skeleton, parents_by_name
from datagen.retarget.transfer import Retargeted


def contact_sheet(result: Retargeted, frames: int = 6, tile: int = 220, title: str = "source") -> np.ndarray:
    """Front and side views of source (orange, scaled by the leg ratio) vs retargeted (blue) skeletons."""
    src_names, src = result.canonical_names, result.source_canonical * result.scale_ratio
    tgt_names, tgt = result.target_canonical()
    parents_all = mocap.canonical_parents()
    canon = mocap.canonical_joints()
    sp = parents_by_name(src_names, canon, parents_all)
    tp = parents_by_name(tgt_names, canon, parents_all)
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
                return np.stack([x, y], 1)

            for P, names, parents, colour in ((src[f], src_names, sp, (40, 140, 255)),
                                              (tgt[f], tgt_names, tp, (200, 90, 20))):
                draw_skeleton(canvas, to_px(P), np.ones(len(P), bool), names, parents, colour=colour,
                              thickness=2, radius=2.0)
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
