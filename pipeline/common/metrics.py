"""Pose metrics of both estimators: MPJPE, Procrustes alignment, PCK (HumanEva-15 joint groups).

PCK (percentage of correct keypoints): A labelled ground-truth joint is *correct* when the predicted joint lies within
``alpha * norm`` pixels (Euclidean) of it, ``norm`` being a per-person length in pixels (torso
length thorax-pelvis for PCK@0.2 torso; head segment upper_neck-head_top for MPII PCKh@0.5).

* Only labelled (``visible``) ground-truth joints count.
* A missing prediction (NaN / inf) of a counted joint is a miss.
* A person whose ``norm`` is not finite or not positive cannot be scored: all its joints are
  left out and counted in ``n_persons_no_norm``.

Joints are HumanEva-15 (``datagen/mocap/skeletons/humaneva15.json`` order) unless other names are
given. :func:`group_pck` pools left/right joints into the groups of paper A's Table 1 (Head,
Shoulder, Elbow, Wrist, Hip, Knee, Ankle, Total = mean of the seven groups, as in that table).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

# --------------------------------------------------------------------------- evaluation


def procrustes_align(pred: np.ndarray, gt: np.ndarray, scale: bool = False) -> np.ndarray:
    """``pred (J, 3)`` rigidly aligned to ``gt`` (rotation + translation, and scale when asked; Kabsch/Umeyama)."""
    mp, mg = pred.mean(axis=0), gt.mean(axis=0)
    P, G = pred - mp, gt - mg
    U, S, Vt = np.linalg.svd(P.T @ G)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.diag([1.0, 1.0, d])
    R = U @ D @ Vt                      # P @ R ~ G
    s = float(np.sum(S * np.diag(D)) / np.sum(P * P)) if scale else 1.0
    return s * P @ R + mg


def mpjpe(pred: np.ndarray, gt: np.ndarray) -> float:
    """Mean per-joint position error (units of the inputs, metres here)."""
    return float(np.linalg.norm(np.asarray(pred) - np.asarray(gt), axis=-1).mean())


#: HumanEva-15 joint names, in label order (same as ``datagen/mocap/skeletons/humaneva15.json``).
HUMANEVA15 = (
    "pelvis", "thorax", "head",
    "l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow", "r_wrist",
    "l_hip", "l_knee", "l_ankle", "r_hip", "r_knee", "r_ankle",
)

#: Joint groups of paper A's Table 1 (left and right pooled), in table order.
GROUPS: dict[str, tuple[str, ...]] = {
    "head": ("head",),
    "shoulders": ("l_shoulder", "r_shoulder"),
    "elbows": ("l_elbow", "r_elbow"),
    "wrists": ("l_wrist", "r_wrist"),
    "hips": ("l_hip", "r_hip"),
    "knees": ("l_knee", "r_knee"),
    "ankles": ("l_ankle", "r_ankle"),
}


def _check(pred: np.ndarray, gt: np.ndarray, visible: np.ndarray, norm: np.ndarray,
           joint_names: Sequence[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    visible = np.asarray(visible, dtype=bool)
    norm = np.asarray(norm, dtype=np.float64).reshape(-1)
    j = len(joint_names)
    if gt.ndim != 3 or gt.shape[1:] != (j, 2):
        raise ValueError(f"pck: gt must be (N, {j}, 2) pixels, got {gt.shape}")
    n = gt.shape[0]
    if pred.shape != gt.shape:
        raise ValueError(f"pck: pred shape {pred.shape} differs from gt shape {gt.shape}")
    if visible.shape != (n, j):
        raise ValueError(f"pck: visible must be ({n}, {j}), got {visible.shape}")
    if norm.shape != (n,):
        raise ValueError(f"pck: norm must be ({n},), got {norm.shape}")
    return pred, gt, visible, norm


def _hits(pred: np.ndarray, gt: np.ndarray, visible: np.ndarray, norm: np.ndarray,
          alpha: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (counted (N, J) bool, hit (N, J) bool, has_norm (N,) bool)."""
    has_norm = np.isfinite(norm) & (norm > 0)
    counted = visible & has_norm[:, None] & np.all(np.isfinite(gt), axis=2)
    with np.errstate(invalid="ignore"):
        dist = np.linalg.norm(pred - gt, axis=2)
        hit = counted & np.isfinite(dist) & (dist <= alpha * np.where(has_norm, norm, 0.0)[:, None])
    return counted, hit, has_norm


