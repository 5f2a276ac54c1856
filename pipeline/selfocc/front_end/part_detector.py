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
:func:`pipeline.fisheye.losses.heatmap_targets` and :func:`pipeline.fisheye.model.heatmap_to_pixels`).

Targets: unit-peak Gaussians of sigma :data:`HEATMAP_SIGMA` = 1.5 cells (6 crop pixels) cut to a
9 x 9 window (+-3 sigma), from :func:`pipeline.fisheye.losses.heatmap_targets`, and its MSE
:func:`pipeline.fisheye.losses.heatmap_loss`. Sigma 1.5 on 32 x 32 is a little wider than the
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
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from datagen.atomic import atomic_write, atomic_write_json
from datagen.mocap import load_target
from pipeline.common.checkpoints import read_checkpoint_pair, reject_unknown_fields
from pipeline.fisheye.losses import heatmap_loss, heatmap_targets
from pipeline.fisheye.model import ResNet, deconv_head

#: ``format`` field of part-detector checkpoints.
CHECKPOINT_FORMAT = "posesynth-selfocc-part-detector"
CHECKPOINT_VERSION = 1
#: Joint set of estimator A.
JOINT_SET = "humaneva15"
#: Heatmap Gaussian standard deviation (cells of the 32 x 32 map) and window (cells).
HEATMAP_SIGMA = 1.5
HEATMAP_WINDOW = 9
#: Padding of a box made from joints, as a fraction of the joints' extent on each side (the
#: joints' bounding box misses the top of the head, the hands and the feet).
JOINT_BOX_PAD = 0.10
#: Smallest number of joints inside the image for a sample to be used for training.
MIN_TRAIN_JOINTS = 4
#: ImageNet normalisation applied inside the network (inputs are RGB in [0, 1]).
_MEAN = (0.485, 0.456, 0.406)
_STD = (0.229, 0.224, 0.225)


class PartDetectorCheckpointError(ValueError):
    """A part-detector checkpoint cannot be used; the message names the file and the problem."""


def flip_permutation(joint_names: Sequence[str]) -> list[int]:
    """Index of each joint's mirror joint (``l_*`` <-> ``r_*``; others map to themselves)."""
    idx = {n: i for i, n in enumerate(joint_names)}
    out = []
    for n in joint_names:
        if n.startswith("l_"):
            out.append(idx.get("r_" + n[2:], idx[n]))
        elif n.startswith("r_"):
            out.append(idx.get("l_" + n[2:], idx[n]))
        else:
            out.append(idx[n])
    return out


# --------------------------------------------------------------------------- configuration


