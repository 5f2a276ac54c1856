"""Paper B's network: ResNet + deconvolution heatmaps, soft-argmax, 2D->3D lifting and auto-calibration.

    cfg = FisheyeConfig(backbone=18)
    net = FisheyePoseNet(cfg)                 # image (B, 3, 256, 256) in [0, 1] -> dict
    out = net(images)
    out["heatmaps"]      # (B, 16, 64, 64)
    out["joints_2d"]     # (B, 16, 2) pixels of the input image (soft-argmax of the heatmaps)
    out["joints_3d"]     # (B, 16, 3) metres, OpenCV camera frame of the input image
    out["calib"]         # (B, 5) [f, cx, cy, k1, k2] (f, cx, cy in pixels of the input image)

    lift = LiftingCalibrationNet(cfg)         # the 2D -> (3D, intrinsics) part on its own
    x, conf = lifting_inputs(joints_2d_px, visibility, cfg.image_size)
    out = lift(x, conf)                       # {"joints_3d", "calib"}

Joints are the xR-EgoPose 16 (``datagen/mocap/skeletons/xr_egopose16.json`` order). Pixels follow the
OpenCV convention ((0, 0) is the centre of the top-left pixel). *Normalised* 2D coordinates map
the image's outer edges to -1 and +1: ``x = (2 u + 1) / W - 1`` (the ``align_corners=False``
convention), so they do not depend on the image or heatmap resolution.

Calibration parameterisation (all finite for any network output, always a valid lens):
``f = f0 (1 + s_f tanh(a))`` around the nominal equidistant focal ``f0`` whose ``fov_deg`` spans
the image width; ``cx = (W - 1) / 2 + s_c W tanh(b)`` (same for cy with H); ``k = mid + half
tanh(c)`` over the configured k1/k2 ranges. The defaults cover :class:`datagen.core.camera_samplers.
FisheyeSampler`'s ranges: f and c with a factor-2 margin (f0 x [0.8, 1.2], +-6 % of the size),
k1 in [-0.06, 0.06], k2 in [-0.01, 0.01] exactly (a wider k box would contain non-monotonic
lenses at 190 degrees; the config refuses such boxes). With zero raw outputs (the initial state)
the prediction is the nominal lens.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from datagen.core.camera_samplers import FisheyeSampler
from datagen.core.cameras import CameraModelError, check_monotonic, equidistant_focal
from pipeline.common.checkpoints import reject_unknown_fields
from pipeline.common.heatmaps import heatmap_to_pixels, soft_argmax
from pipeline.common.nets import BACKBONES, ResNet, deconv_head

#: Order of the calibration vector ``calib`` (B, 5).
CALIB_NAMES = ("f", "cx", "cy", "k1", "k2")
#: ImageNet normalisation applied inside the network (inputs are RGB in [0, 1]).
_MEAN = (0.485, 0.456, 0.406)
_STD = (0.229, 0.224, 0.225)


# --------------------------------------------------------------------------- configuration


@dataclass
class FisheyeConfig:
    """Architecture and calibration ranges of estimator B (JSON-able: :meth:`to_dict`, :meth:`from_dict`).

    Attributes:
        backbone: ResNet depth, 18, 34 or 50 (paper: 50).
        joint_set: target skeleton of the joints (``datagen/mocap/skeletons/<name>.json``).
        num_joints: number of joints (16 for xr_egopose16).
        image_size: network input (W, H) in pixels; both divisible by 32 (paper: 256 x 256).
        deconv_layers, deconv_channels: the heatmap head (paper: 3 layers of 256, 4x4, stride 2),
            giving heatmaps at 1/4 of the input resolution (64 x 64 for 256 x 256).
        hidden, num_blocks, dropout: the lifting MLP (Martinez et al.: 1024 units, 2 residual
            blocks, dropout 0.5).
        use_confidence: feed per-joint confidences (heatmap maxima; visibility > 0 when lifting
            ground-truth 2D) to the lifting and calibration MLPs next to the 2D coordinates.
        softargmax_beta: inverse temperature of the soft-argmax over heatmaps trained towards
            unit-peak Gaussians (softmax(beta * heatmap)). Measured on sigma-2 targets on 64 x 64:
            beta = 20 finds the peak within 0.06 cells (0.25 px of a 256 image), 0.2 cells with a
            0.8 peak and 0.05 noise; beta = 10 lets the ~4000 background cells pull it 1-2 cells
            towards the centre, beta >= 50 snaps it to the argmax cell (0.2-0.45 cells).
        detach_2d: stop gradients of the 3D / calibration losses at the soft-argmax 2D joints.
        calib_hidden: width of the calibration MLP.
        calib_image_features: in the full model, add a term computed from the pooled backbone
            features to the calibration branch's raw output (zero at initialisation, so weights
            of a pre-trained :class:`LiftingCalibrationNet` load unchanged).
        fov_deg: field of view (degrees) of the nominal equidistant lens that defines f0.
        f_scale_range: f / f0 range of the prediction.
        principal_range: max |cx - (W-1)/2| / W (and |cy - (H-1)/2| / H) of the prediction.
        k1_range, k2_range: ranges of the predicted k1, k2.
    """

    backbone: int = 50
    joint_set: str = "xr_egopose16"
    num_joints: int = 16
    image_size: tuple[int, int] = (256, 256)
    deconv_layers: int = 3
    deconv_channels: int = 256
    hidden: int = 1024
    num_blocks: int = 2
    dropout: float = 0.5
    use_confidence: bool = True
    softargmax_beta: float = 20.0
    detach_2d: bool = False
    calib_hidden: int = 256
    calib_image_features: bool = True
    fov_deg: float = 190.0
    f_scale_range: tuple[float, float] = (0.8, 1.2)
    principal_range: float = 0.06
    k1_range: tuple[float, float] = (-0.06, 0.06)
    k2_range: tuple[float, float] = (-0.01, 0.01)

    def __post_init__(self) -> None:
        self.image_size = (int(self.image_size[0]), int(self.image_size[1]))
        for name in ("f_scale_range", "k1_range", "k2_range"):
            setattr(self, name, (float(getattr(self, name)[0]), float(getattr(self, name)[1])))
        errors = []
        if self.backbone not in BACKBONES:
            errors.append(f"backbone={self.backbone!r} must be one of {BACKBONES}")
        W, H = self.image_size
        if W <= 0 or H <= 0 or W % 32 or H % 32:
            errors.append(f"image_size={self.image_size} must be positive multiples of 32 (W, H)")
        if not 1 <= self.deconv_layers <= 5:
            errors.append(f"deconv_layers={self.deconv_layers} must be in 1..5")
        for name in ("num_joints", "deconv_channels", "hidden", "calib_hidden"):
            if int(getattr(self, name)) < 1:
                errors.append(f"{name}={getattr(self, name)} must be >= 1")
        if self.num_blocks < 0:
            errors.append(f"num_blocks={self.num_blocks} must be >= 0")
        if not 0.0 <= self.dropout < 1.0:
            errors.append(f"dropout={self.dropout} must be in [0, 1)")
        if not self.softargmax_beta > 0:
            errors.append(f"softargmax_beta={self.softargmax_beta} must be > 0")
        lo, hi = self.f_scale_range
        if not 0 < lo <= 1 <= hi:
            errors.append(f"f_scale_range={self.f_scale_range} must satisfy 0 < low <= 1 <= high")
        if not 0 <= self.principal_range < 0.5:
            errors.append(f"principal_range={self.principal_range} must be in [0, 0.5)")
        for name in ("k1_range", "k2_range"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                errors.append(f"{name}={getattr(self, name)} must have low <= high")
        if not 0 < self.fov_deg <= 220:
            errors.append(f"fov_deg={self.fov_deg} must be in (0, 220]")
        if errors:
            raise ValueError("FisheyeConfig: " + "; ".join(errors))
        # theta_d'(theta) is linear in (k1, k2): the box is valid iff its four corners are.
        for k1 in self.k1_range:
            for k2 in self.k2_range:
                try:
                    check_monotonic((k1, k2), math.radians(self.fov_deg) / 2, fov_deg=self.fov_deg)
                except CameraModelError as exc:
                    raise ValueError(
                        f"FisheyeConfig: k1_range={self.k1_range}, k2_range={self.k2_range} contain lenses "
                        f"that are not monotonic over fov_deg={self.fov_deg}: {exc}"
                    ) from None

    @property
    def heatmap_size(self) -> tuple[int, int]:
        """Heatmap (w, h) in cells: the input size / 32 * 2**deconv_layers (64 x 64 for the paper)."""
        W, H = self.image_size
        scale = 2**self.deconv_layers
        return W // 32 * scale, H // 32 * scale

    @property
    def nominal_focal(self) -> float:
        """f0 (pixels): the equidistant lens whose ``fov_deg`` spans the image width."""
        return equidistant_focal(self.image_size[0], self.fov_deg)

    @classmethod
    def from_sampler(cls, sampler: FisheyeSampler, margin: float = 2.0, **kwargs: Any) -> FisheyeConfig:
        """Config whose calibration ranges cover ``sampler``'s: f and c widened by ``margin``, k exactly."""
        f_lo, f_hi = sampler.f_scale_range
        return cls(image_size=(sampler.width, sampler.height), fov_deg=sampler.fov_deg,
                   f_scale_range=(1 - margin * (1 - f_lo), 1 + margin * (f_hi - 1)),
                   principal_range=margin * sampler.principal_jitter, k1_range=sampler.k1_range,
                   k2_range=sampler.k2_range, **kwargs)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict (tuples become lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FisheyeConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ValueError naming them."""
        reject_unknown_fields(cls, data)
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})

    def architecture_diff(self, other: FisheyeConfig) -> list[str]:
        """``"field: self_value != other_value"`` for every field that differs."""
        a, b = self.to_dict(), other.to_dict()
        return [f"{k}: {a[k]!r} != {b[k]!r}" for k in a if a[k] != b[k]]


# --------------------------------------------------------------------------- coordinates


def pixels_to_normalised(uv: torch.Tensor, image_size: tuple[int, int]) -> torch.Tensor:
    """Pixels (..., 2) (OpenCV convention) -> normalised coordinates: image edges at -1 and +1."""
    W, H = image_size
    scale = uv.new_tensor([2.0 / W, 2.0 / H])
    return (uv + 0.5) * scale - 1.0


def normalised_to_pixels(xy: torch.Tensor, image_size: tuple[int, int]) -> torch.Tensor:
    """Inverse of :func:`pixels_to_normalised`."""
    W, H = image_size
    scale = xy.new_tensor([W / 2.0, H / 2.0])
    return (xy + 1.0) * scale - 0.5


def lifting_inputs(joints_2d: torch.Tensor, visibility: torch.Tensor,
                   image_size: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    """Lifting inputs from ground-truth 2D joints, mimicking what the image model feeds the lifter.

    Args:
        joints_2d: (B, J, 2) pixels of an image of ``image_size`` (W, H).
        visibility: (B, J) label visibility (0 outside the image, 1 occluded, 2 visible).

    Returns:
        ``(xy, conf)``: (B, J, 2) normalised coordinates, set to 0 (the image centre, where the
        soft-argmax of an empty heatmap lands) for joints outside the image, and (B, J)
        confidences, 1 for joints inside the image and 0 outside.
    """
    conf = (visibility > 0).to(joints_2d.dtype)
    xy = pixels_to_normalised(joints_2d, image_size)
    xy = torch.where(conf[..., None] > 0, xy, torch.zeros_like(xy))
    return xy, conf


# --------------------------------------------------------------------------- calibration


class CalibrationParameterisation(nn.Module):
    """Raw (B, 5) network outputs -> (B, 5) [f, cx, cy, k1, k2] in the configured valid ranges.

    f, cx, cy are in pixels of the input image; see the module docstring for the formulas.
    """

    def __init__(self, config: FisheyeConfig) -> None:
        super().__init__()
        W, H = config.image_size
        f0 = config.nominal_focal
        f_lo, f_hi = config.f_scale_range
        k1_lo, k1_hi = config.k1_range
        k2_lo, k2_hi = config.k2_range
        # value = centre + half * tanh(raw); f uses an asymmetric range around f0 via its midpoint
        centre = [f0 * (f_lo + f_hi) / 2, (W - 1) / 2, (H - 1) / 2, (k1_lo + k1_hi) / 2, (k2_lo + k2_hi) / 2]
        half = [f0 * (f_hi - f_lo) / 2, config.principal_range * W, config.principal_range * H,
                (k1_hi - k1_lo) / 2, (k2_hi - k2_lo) / 2]
        # raw = 0 must give the nominal lens: shift the tanh argument so that centre + half*tanh(off) = nominal
        nominal = [f0, (W - 1) / 2, (H - 1) / 2, 0.0, 0.0]
        offset = []
        for c, h, n in zip(centre, half, nominal, strict=True):
            offset.append(math.atanh(max(-0.999, min(0.999, (n - c) / h))) if h > 0 else 0.0)
        self.register_buffer("range_centre", torch.tensor(centre, dtype=torch.float32), persistent=False)
        self.register_buffer("range_half", torch.tensor(half, dtype=torch.float32), persistent=False)
        self.register_buffer("raw_offset", torch.tensor(offset, dtype=torch.float32), persistent=False)

    def forward(self, raw: torch.Tensor) -> torch.Tensor:
        """(B, 5) raw -> (B, 5) [f, cx, cy, k1, k2]."""
        return self.range_centre + self.range_half * torch.tanh(raw + self.raw_offset)

    def normalise(self, calib: torch.Tensor) -> torch.Tensor:
        """(..., 5) calibration -> offsets from the range centres in units of the half ranges."""
        return (calib - self.range_centre) / self.range_half.clamp_min(1e-12)


# --------------------------------------------------------------------------- lifting + calibration


class ResidualLinearBlock(nn.Module):
    """Martinez et al.'s block: x + (Linear-BN-ReLU-Dropout) x 2 (x)."""

    def __init__(self, dim: int, dropout: float) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.Linear(dim, dim), nn.BatchNorm1d(dim), nn.ReLU(inplace=True), nn.Dropout(dropout),
            nn.Linear(dim, dim), nn.BatchNorm1d(dim), nn.ReLU(inplace=True), nn.Dropout(dropout),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, dim) -> (B, dim)."""
        return x + self.body(x)


class LiftingCalibrationNet(nn.Module):
    """2D joints -> 3D joints (camera frame, metres) and fisheye intrinsics; trainable without images.

    Input: normalised 2D joints (B, J, 2) (see :func:`pixels_to_normalised`) and, with
    ``config.use_confidence``, per-joint confidences (B, J) (missing = all ones).
    Output dict: ``joints_3d`` (B, J, 3) metres in the OpenCV camera frame of the image, ``calib``
    (B, 5) [f, cx, cy, k1, k2] (pixels of an image of ``config.image_size``), ``calib_raw`` (B, 5).
    """

    def __init__(self, config: FisheyeConfig) -> None:
        super().__init__()
        self.config = config
        J = config.num_joints
        in_dim = J * (3 if config.use_confidence else 2)
        self.lift_in = nn.Sequential(nn.Linear(in_dim, config.hidden), nn.BatchNorm1d(config.hidden),
                                     nn.ReLU(inplace=True), nn.Dropout(config.dropout))
        self.lift_blocks = nn.Sequential(*[ResidualLinearBlock(config.hidden, config.dropout)
                                           for _ in range(config.num_blocks)])
        self.lift_out = nn.Linear(config.hidden, J * 3)
        # 3D output = lift_out * out_std + out_mean (metres): Martinez-style standardised targets.
        # The statistics are buffers (saved with the weights), set once from training data by
        # set_output_stats (train() does it from its first batch for a fresh model).
        self.register_buffer("out_mean", torch.zeros(J, 3))
        self.register_buffer("out_std", torch.ones(J, 3))
        self.register_buffer("out_stats_set", torch.tensor(False))
        ch = config.calib_hidden
        self.calib_mlp = nn.Sequential(
            nn.Linear(in_dim, ch), nn.BatchNorm1d(ch), nn.ReLU(inplace=True),
            nn.Linear(ch, ch), nn.BatchNorm1d(ch), nn.ReLU(inplace=True),
            nn.Linear(ch, len(CALIB_NAMES)),
        )
        nn.init.zeros_(self.calib_mlp[-1].weight)
        nn.init.zeros_(self.calib_mlp[-1].bias)
        self.calib_param = CalibrationParameterisation(config)

    @torch.no_grad()
    def set_output_stats(self, joints_3d: torch.Tensor, min_std_m: float = 0.01) -> None:
        """Set the 3D output mean and std (per joint and axis) from (N, J, 3) camera-frame joints, metres."""
        x = joints_3d.reshape(-1, self.config.num_joints, 3).to(self.out_mean)
        self.out_mean.copy_(x.mean(dim=0))
        self.out_std.copy_(x.std(dim=0, unbiased=False).clamp_min(min_std_m) if len(x) > 1
                           else torch.full_like(self.out_std, 0.1))
        self.out_stats_set.fill_(True)

    def forward(self, joints_2d_norm: torch.Tensor, confidence: torch.Tensor | None = None,
                calib_extra: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Lift normalised 2D joints; ``calib_extra`` (B, 5) is added to the raw calibration output."""
        B, J, _ = joints_2d_norm.shape
        if J != self.config.num_joints:
            raise ValueError(f"LiftingCalibrationNet: got {J} joints, the model has {self.config.num_joints}")
        parts = [joints_2d_norm.reshape(B, J * 2)]
        if self.config.use_confidence:
            if confidence is None:
                confidence = joints_2d_norm.new_ones(B, J)
            parts.append(confidence.reshape(B, J))
        x = torch.cat(parts, dim=1)
        h = self.lift_blocks(self.lift_in(x))
        joints_3d = self.lift_out(h).reshape(B, J, 3) * self.out_std + self.out_mean
        raw = self.calib_mlp(x)
        if calib_extra is not None:
            raw = raw + calib_extra
        return {"joints_3d": joints_3d, "calib": self.calib_param(raw), "calib_raw": raw}


