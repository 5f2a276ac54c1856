"""Estimator A's part detector: a light CPU heatmap network on square person crops (paper A, 3.1).

Paper A starts from an off-the-shelf part detector (Yang and Ramanan's HOG mixture of parts);
we replace the HOG appearance terms by a small convolutional network trained on PoseSynth
renders, and keep the pictorial-structures inference (:mod:`pipeline.selfocc.front_end.pictorial`) on top
of its score maps (:mod:`pipeline.selfocc.front_end.detect`).

    det = PartDetector(PartDetectorConfig())       # crop (B, 3, 128, 128) RGB in [0, 1]
    heatmaps = det(crops)                          # (B, 15, 32, 32)
    M = crop_transform(box)                        # 2x3: full-image pixels -> crop pixels
    crop = warp_crop(rgb, M)                       # (128, 128, 3) uint8
    train_part_detector(["out/selfocc_train"], Path("models/selfocc/part_detector.pt"), steps=1500)
    det = load_part_detector("models/selfocc/part_detector.pt")

    python -m pipeline.selfocc.part_detector train --data out/selfocc_train --out models/selfocc/part_detector.pt
    python -m pipeline.selfocc.part_detector pck --model-dir models/selfocc --data out/selfocc_test

Network: ResNet-18 stem + its first three stages (output stride 16, 256 channels), two 4x4
stride-2 deconvolutions with 128 channels, a 1x1 head: 15 HumanEva-15 heatmaps at 1/4 of the
input (32 x 32 for a 128 x 128 crop); about 3.6 M parameters, 14.3 MB of float32 weights.

Conventions. Pixels: OpenCV, (0, 0) is the centre of the top-left pixel, x right, y down; a
pixel (u, v) covers [u - 0.5, u + 0.5) x [v - 0.5, v + 0.5). Boxes ``(x0, y0, x1, y1)`` are
continuous coordinates in that convention (the whole W x H image is (-0.5, -0.5, W - 0.5,
H - 0.5)). Heatmap cell i covers crop pixels [s i - 0.5, s (i + 1) - 0.5) with s = crop size /
map size = 4, i.e. cell -> crop pixel ``(c + 0.5) s - 0.5`` (the convention of
:func:`pipeline.common.heatmaps.heatmap_targets` and :func:`pipeline.common.heatmaps.heatmap_to_pixels`).

Targets: unit-peak Gaussians of sigma :data:`HEATMAP_SIGMA` = 1.5 cells (6 crop pixels) cut to a
9 x 9 window (+-3 sigma), from :func:`pipeline.common.heatmaps.heatmap_targets`, and its MSE
:func:`pipeline.common.heatmaps.heatmap_loss`. Sigma 1.5 on 32 x 32 is a little wider than the
Simple-Baselines ratio (sigma 2 on 64 x 64 would be 1 cell here): the score maps feed the
pictorial-structures search, which wants smooth peaks, and the short CPU training converges
faster on the wider target. Occluded joints (visibility 1) are positives (their position is
known from the render); joints outside the image (visibility 0) or outside the crop get weight 0.

Checkpoints: ``NAME.pt`` is ``torch.save`` of a dict of plain types and tensors (format, version,
config, step, model state dict), read with ``torch.load(weights_only=True)``; ``NAME.json`` next
to it holds the same config and step plus the training data, hyper-parameters and losses
(human-readable, checked against the ``.pt`` on load). ``NAME.optim.pt`` holds the optimizer
state for resuming (not needed for inference; about 29 MB, keep it out of the repository). Every
failure to read a checkpoint raises :class:`PartDetectorCheckpointError` naming the file.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from datagen.core.files import atomic_write, atomic_write_json
from datagen.mocap import load_target
from pipeline.common.checkpoints import checkpoint_json_path, read_checkpoint_pair, reject_unknown_fields
from pipeline.common.nets import ResNet, deconv_head

#: ``format`` field of part-detector checkpoints.
CHECKPOINT_FORMAT = "posesynth-selfocc-part-detector"
CHECKPOINT_VERSION = 1
#: Joint set of estimator A.
JOINT_SET = "humaneva15"
#: Heatmap Gaussian standard deviation (cells of the 32 x 32 map) and window (cells).
HEATMAP_SIGMA = 1.5
HEATMAP_WINDOW = 9
#: Smallest number of joints inside the image for a sample to be used for training.
MIN_TRAIN_JOINTS = 4
#: ImageNet normalisation applied inside the network (inputs are RGB in [0, 1]).
_MEAN = (0.485, 0.456, 0.406)
_STD = (0.229, 0.224, 0.225)


class PartDetectorCheckpointError(ValueError):
    """A part-detector checkpoint cannot be used; the message names the file and the problem."""


# --------------------------------------------------------------------------- configuration


@dataclass
class PartDetectorConfig:
    """Architecture of the part detector (JSON-able: :meth:`to_dict`, :meth:`from_dict`).

    Attributes:
        joint_set: target skeleton (``datagen/mocap/skeletons/<name>.json``); HumanEva-15.
        num_joints: number of heatmaps (15).
        input_size: side of the square RGB crop in pixels (128).
        backbone: ResNet depth (18).
        stages: ResNet stages kept (3: output stride 16).
        deconv_layers, deconv_channels: the heatmap head (2 layers of 128: maps at 1/4 of the input).
        margin: crop margin around the person box, fraction of its longer side on each side.
        sigma, window: heatmap target Gaussian (cells) and its support (cells, odd).
    """

    joint_set: str = JOINT_SET
    num_joints: int = 15
    input_size: int = 128
    backbone: int = 18
    stages: int = 3
    deconv_layers: int = 2
    deconv_channels: int = 128
    margin: float = 0.15
    sigma: float = HEATMAP_SIGMA
    window: int = HEATMAP_WINDOW

    def __post_init__(self) -> None:
        errors = []
        stride = 2 ** (self.stages + 1)
        if self.stages not in (1, 2, 3, 4):
            errors.append(f"stages={self.stages} must be 1..4")
        elif self.input_size < stride or self.input_size % stride:
            errors.append(f"input_size={self.input_size} must be a positive multiple of {stride}")
        if self.backbone not in (18, 34, 50):
            errors.append(f"backbone={self.backbone} must be 18, 34 or 50")
        if not 0 <= self.deconv_layers <= 4:
            errors.append(f"deconv_layers={self.deconv_layers} must be in 0..4")
        for name in ("num_joints", "deconv_channels"):
            if int(getattr(self, name)) < 1:
                errors.append(f"{name}={getattr(self, name)} must be >= 1")
        if not 0 <= self.margin < 2:
            errors.append(f"margin={self.margin} must be in [0, 2)")
        if not self.sigma > 0:
            errors.append(f"sigma={self.sigma} must be > 0")
        if self.window < 1 or self.window % 2 == 0:
            errors.append(f"window={self.window} must be a positive odd number")
        if errors:
            raise ValueError("PartDetectorConfig: " + "; ".join(errors))

    @property
    def heatmap_size(self) -> int:
        """Side of the square heatmaps in cells (32 for a 128 crop)."""
        return self.input_size // 2 ** (self.stages + 1) * 2**self.deconv_layers

    @property
    def cell_px(self) -> float:
        """Crop pixels per heatmap cell (4)."""
        return self.input_size / self.heatmap_size

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PartDetectorConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ValueError naming them."""
        reject_unknown_fields(cls, data)
        return cls(**data)