@dataclass
class PartDetectorConfig:
    """Architecture of the part detector (JSON-able: :meth:`to_dict`, :meth:`from_dict`).

    Attributes:
        joint_set: target skeleton (``datagen/skeletons/<name>.json``); HumanEva-15.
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


# --------------------------------------------------------------------------- training data


@dataclass
class _Pool:
    images: list[np.ndarray]  # (H, W, 3) uint8
    joints: np.ndarray  # (N, J, 2) pixels
    visibility: np.ndarray  # (N, J) int
    ids: list[str]
    roots: list[str]
    skipped: int


def _load_pool(dataset_dirs: Sequence[str | Path], joint_set: str) -> _Pool:
    from pipeline.common.dataset import PoseDataset

    images, joints, vis, ids, roots = [], [], [], [], []
    skipped = 0
    for root in dataset_dirs:
        ds = PoseDataset(root, joint_set=joint_set, load_images=True)
        if len(ds) == 0:
            raise ValueError(f"train_part_detector: {root} holds no labelled samples")
        roots.append(str(root))
        for i in range(len(ds)):
            s = ds[i]
            v = s["visibility"].numpy()
            if int((v > 0).sum()) < MIN_TRAIN_JOINTS:
                skipped += 1
                continue
            img = (s["image"].numpy().transpose(1, 2, 0) * 255.0).round().astype(np.uint8)
            images.append(np.ascontiguousarray(img))
            joints.append(s["joints_2d"].numpy().astype(np.float64))
            vis.append(v)
            ids.append(f"{Path(root).name}/{s['id']}")
    if not images:
        raise ValueError(f"train_part_detector: no sample of {list(map(str, dataset_dirs))} has "
                         f">= {MIN_TRAIN_JOINTS} joints inside the image")
    return _Pool(images, np.stack(joints), np.stack(vis), ids, roots, skipped)


@dataclass
class Augment:
    """Training augmentation ranges (JSON-able).

    Attributes:
        flip: probability of a horizontal flip (with the left/right joints swapped).
        scale: box side jitter factor range (log-uniform).
        shift: box centre jitter, fraction of the box's longer side (uniform per axis).
        rotation_deg: rotation range (uniform in [-r, r]).
        brightness, contrast: multiplicative factor ranges; ``channel``: per-channel gain range.
        noise: std of additive Gaussian noise (intensity in [0, 1]).
    """

    flip: float = 0.5
    scale: tuple[float, float] = (0.8, 1.25)
    shift: float = 0.1
    rotation_deg: float = 20.0
    brightness: tuple[float, float] = (0.7, 1.3)
    contrast: tuple[float, float] = (0.7, 1.3)
    channel: tuple[float, float] = (0.9, 1.1)
    noise: float = 0.02

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}


NO_AUGMENT = Augment(flip=0.0, scale=(1.0, 1.0), shift=0.0, rotation_deg=0.0, brightness=(1.0, 1.0),
                     contrast=(1.0, 1.0), channel=(1.0, 1.0), noise=0.0)


def make_crop(image: np.ndarray, joints: np.ndarray, visibility: np.ndarray, config: PartDetectorConfig,
              rng: np.random.Generator, aug: Augment, flip_perm: Sequence[int]) -> tuple[np.ndarray, np.ndarray,
                                                                                        np.ndarray]:
    """One (augmented) training crop: (crop uint8 (S, S, 3), joints in crop pixels (J, 2), visibility (J,)).

    The box is :func:`box_from_joints` of the joints inside the image, jittered in scale and
    position; then rotation, flip (joints re-indexed left <-> right) and colour jitter.
    """
    x0, y0, x1, y1 = box_from_joints(joints, visibility > 0)
    side = max(x1 - x0, y1 - y0)
    k = math.exp(rng.uniform(math.log(aug.scale[0]), math.log(aug.scale[1])))
    dx, dy = rng.uniform(-aug.shift, aug.shift, 2) * side
    cx, cy = (x0 + x1) / 2 + dx, (y0 + y1) / 2 + dy
    hw, hh = (x1 - x0) / 2 * k, (y1 - y0) / 2 * k
    rot = float(rng.uniform(-aug.rotation_deg, aug.rotation_deg)) if aug.rotation_deg > 0 else 0.0
    flip = bool(rng.random() < aug.flip)
    S = config.input_size
    M = crop_transform((cx - hw, cy - hh, cx + hw, cy + hh), S, config.margin, rot, flip)
    crop = warp_crop(image, M, S)
    j = apply_affine(M, joints)
    v = np.asarray(visibility).copy()
    if flip:
        j, v = j[flip_perm], v[flip_perm]
    if aug != NO_AUGMENT:
        f = crop.astype(np.float32) / 255.0
        mean = f.mean()
        f = (f - mean) * rng.uniform(*aug.contrast) + mean
        f = f * rng.uniform(*aug.brightness) * rng.uniform(*aug.channel, size=3).astype(np.float32)
        if aug.noise > 0:
            f = f + rng.normal(0.0, aug.noise, f.shape).astype(np.float32)
        crop = (np.clip(f, 0.0, 1.0) * 255.0).round().astype(np.uint8)
    return crop, j, v


def _batch(pool: _Pool, index: np.ndarray, config: PartDetectorConfig, rng: np.random.Generator, aug: Augment,
           flip_perm: Sequence[int]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    crops, joints, vis = [], [], []
    for i in index:
        c, j, v = make_crop(pool.images[i], pool.joints[i], pool.visibility[i], config, rng, aug, flip_perm)
        crops.append(c)
        joints.append(j)
        vis.append(v)
    x = torch.from_numpy(np.stack(crops).transpose(0, 3, 1, 2).copy()).float().div_(255.0)
    return x, torch.from_numpy(np.stack(joints)).float(), torch.from_numpy(np.stack(vis))


def crop_loss(model: PartDetector, crops: torch.Tensor, joints: torch.Tensor, vis: torch.Tensor) -> torch.Tensor:
    """Heatmap MSE (``heatmap_loss``) of ``model`` on crops (B, 3, S, S) with joints (B, J, 2) crop pixels."""
    c = model.config
    hm = model(crops)
    target, w = heatmap_targets(joints, vis, (c.input_size, c.input_size), (c.heatmap_size, c.heatmap_size),
                                c.sigma, c.window)
    return heatmap_loss(hm, target, w)


# --------------------------------------------------------------------------- checkpoints


def _json_path(path: Path) -> Path:
    if path.suffix != ".pt":
        raise PartDetectorCheckpointError(f"{path}: give the checkpoint NAME.pt (NAME.json sits next to it)")
    return path.with_suffix(".json")


def _optim_path(path: Path) -> Path:
    return path.with_suffix(".optim.pt")


def save_part_detector(path: str | Path, model: PartDetector, step: int = 0,
                       meta: dict[str, Any] | None = None) -> Path:
    """Write ``path`` (weights, ``torch.save`` of plain tensors) and ``path.json`` atomically; return ``path``."""
    path = Path(path)
    jpath = _json_path(path)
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
    jpath = _json_path(path)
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


# --------------------------------------------------------------------------- training


def _lr_at(step: int, steps: int, lr: float) -> float:
    """Linear warm-up over min(50, steps / 10) steps, then cosine from ``lr`` to ``lr / 20``."""
    warmup = max(1, min(50, steps // 10))
    if step < warmup:
        return lr * (step + 1) / warmup
    t = (step - warmup) / max(1, steps - warmup)
    return lr * (0.05 + 0.95 * 0.5 * (1.0 + math.cos(math.pi * min(1.0, t))))


def train_part_detector(dataset_dirs: Sequence[str | Path], out: Path, steps: int = 1500, batch_size: int = 32,
                        lr: float = 1e-3, seed: int = 0, progress: bool = True,
                        config: PartDetectorConfig | None = None, augment: Augment | None = None,
                        resume: bool = True, save_every: int = 250, fit_pictorial: bool = True,
                        stop_at: int | None = None) -> Path:
    """Train the part detector on PoseSynth datasets; write ``out`` (+ .json, .optim.pt); return ``out``.

    Reads every ``PoseDataset(root, joint_set="humaneva15", load_images=True)`` into memory,
    draws batches of augmented crops (:func:`make_crop`; the batch of step t depends only on
    ``seed`` and t, so a resumed run sees the same data as an uninterrupted one) and minimises the
    heatmap MSE with Adam (linear warm-up over min(50, steps / 10) steps, cosine decay to lr / 20).

    Args:
        dataset_dirs: dataset folders (the real on-disk format).
        out: the checkpoint ``NAME.pt``; ``NAME.json`` holds config, step, data and losses.
        steps: total optimisation steps (a resumed run continues up to it).
        batch_size, lr, seed: Adam batch size and learning rate; seed of weights and augmentation.
        progress: show a tqdm progress bar (on stderr).
        resume: continue from ``out`` (weights, step, and ``NAME.optim.pt`` when present) if it exists.
        save_every: also checkpoint every n steps (0: only at the end).
        fit_pictorial: also fit the pictorial-structures model on the training crops' joints (map
            cells) and write it as ``pictorial.npz`` next to ``out`` (:func:`fit_pictorial_model`).
        stop_at: checkpoint and return after this step (the schedule is still planned for
            ``steps``; resume later to finish), e.g. to split a run into time slices.
    """
    out = Path(out)
    _json_path(out)
    if steps < 0 or batch_size < 1 or not lr > 0:
        raise ValueError(f"train_part_detector: need steps >= 0, batch_size >= 1, lr > 0 "
                         f"(got {steps}, {batch_size}, {lr})")
    config = config or PartDetectorConfig()
    aug = augment or Augment()
    pool = _load_pool(dataset_dirs, config.joint_set)
    names = list(load_target(config.joint_set).joint_names)
    if len(names) != config.num_joints:
        raise ValueError(f"train_part_detector: joint set {config.joint_set!r} has {len(names)} joints, "
                         f"config.num_joints is {config.num_joints}")
    perm = flip_permutation(names)
    torch.manual_seed(seed)
    model = PartDetector(config)
    optimizer = torch.optim.Adam(model.parameters(), lr=lr, foreach=True)
    start = 0
    history: list[dict[str, float]] = []
    seconds_before = 0.0
    slices: list[dict[str, Any]] = []
    if resume and out.exists():
        model, meta = read_part_detector(out)
        if model.config != config:
            raise PartDetectorCheckpointError(f"{out}: cannot resume: its config {model.config.to_dict()} differs "
                                              f"from the requested {config.to_dict()}")
        optimizer = torch.optim.Adam(model.parameters(), lr=lr, foreach=True)
        start = int(meta["step"])
        history = list(meta.get("losses", []))
        seconds_before = float(meta.get("train_seconds", 0.0))
        slices = list(meta.get("slices", []))
        opath = _optim_path(out)
        if opath.is_file():
            try:
                ostate = torch.load(opath, map_location="cpu", weights_only=True)
                if int(ostate["step"]) != start:
                    raise ValueError(f"step {ostate['step']} != weights step {start}")
                optimizer.load_state_dict(ostate["optimizer"])
            except Exception as exc:
                raise PartDetectorCheckpointError(f"{opath}: cannot resume the optimizer: "
                                                  f"{type(exc).__name__}: {exc}") from None
    data_info = {"datasets": pool.roots, "samples": len(pool.ids), "skipped": pool.skipped,
                 "joint_set": config.joint_set}
    train_info = {"steps": steps, "batch_size": batch_size, "lr": lr, "seed": seed, "augment": aug.to_dict(),
                  "schedule": "linear warm-up min(50, steps/10) steps, cosine to lr/20"}
    t0 = time.perf_counter()
    # one entry per (resumed) part of the run: which samples it drew from (a dataset may grow between parts)
    slices.append({"from_step": start, "samples": len(pool.ids), "datasets": pool.roots})

    def save(step: int) -> None:
        slices[-1]["to_step"] = int(step)
        meta = {"data": data_info, "train": train_info, "losses": history, "slices": slices,
                "train_seconds": round(seconds_before + time.perf_counter() - t0, 1)}
        save_part_detector(out, model, step, meta)
        ostate = {"format": CHECKPOINT_FORMAT, "step": int(step), "optimizer": optimizer.state_dict()}
        atomic_write(_optim_path(out), lambda tmp: torch.save(ostate, tmp))

    model.train()
    running: list[float] = []
    end = steps if stop_at is None else max(start, min(steps, int(stop_at)))
    bar = tqdm(range(start, end), initial=start, total=steps, disable=not progress, desc="part detector",
               dynamic_ncols=True, file=sys.stderr)
    for step in bar:
        rng = np.random.default_rng([seed, step])
        index = rng.integers(0, len(pool.ids), batch_size)
        x, j, v = _batch(pool, index, config, rng, aug, perm)
        for g in optimizer.param_groups:
            g["lr"] = _lr_at(step, steps, lr)
        loss = crop_loss(model, x, j, v)
        if not torch.isfinite(loss):
            raise FloatingPointError(f"train_part_detector: non-finite loss at step {step}")
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        running.append(float(loss.detach()))
        done = step + 1
        if len(running) >= 10 or done == end:
            history.append({"step": done, "loss": float(np.mean(running))})
            bar.set_postfix(loss=f"{np.mean(running):.2e}")
            running = []
        if save_every and done % save_every == 0 and done < end:
            save(done)
    bar.close()
    save(max(start, end))
    if fit_pictorial and end == steps:
        fit_pictorial_model(pool, config, perm, out.parent / "pictorial.npz")
    return out


def fit_pictorial_model(pool: _Pool, config: PartDetectorConfig, flip_perm: Sequence[int], path: Path) -> Path:
    """Fit :class:`~pipeline.selfocc.front_end.pictorial.PictorialModel` on the training joints in map cells; save
    ``path``.

    Each training sample contributes its un-jittered inference crop (box from its joints, as
    :func:`pipeline.selfocc.front_end.detect.detect_2d` uses for a rendered sample) and its mirror image
    (left/right swapped). Joints are visible for the fit when inside the image (visibility > 0)
    and on the map.
    """
    from pipeline.selfocc.front_end.pictorial import PictorialModel

    cells, visible = [], []
    perm = list(flip_perm)
    for i in range(len(pool.ids)):
        box = box_from_joints(pool.joints[i], pool.visibility[i] > 0)
        for flip in (False, True):
            M = crop_transform(box, config.input_size, config.margin, 0.0, flip)
            c = crop_to_cells(apply_affine(M, pool.joints[i]), config)
            v = pool.visibility[i] > 0
            if flip:
                c, v = c[perm], v[perm]
            on = (c >= -0.5).all(axis=1) & (c < config.heatmap_size - 0.5).all(axis=1)
            cells.append(c)
            visible.append(v & on)
    model = PictorialModel.fit(np.stack(cells), np.stack(visible))
    arrays = model.to_arrays()
    path = Path(path)
    atomic_write(path, lambda tmp: np.savez(tmp, **arrays))
    return path


__all__ = [
    "CHECKPOINT_FORMAT", "HEATMAP_SIGMA", "HEATMAP_WINDOW", "JOINT_BOX_PAD", "NO_AUGMENT", "Augment",
    "PartDetector", "PartDetectorCheckpointError", "PartDetectorConfig", "apply_affine", "box_from_coco",
    "box_from_joints", "box_from_mpii", "cells_to_crop", "crop_loss", "crop_to_cells", "crop_transform",
    "fit_pictorial_model", "flip_permutation", "invert_affine", "load_part_detector", "make_crop",
    "read_part_detector", "save_part_detector", "train_part_detector", "warp_crop"
]
