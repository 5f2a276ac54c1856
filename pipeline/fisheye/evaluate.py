"""Evaluation of estimator B: MPJPE (mm) of a model on a batch source, overall, per joint and per clip."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import torch
from torch import nn

from datagen.mocap import load_target
from pipeline.fisheye.losses import project_with_calib
from pipeline.fisheye.model import (
    CALIB_NAMES,
)
from pipeline.fisheye.train import Batch, _to, forward_batch

# --------------------------------------------------------------------------- evaluation


@torch.no_grad()
def evaluate(model: nn.Module, batches: Iterable[Batch], joint_names: Sequence[str] | None = None,
             max_batches: int | None = None) -> dict[str, Any]:
    """MPJPE in mm (camera frame, no alignment, as in paper B) overall and per joint, plus 2D/calibration errors.

    Returns a dict: ``mpjpe_mm`` (mean over samples and joints of the 3D Euclidean error),
    ``per_joint_mm`` ({joint name: mm}), ``samples``, ``reproj_px`` (mean L2 pixel error of the
    prediction projected with its own calibration, over joints with visibility > 0) and
    ``calib_abs_error`` ({f, cx, cy: pixels; k1, k2}) when the batches carry ``intrinsics``, and
    ``per_clip_mm`` (the motion clip's file stem, e.g. "09_06-run", -> mm: the per-motion-category
    breakdown) when they carry ``clip``.
    """
    was_training = model.training
    model.eval()
    device = next(model.parameters()).device
    names = list(joint_names) if joint_names is not None else list(load_target(model.config.joint_set).joint_names)
    sum_joint = torch.zeros(len(names), dtype=torch.float64)
    n = 0
    reproj_sum, reproj_n = 0.0, 0
    calib_sum = torch.zeros(len(CALIB_NAMES), dtype=torch.float64)
    calib_n = 0
    clip_sum: dict[str, float] = {}
    clip_n: dict[str, int] = {}
    for b, batch in enumerate(batches):
        if max_batches is not None and b >= max_batches:
            break
        batch = _to(batch, device)
        out = forward_batch(model, batch)
        err = (out["joints_3d"] - batch["joints_3d_cam"].to(out["joints_3d"].dtype)).norm(dim=-1) * 1000.0
        sum_joint += err.double().sum(dim=0).cpu()
        n += err.shape[0]
        for clip, e in zip(batch.get("clip") or [], err.double().mean(dim=1).cpu().tolist(), strict=False):
            key = Path(str(clip)).stem or "unknown"
            clip_sum[key] = clip_sum.get(key, 0.0) + e
            clip_n[key] = clip_n.get(key, 0) + 1
        vis = batch["visibility"] > 0
        uv = project_with_calib(out["joints_3d"], out["calib"])
        d = (uv - batch["joints_2d"].to(uv.dtype)).norm(dim=-1)
        reproj_sum += float(d[vis].double().sum())
        reproj_n += int(vis.sum())
        if "intrinsics" in batch:
            gt = batch["intrinsics"][:, [0, 2, 3, 4, 5]].to(out["calib"].dtype)
            calib_sum += (out["calib"] - gt).abs().double().sum(dim=0).cpu()
            calib_n += gt.shape[0]
    if was_training:
        model.train()
    if n == 0:
        raise ValueError("evaluate: no samples")
    per_joint = (sum_joint / n).tolist()
    result: dict[str, Any] = {
        "mpjpe_mm": float(sum_joint.sum() / (n * len(names))),
        "per_joint_mm": {name: float(v) for name, v in zip(names, per_joint, strict=True)},
        "samples": n,
        "reproj_px": reproj_sum / reproj_n if reproj_n else math.nan,
    }
    if clip_n:
        result["per_clip_mm"] = {k: clip_sum[k] / clip_n[k] for k in sorted(clip_n)}
    if calib_n:
        result["calib_abs_error"] = {k: float(v) for k, v in zip(CALIB_NAMES, (calib_sum / calib_n).tolist(),
                                                                   strict=True)}
    return result


__all__ = [
    "evaluate"
]
