"""PCK of estimator A's 2D front ends on a rendered dataset (boxes from the labelled joints)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.selfocc.front_end.crops import box_from_joints
from pipeline.selfocc.front_end.detect import detect_2d, load_front_end

#: Suffix of a front-end name that asks for the deliberately weak, double-counting part scores
#: (:func:`~pipeline.selfocc.front_end.detect.double_counted`), e.g. ``"parts+selfocc (double-counting)"``.
DOUBLE_COUNTING = " (double-counting)"


def evaluate_front_ends(model_dir: Path, data: Path, alpha: float = 0.2,
                        front_ends: Sequence[str] = ("parts", "parts+selfocc"),
                        progress: bool = True) -> dict[str, Any]:
    """PCK@alpha (torso = thorax-pelvis) per joint and per group of each front end on a rendered dataset.

    Boxes come from each sample's ground-truth joints inside the image
    (:func:`~pipeline.selfocc.front_end.crops.box_from_joints`); joints with visibility > 0 count
    (also ``occluded``: visibility 1, reported separately). A name ending in :data:`DOUBLE_COUNTING`
    runs that front end on the weak, double-counting scores (paper A's setting). Also reports the distribution of the
    per-image mean part score (its 5th percentile is the low-confidence ``threshold``), the mean
    score on a blank image and the time per detection.
    """
    from tqdm import tqdm

    from pipeline.common.dataset import PoseDataset
    from pipeline.common.metrics import group_pck, pck

    detector, pictorial = load_front_end(model_dir)
    ds = PoseDataset(data, joint_set="humaneva15", load_images=True)
    names = list(ds.joint_names)
    i_thorax, i_pelvis = names.index("thorax"), names.index("pelvis")
    preds: dict[str, list[np.ndarray]] = {f: [] for f in front_ends}
    mean_scores: dict[str, list[float]] = {f: [] for f in front_ends}
    seconds: dict[str, float] = {f: 0.0 for f in front_ends}
    gts, vis = [], []
    for i in tqdm(range(len(ds)), disable=not progress, desc="pck"):
        s = ds[i]
        gt = s["joints_2d"].numpy().astype(np.float64)
        v = s["visibility"].numpy()
        img = (s["image"].numpy().transpose(1, 2, 0) * 255.0).round().astype(np.uint8)
        box = box_from_joints(gt, v > 0)
        for f in front_ends:
            t0 = time.perf_counter()
            det = detect_2d(img, f.removesuffix(DOUBLE_COUNTING), box=box, detector=detector, pictorial=pictorial,
                            threshold=0.0, double_count=f.endswith(DOUBLE_COUNTING))
            seconds[f] += time.perf_counter() - t0
            preds[f].append(det.joints_2d)
            mean_scores[f].append(float(det.scores.mean()))
        gts.append(gt)
        vis.append(v)
    gt_a, vis_a = np.stack(gts), np.stack(vis)
    norm = np.linalg.norm(gt_a[:, i_thorax] - gt_a[:, i_pelvis], axis=1)
    blank = np.full((256, 256, 3), 128, np.uint8)
    blank_det = detect_2d(blank, "parts", None, detector, pictorial, threshold=0.0)
    out: dict[str, Any] = {"data": str(data), "model_dir": str(model_dir), "samples": len(ds), "alpha": alpha,
                           "norm": "torso (thorax-pelvis), pixels", "front_ends": {}}
    for f in front_ends:
        p = np.stack(preds[f])
        all_r = group_pck(p, gt_a, vis_a > 0, norm, alpha, joint_names=names)
        occ_r = pck(p, gt_a, vis_a == 1, norm, alpha, joint_names=names)
        vis_r = pck(p, gt_a, vis_a == 2, norm, alpha, joint_names=names)
        ms = np.asarray(mean_scores[f])
        err = np.linalg.norm(p - gt_a, axis=2)[vis_a > 0]
        out["front_ends"][f] = {
            "pck_per_joint": all_r["per_joint"]["per_joint"], "pck_mean": all_r["per_joint"]["mean"],
            "pck_groups": all_r["groups"], "pck_total_groups": all_r["total"],
            "pck_visible_joints": vis_r["mean"], "pck_occluded_joints": occ_r["mean"],
            "n_occluded_joints": occ_r["n_counted"], "n_visible_joints": vis_r["n_counted"],
            "mean_error_px": float(np.mean(err)), "median_error_px": float(np.median(err)),
            "mean_score_percentiles": {str(q): float(np.percentile(ms, q)) for q in (1, 5, 10, 50)},
            "ms_per_detection": 1000.0 * seconds[f] / max(1, len(ds)),
        }
    out["threshold"] = out["front_ends"][front_ends[0]]["mean_score_percentiles"]["5"]
    out["blank_image_mean_score"] = float(blank_det.scores.mean())
    return out


__all__ = [
    "evaluate_front_ends"
]