# --------------------------------------------------------------------------- network


class PartDetector(nn.Module):
    """Crop (B, 3, S, S) RGB in [0, 1] -> (B, J, S/4, S/4) heatmaps (unit-peak Gaussian targets).

    The ImageNet normalisation happens inside. Heatmap cell (i, j) (row, column) covers crop pixels
    x in [4 j - 0.5, 4 (j + 1) - 0.5), y in [4 i - 0.5, 4 (i + 1) - 0.5).
    """

    def __init__(self, config: PartDetectorConfig | None = None) -> None:
        super().__init__()
        self.config = config or PartDetectorConfig()
        c = self.config
        self.backbone = ResNet(c.backbone, stages=c.stages)
        self.deconv, self.head = deconv_head(self.backbone.out_channels, c.deconv_layers, c.deconv_channels,
                                             c.num_joints)
        self.register_buffer("mean", torch.tensor(_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, crops: torch.Tensor) -> torch.Tensor:
        """(B, 3, S, S) RGB in [0, 1] -> (B, J, S/4, S/4) heatmaps."""
        S = self.config.input_size
        if crops.ndim != 4 or crops.shape[1] != 3 or tuple(crops.shape[2:]) != (S, S):
            raise ValueError(f"PartDetector: expected crops (B, 3, {S}, {S}), got {tuple(crops.shape)}; "
                             "crop the person with crop_transform/warp_crop first")
        return self.head(self.deconv(self.backbone((crops - self.mean) / self.std)))

    @torch.no_grad()
    def heatmaps(self, crops: np.ndarray) -> np.ndarray:
        """Eval-mode heatmaps of uint8 crops (N, S, S, 3) (or one (S, S, 3)) -> float32 (N, J, s, s)."""
        arr = np.asarray(crops)
        single = arr.ndim == 3
        if single:
            arr = arr[None]
        if arr.dtype != np.uint8:
            raise ValueError(f"PartDetector.heatmaps: crops must be uint8 RGB, got {arr.dtype}")
        was_training = self.training
        self.eval()
        try:
            param = next(self.parameters())
            x = torch.from_numpy(np.ascontiguousarray(arr.transpose(0, 3, 1, 2))).to(param.device, param.dtype) / 255.0
            out = self(x).float().cpu().numpy()
        finally:
            self.train(was_training)
        return out[0:1] if single else out


# --------------------------------------------------------------------------- checkpoints


def _optim_path(path: Path) -> Path:
    return path.with_suffix(".optim.pt")


def save_part_detector(path: str | Path, model: PartDetector, step: int = 0,
                       meta: dict[str, Any] | None = None) -> Path:
    """Write ``path`` (weights, ``torch.save`` of plain tensors) and ``path.json`` atomically; return ``path``."""
    path = Path(path)
    jpath = checkpoint_json_path(path, PartDetectorCheckpointError)
    cfg = model.config.to_dict()
    state = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "config": cfg, "step": int(step),
             "model": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}}
    atomic_write(path, lambda tmp: torch.save(state, tmp))
    info = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "weights": path.name, "step": int(step),
            "config": cfg, "joint_names": list(load_target(model.config.joint_set).joint_names),
            "units": {"input": f"RGB crop {model.config.input_size}x{model.config.input_size} in [0, 1]",
                      "heatmaps": f"{model.config.heatmap_size}x{model.config.heatmap_size}, unit-peak Gaussians "
                                  f"(sigma {model.config.sigma} cells)"},
            "torch_version": torch.__version__}
    info.update(meta or {})
    atomic_write_json(jpath, info)
    return path