# --------------------------------------------------------------------------- full network


class FisheyePoseNet(nn.Module):
    """Image -> heatmaps -> soft-argmax 2D -> (3D joints, intrinsics): paper B's network.

    ``forward(image)`` takes (B, 3, H, W) RGB in [0, 1] of exactly ``config.image_size`` (the
    ImageNet normalisation happens inside) and returns a dict: ``heatmaps`` (B, J, h, w),
    ``joints_2d`` (B, J, 2) pixels of the input image, ``joints_2d_norm`` (B, J, 2), ``confidence``
    (B, J), ``joints_3d`` (B, J, 3) metres (OpenCV camera frame), ``calib`` (B, 5) [f, cx, cy, k1,
    k2] and ``calib_raw`` (B, 5). The lifting + calibration part is ``self.lifting``
    (a :class:`LiftingCalibrationNet`; pre-train it on mocap pairs and load its state dict).
    """

    def __init__(self, config: FisheyeConfig) -> None:
        super().__init__()
        self.config = config
        self.backbone = ResNet(config.backbone)
        self.deconv, self.heatmap_head = deconv_head(self.backbone.out_channels, config.deconv_layers,
                                                     config.deconv_channels, config.num_joints)
        self.lifting = LiftingCalibrationNet(config)
        self.image_calib: nn.Module | None = None
        if config.calib_image_features:
            self.image_calib = nn.Sequential(nn.Linear(self.backbone.out_channels, config.calib_hidden),
                                             nn.ReLU(inplace=True), nn.Linear(config.calib_hidden, len(CALIB_NAMES)))
            nn.init.zeros_(self.image_calib[-1].weight)
            nn.init.zeros_(self.image_calib[-1].bias)
        self.register_buffer("mean", torch.tensor(_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, image: torch.Tensor) -> dict[str, torch.Tensor]:
        """See the class docstring."""
        W, H = self.config.image_size
        if image.ndim != 4 or image.shape[1] != 3 or tuple(image.shape[2:]) != (H, W):
            raise ValueError(f"FisheyePoseNet: expected images (B, 3, {H}, {W}), got {tuple(image.shape)}; "
                             "resize/crop the image and its intrinsics to the network input first")
        feats = self.backbone((image - self.mean) / self.std)
        heatmaps = self.heatmap_head(self.deconv(feats))
        coords, conf = soft_argmax(heatmaps, self.config.softargmax_beta)
        uv = heatmap_to_pixels(coords, self.config.heatmap_size, self.config.image_size)
        xy = pixels_to_normalised(uv, self.config.image_size)
        lift_xy, lift_conf = (xy.detach(), conf.detach()) if self.config.detach_2d else (xy, conf)
        extra = None if self.image_calib is None else self.image_calib(feats.mean(dim=(2, 3)))
        out = self.lifting(lift_xy, lift_conf, calib_extra=extra)
        out.update({"heatmaps": heatmaps, "joints_2d": uv, "joints_2d_norm": xy, "confidence": conf})
        return out


MODEL_KINDS = ("lifting", "full")


def build_model(kind: str, config: FisheyeConfig) -> nn.Module:
    """``"lifting"`` -> :class:`LiftingCalibrationNet`, ``"full"`` -> :class:`FisheyePoseNet`."""
    if kind == "lifting":
        return LiftingCalibrationNet(config)
    if kind == "full":
        return FisheyePoseNet(config)
    raise ValueError(f"model kind {kind!r} must be one of {MODEL_KINDS}")


def model_kind(model: nn.Module) -> str:
    """The kind name of a model built by :func:`build_model`."""
    if isinstance(model, FisheyePoseNet):
        return "full"
    if isinstance(model, LiftingCalibrationNet):
        return "lifting"
    raise TypeError(f"not a fisheye model: {type(model).__name__}")


__all__ = [
    "CALIB_NAMES", "MODEL_KINDS", "CalibrationParameterisation", "FisheyeConfig", "FisheyePoseNet",
    "LiftingCalibrationNet", "build_model", "lifting_inputs", "model_kind",
    "normalised_to_pixels", "pixels_to_normalised"
]
