"""Paper B's losses: heatmap MSE, L_3D, the auto-calibration reprojection loss L_ac, and the total.

    L_pose = lambda_hm L_heatmap + lambda_3d L_3D + lambda_ac L_ac (+ lambda_cal L_cal, default off)

Units and normalisation (our choice; the paper's equations 9-11 leave them open, and the paper's
weights lambda_hm = 1e7, lambda_ac = 50 only make sense in some units):

* ``L_heatmap``: mean over samples, joints and the h x w cells of the squared difference to
  unit-peak Gaussian targets (sigma 2 cells, 13 x 13 window, on the 64 x 64 grid); joints outside
  the image (visibility 0) have a zero target and weight 0. An all-zero prediction scores ~3e-3
  (the targets' mean square; measured 3.0e-3 for an untrained network), a good one a fraction of
  that, so lambda_hm = 1e7 gives terms of order 1e3..3e4.
* ``L_3D``: mean over the samples that have 3D labels (``has_3d``) and their joints of the
  squared Euclidean 3D error in **millimetres** (mm^2; 3D is metres everywhere else, the loss
  converts). At 50-70 mm MPJPE this is ~3e3..6e3, the same order as the heatmap term.
* ``L_ac``: the 3D prediction projected with the *predicted* calibration (R = I, T = 0) through
  :func:`datagen.core.cameras.kannala_brandt_project`, compared with the 2D ground truth in **pixels of
  the network input image** (256 x 256): per joint |du| + |dv| (``"l1"``, the paper's choice) or
  du^2 + dv^2 (``"l2"``, the paper's Ours_L2 ablation), mean over joints with visibility > 0.
  A few pixels of error gives 50 x L_ac ~ 1e2.

With these units the paper's weights keep the 3D and heatmap terms in charge and let L_ac act as
a regulariser for the 3D joints plus the only signal for the calibration branch (as in the paper,
"self-correction": no calibration ground truth). ``lambda_cal`` (default 0) optionally adds a
supervised L1 on the calibration in units of its parameter half-ranges, when the labels have it.

When only part of the data has 3D labels (the paper's 80 % setting), pass ``has_3d`` (B,) bools:
L_3D then averages only over those samples and L_ac alone supervises the rest.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import torch

from datagen.core.cameras import kannala_brandt_project
from pipeline.common.checkpoints import reject_unknown_fields
from pipeline.common.heatmaps import heatmap_loss, heatmap_targets
from pipeline.fisheye.model import CalibrationParameterisation

#: Loss kinds of the auto-calibration loss.
AC_KINDS = ("l1", "l2")


@dataclass
class LossWeights:
    """Weights and options of the total loss (JSON-able via :func:`dataclasses.asdict`).

    Attributes:
        lambda_hm: heatmap weight (paper: 1e7).
        lambda_3d: L_3D weight (paper: 1, implicit).
        lambda_ac: auto-calibration weight (paper: 50).
        lambda_cal: supervised calibration weight (not in the paper; 0 = off).
        ac_kind: ``"l1"`` (paper) or ``"l2"``.
        sigma: heatmap Gaussian standard deviation in heatmap cells (paper: 2).
        window: heatmap Gaussian support (cells, odd; paper: 13).
    """

    lambda_hm: float = 1e7
    lambda_3d: float = 1.0
    lambda_ac: float = 50.0
    lambda_cal: float = 0.0
    ac_kind: str = "l1"
    sigma: float = 2.0
    window: int = 13

    def __post_init__(self) -> None:
        if self.ac_kind not in AC_KINDS:
            raise ValueError(f"LossWeights: ac_kind={self.ac_kind!r} must be one of {AC_KINDS}")
        if self.window < 1 or self.window % 2 == 0:
            raise ValueError(f"LossWeights: window={self.window} must be a positive odd number of cells")
        if not self.sigma > 0:
            raise ValueError(f"LossWeights: sigma={self.sigma} must be > 0")
        for name in ("lambda_hm", "lambda_3d", "lambda_ac", "lambda_cal"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"LossWeights: {name}={getattr(self, name)} must be >= 0")

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LossWeights:
        """Inverse of :meth:`to_dict`; unknown keys raise ValueError naming them."""
        reject_unknown_fields(cls, data)
        return cls(**data)


# --------------------------------------------------------------------------- 3D and reprojection


def pose3d_loss(pred: torch.Tensor, target: torch.Tensor, has_3d: torch.Tensor | None = None) -> torch.Tensor:
    """L_3D: mean squared Euclidean error in mm^2 over joints of the samples with 3D labels.

    Args:
        pred, target: (B, J, 3) metres.
        has_3d: (B,) bool; None = every sample. With no sample selected the loss is 0 (and still
            part of the graph).
    """
    err = ((pred - target) * 1000.0).pow(2).sum(dim=-1)  # (B, J) mm^2
    if has_3d is None:
        return err.mean()
    mask = has_3d.to(torch.bool)
    if not bool(mask.any()):
        return pred.sum() * 0.0
    return err[mask].mean()


def project_with_calib(joints_3d: torch.Tensor, calib: torch.Tensor) -> torch.Tensor:
    """Pixels (B, J, 2) of camera-frame joints (B, J, 3) under [f, cx, cy, k1, k2] (B, 5), R = I, T = 0.

    Uses :func:`datagen.core.cameras.kannala_brandt_project` (fx = fy = f, k3 = k4 = 0), the one
    camera-model definition, so it is differentiable w.r.t. the joints and all five parameters.
    """
    f, cx, cy, k1, k2 = (calib[:, i:i + 1] for i in range(5))
    return kannala_brandt_project(joints_3d, f, f, cx, cy, k1, k2)


def reprojection_loss(joints_3d: torch.Tensor, calib: torch.Tensor, joints_2d: torch.Tensor,
                      visibility: torch.Tensor, kind: str = "l1") -> torch.Tensor:
    """L_ac in pixels: per joint |du| + |dv| (``"l1"``) or du^2 + dv^2 (``"l2"``), mean over visible joints.

    Args:
        joints_3d: (B, J, 3) predicted joints, metres, OpenCV camera frame.
        calib: (B, 5) predicted [f, cx, cy, k1, k2] (pixels of the image the 2D refers to).
        joints_2d: (B, J, 2) ground-truth pixels.
        visibility: (B, J); joints with 0 (outside the image) are left out.
    """
    if kind not in AC_KINDS:
        raise ValueError(f"reprojection_loss: kind={kind!r} must be one of {AC_KINDS}")
    uv = project_with_calib(joints_3d, calib)
    valid = (visibility > 0) & torch.isfinite(joints_2d).all(dim=-1)
    diff = torch.where(valid[..., None], uv - torch.nan_to_num(joints_2d), torch.zeros_like(uv))
    per_joint = diff.abs().sum(dim=-1) if kind == "l1" else diff.pow(2).sum(dim=-1)
    n = valid.sum()
    if int(n) == 0:
        return per_joint.sum() * 0.0
    return per_joint.sum() / n


def calibration_loss(calib: torch.Tensor, intrinsics: torch.Tensor,
                     param: CalibrationParameterisation) -> torch.Tensor:
    """Supervised L1 on [f, cx, cy, k1, k2] in units of the parameterisation's half-ranges.

    ``intrinsics`` is the (B, 8) [fx, fy, cx, cy, k1, k2, k3, k4] label vector (fx used for f).
    """
    gt = intrinsics[:, [0, 2, 3, 4, 5]].to(calib.dtype)
    return (param.normalise(calib) - param.normalise(gt)).abs().mean()


# --------------------------------------------------------------------------- total


def total_loss(outputs: dict[str, torch.Tensor], batch: dict[str, Any], weights: LossWeights,
               image_size: tuple[int, int], has_3d: torch.Tensor | None = None,
               calib_param: CalibrationParameterisation | None = None) -> tuple[torch.Tensor, dict[str, float]]:
    """The weighted total loss and its parts (floats, unweighted) for one batch.

    ``outputs`` comes from :class:`~pipeline.fisheye.model.FisheyePoseNet` (with ``heatmaps``) or
    :class:`~pipeline.fisheye.model.LiftingCalibrationNet` (without: no heatmap term). ``batch``
    needs ``joints_2d`` (B, J, 2) pixels of an image of ``image_size``, ``visibility`` (B, J),
    ``joints_3d_cam`` (B, J, 3) metres, and ``intrinsics`` (B, 8) when ``lambda_cal > 0``.
    """
    uv = batch["joints_2d"].to(outputs["joints_3d"].dtype)
    vis = batch["visibility"]
    parts: dict[str, torch.Tensor] = {}
    if "heatmaps" in outputs and weights.lambda_hm > 0:
        hm = outputs["heatmaps"]
        hm_size = (hm.shape[-1], hm.shape[-2])
        target, w = heatmap_targets(uv, vis, image_size, hm_size, weights.sigma, weights.window)
        parts["hm"] = heatmap_loss(hm, target, w)
    if weights.lambda_3d > 0:
        parts["3d"] = pose3d_loss(outputs["joints_3d"], batch["joints_3d_cam"].to(uv.dtype), has_3d)
    if weights.lambda_ac > 0:
        parts["ac"] = reprojection_loss(outputs["joints_3d"], outputs["calib"], uv, vis, weights.ac_kind)
    if weights.lambda_cal > 0:
        if calib_param is None or "intrinsics" not in batch:
            raise ValueError("total_loss: lambda_cal > 0 needs batch['intrinsics'] and calib_param")
        parts["cal"] = calibration_loss(outputs["calib"], batch["intrinsics"], calib_param)
    lam = {"hm": weights.lambda_hm, "3d": weights.lambda_3d, "ac": weights.lambda_ac, "cal": weights.lambda_cal}
    total = sum((lam[k] * v for k, v in parts.items()), outputs["joints_3d"].sum() * 0.0)
    logged = {k: float(v.detach()) for k, v in parts.items()}
    logged["total"] = float(total.detach())
    if not math.isfinite(logged["total"]):
        raise FloatingPointError(f"total_loss: non-finite loss {logged}")
    return total, logged


__all__ = [
    "AC_KINDS", "LossWeights", "calibration_loss", "pose3d_loss", "project_with_calib", "reprojection_loss",
    "total_loss"
]