def read_part_detector(path: str | Path) -> tuple[PartDetector, dict[str, Any]]:
    """(model, JSON metadata) of a checkpoint; :class:`PartDetectorCheckpointError` naming the file on failure."""
    path = Path(path)
    jpath = checkpoint_json_path(path, PartDetectorCheckpointError)
    meta, state = read_checkpoint_pair(path, CHECKPOINT_FORMAT, CHECKPOINT_VERSION,
                                       ("version", "config", "step", "model"), PartDetectorCheckpointError,
                                       "part-detector", "cpu", jpath)
    for key in ("config", "step"):
        if meta.get(key) != state[key]:
            raise PartDetectorCheckpointError(f"{jpath} does not match {path.name}: {key} differs "
                                              f"(JSON {meta.get(key)!r} vs .pt {state[key]!r})")
    try:
        config = PartDetectorConfig.from_dict(state["config"])
    except (TypeError, ValueError) as exc:
        raise PartDetectorCheckpointError(f"{path}: invalid config: {exc}") from None
    model = PartDetector(config)
    sd = state["model"]
    if not isinstance(sd, dict):
        raise PartDetectorCheckpointError(f"{path}: 'model' is not a state dict")
    own = model.state_dict()
    problems = []
    miss = sorted(set(own) - set(sd))
    extra = sorted(set(sd) - set(own))
    if miss:
        problems.append(f"missing {miss[:5]}{' ...' if len(miss) > 5 else ''}")
    if extra:
        problems.append(f"unexpected {extra[:5]}{' ...' if len(extra) > 5 else ''}")
    shapes = [f"{k}: {tuple(sd[k].shape)} vs {tuple(v.shape)}" for k, v in own.items()
              if k in sd and (not isinstance(sd[k], torch.Tensor) or sd[k].shape != v.shape)]
    if shapes:
        problems.append("shape mismatch " + "; ".join(shapes[:5]))
    if problems:
        raise PartDetectorCheckpointError(f"{path}: weights do not fit the PartDetector of its config: "
                                          + "; ".join(problems))
    model.load_state_dict(sd)
    model.eval()
    return model, meta


def load_part_detector(path: str | Path) -> PartDetector:
    """The trained :class:`PartDetector` of ``path`` (NAME.pt + NAME.json), in eval mode."""
    return read_part_detector(path)[0]


__all__ = [
    "CHECKPOINT_FORMAT", "HEATMAP_SIGMA", "HEATMAP_WINDOW", "PartDetector", "PartDetectorCheckpointError",
    "PartDetectorConfig", "load_part_detector", "read_part_detector", "save_part_detector"
]