def pck(pred: np.ndarray, gt: np.ndarray, visible: np.ndarray, norm: np.ndarray, alpha: float,
        joint_names: Sequence[str] = HUMANEVA15) -> dict[str, Any]:
    """Per-joint and pooled PCK.

    Args:
        pred: (N, J, 2) predicted joints, pixels (NaN = missing, counted as a miss).
        gt: (N, J, 2) ground-truth joints, pixels (same frame as ``pred``).
        visible: (N, J) bool, True where the ground-truth joint is labelled (only those count).
        norm: (N,) per-person normalisation length, pixels.
        alpha: threshold as a fraction of ``norm`` (e.g. 0.2 for PCK@0.2 torso).
        joint_names: the J joint names (HumanEva-15 by default).

    Returns:
        ``{"alpha", "joint_names", "per_joint": {name: PCK in [0, 1] or NaN if no joint counted},
        "counts": {name: counted joints}, "hits": {name: correct joints}, "mean": pooled PCK over
        all counted joints (NaN if none), "n_counted", "n_hits", "n_persons",
        "n_persons_no_norm"}``.
    """
    pred, gt, visible, norm = _check(pred, gt, visible, norm, joint_names)
    counted, hit, has_norm = _hits(pred, gt, visible, norm, alpha)
    counts = counted.sum(axis=0)
    hits = hit.sum(axis=0)
    per_joint = {name: (float(hits[i] / counts[i]) if counts[i] else math.nan) for i, name in enumerate(joint_names)}
    n_counted = int(counts.sum())
    return {
        "alpha": float(alpha),
        "joint_names": list(joint_names),
        "per_joint": per_joint,
        "counts": {name: int(counts[i]) for i, name in enumerate(joint_names)},
        "hits": {name: int(hits[i]) for i, name in enumerate(joint_names)},
        "mean": float(hits.sum() / n_counted) if n_counted else math.nan,
        "n_counted": n_counted,
        "n_hits": int(hits.sum()),
        "n_persons": int(gt.shape[0]),
        "n_persons_no_norm": int((~has_norm).sum()),
    }


def group_pck(pred: np.ndarray, gt: np.ndarray, visible: np.ndarray, norm: np.ndarray, alpha: float,
              groups: Mapping[str, Sequence[str]] = GROUPS,
              joint_names: Sequence[str] = HUMANEVA15) -> dict[str, Any]:
    """PCK per joint group, left/right pooled (paper A Table 1 style).

    Arguments as for :func:`pck`; ``groups`` maps a group name to joint names.

    Returns:
        ``{"alpha", "groups": {group: PCK or NaN}, "counts": {group: counted joints},
        "total": mean of the group PCKs that are defined (Table 1's "Total"), "pooled": PCK over
        all counted joints of all groups, "n_persons", "n_persons_no_norm", "per_joint"}``
        (``per_joint`` is the :func:`pck` result).
    """
    per = pck(pred, gt, visible, norm, alpha, joint_names)
    index = {name: i for i, name in enumerate(joint_names)}
    out_groups: dict[str, float] = {}
    out_counts: dict[str, int] = {}
    all_hits = all_counts = 0
    for group, names in groups.items():
        missing = [n for n in names if n not in index]
        if missing:
            raise ValueError(f"group_pck: group {group!r} names unknown joints {missing}")
        h = sum(per["hits"][n] for n in names)
        c = sum(per["counts"][n] for n in names)
        out_groups[group] = h / c if c else math.nan
        out_counts[group] = c
        all_hits += h
        all_counts += c
    defined = [v for v in out_groups.values() if not math.isnan(v)]
    return {
        "alpha": float(alpha),
        "groups": out_groups,
        "counts": out_counts,
        "total": float(np.mean(defined)) if defined else math.nan,
        "pooled": all_hits / all_counts if all_counts else math.nan,
        "n_persons": per["n_persons"],
        "n_persons_no_norm": per["n_persons_no_norm"],
        "per_joint": per,
    }
