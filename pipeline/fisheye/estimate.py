"""Run the full fisheye model on one image and build an estimate-file dict (DESIGN.md "Estimate file").

    model, data = load_model("models/fisheye/fisheye_r18.pt", kind="full")
    est = estimate_image(model, read_image("ego.png"), image="ego.png",
                         confidence_threshold=confidence_threshold(data.meta))
    atomic_write_json("ego.estimate.json", est)

Images of any size: the image is **letterboxed** to a square (black bars added symmetrically on
the shorter side; head-mounted fisheye frames already have black corners) and resized to the
network input (``config.image_size``), so the lens keeps its aspect (fx = fy, as in training).
The 2D joints and predicted intrinsics are mapped back to the original pixels exactly: a
uniform scale ``s`` and an offset, ``u = (u_net + 0.5) / s - 0.5 - pad_x`` (the same for the
principal point; fx, fy divide by ``s``; the distortion k1, k2 does not change under a uniform
scaling of pixels). The 3D joints do not change.

No person / unusable image: the network always outputs a pose, so the estimate carries
``low_confidence`` (True when the mean heatmap peak is below ``confidence_threshold``, which
the training recipe measures on its test renders and stores in the checkpoint JSON) and a
``reason``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np
import torch

from datagen.mocap import load_target
from pipeline.fisheye.model import FisheyePoseNet


def confidence_threshold(meta: dict[str, Any] | None, default: float = 0.0) -> float:
    """The low-confidence threshold stored in a checkpoint's JSON (``metrics.confidence_threshold``)."""
    metrics = (meta or {}).get("metrics") or {}
    value = metrics.get("confidence_threshold", default)
    return float(value) if isinstance(value, (int, float)) else default


def letterbox(rgb: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, float, int, int]:
    """Pad ``rgb`` (H, W, 3) with black to the aspect of ``size`` (W0, H0), centred, then resize to it.

    The padding is whole pixels (left/top get the smaller half). Returns ``(image, s, pad_x, pad_y)``
    with network pixel = (pixel + pad + 0.5) * s - 0.5.
    """
    H, W = rgb.shape[:2]
    W0, H0 = size
    Wp, Hp = max(W, int(np.ceil(H * W0 / H0))), max(H, int(np.ceil(W * H0 / W0)))
    pad_x, pad_y = (Wp - W) // 2, (Hp - H) // 2
    padded = cv2.copyMakeBorder(rgb, pad_y, Hp - H - pad_y, pad_x, Wp - W - pad_x, cv2.BORDER_CONSTANT, value=0)
    s = W0 / Wp
    if (Wp, Hp) != (W0, H0):
        padded = cv2.resize(padded, (W0, H0), interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
    return padded, s, pad_x, pad_y


def sample_to_input(sample: dict[str, Any], image_size: tuple[int, int]) -> dict[str, Any]:
    """A :class:`pipeline.common.dataset.PoseDataset` sample letterboxed to the network input
    (``PoseDataset(transform=...)``).

    The image goes through :func:`letterbox`; ``joints_2d``, ``intrinsics`` (fx, fy, cx, cy) and
    ``image_size`` follow the same mapping; 3D labels and distortion are unchanged.
    """
    out = dict(sample)
    W, H = (int(v) for v in sample["image_size"])
    if (W, H) == tuple(image_size):
        return out
    if "image" in sample:
        rgb = (sample["image"].permute(1, 2, 0).numpy() * 255.0).round().astype(np.uint8)
        boxed, s, px, py = letterbox(rgb, image_size)
        out["image"] = torch.from_numpy(np.ascontiguousarray(boxed.transpose(2, 0, 1))).float() / 255.0
    else:
        _, s, px, py = letterbox(np.zeros((H, W, 3), np.uint8), image_size)
    pad = torch.tensor([px, py], dtype=sample["joints_2d"].dtype)
    out["joints_2d"] = (sample["joints_2d"] + pad + 0.5) * s - 0.5
    intr = sample["intrinsics"].clone()
    intr[0:2] *= s
    intr[2:4] = (intr[2:4] + pad.to(intr.dtype) + 0.5) * s - 0.5
    out["intrinsics"] = intr
    out["image_size"] = torch.tensor(list(image_size), dtype=sample["image_size"].dtype)
    return out


@torch.no_grad()
def estimate_image(model: FisheyePoseNet, rgb: np.ndarray, image: str | None = None,
                   camera: dict[str, Any] | None = None, confidence_threshold: float = 0.0) -> dict[str, Any]:
    """The estimate dict for an (H, W, 3) uint8 RGB image (``datagen.estimate_file`` format).

    Keys: ``estimator`` ("fisheye"), ``image`` (as given: absolute, or relative to the estimate
    file's folder; None for none), ``joint_names``, ``joints_2d`` (J x 2 pixels of the given image,
    OpenCV convention), ``joints_3d_cam`` (J x 3 metres, OpenCV camera frame), ``camera`` and
    ``scores`` (J heatmap maxima in [0, 1]), plus ``predicted_camera``: the network's lens as a
    ``datagen.core.cameras.from_dict`` spec of the given image (kannala_brandt, fx, fy, cx, cy,
    k = [k1, k2, 0, 0], width, height, fov_deg), ``low_confidence`` and ``reason``. ``camera`` is
    that prediction, or the ``camera`` argument (a known calibration of the input image, e.g. the
    add-on's ``--camera``) when given; the 3D joints are the network's either way (paper B uses
    its calibration only in training).
    """
    return estimate_images(model, [rgb], [image], camera, confidence_threshold)[0]


def _check_rgb(rgb: np.ndarray, camera: dict[str, Any] | None) -> np.ndarray:
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[0] < 1 or rgb.shape[1] < 1:
        raise ValueError(f"estimate_image: expected an (H, W, 3) RGB image, got shape {rgb.shape}")
    H, W = rgb.shape[:2]
    if camera is not None and (camera.get("width"), camera.get("height")) != (W, H):
        raise ValueError(f"estimate_image: the given camera is {camera.get('width')}x{camera.get('height')}, "
                         f"the image {W}x{H}")
    return rgb


@torch.no_grad()
def estimate_images(model: FisheyePoseNet, rgbs: Sequence[np.ndarray], images: Sequence[str | None] | None = None,
                    camera: dict[str, Any] | None = None, confidence_threshold: float = 0.0) -> list[dict[str, Any]]:
    """:func:`estimate_image` for a batch of images (any sizes: each is letterboxed on its own) in one
    forward pass; returns one estimate dict per image, in order."""
    if not isinstance(model, FisheyePoseNet):
        raise TypeError(f"estimate_image needs the full model (FisheyePoseNet), got {type(model).__name__}")
    if not len(rgbs):
        return []
    camera = dict(camera) if camera is not None else None
    rgbs = [_check_rgb(r, camera) for r in rgbs]
    images = list(images) if images is not None else [None] * len(rgbs)
    boxed = [letterbox(r, model.config.image_size) for r in rgbs]
    batch = np.stack([b[0] for b in boxed])
    scale = 1.0 / 255.0 if batch.dtype == np.uint8 else 1.0
    # NHWC memory (channels_last): the same values, ~20 % faster CPU convolutions (measured here at 128 px)
    x = torch.from_numpy(batch).permute(0, 3, 1, 2).float().mul_(scale).contiguous(memory_format=torch.channels_last)
    device = next(model.parameters()).device
    was_training = model.training
    model.eval()
    out = model(x.to(device))
    if was_training:
        model.train()
    names = list(load_target(model.config.joint_set).joint_names)
    uv_all = out["joints_2d"].double().cpu()
    calib_all = out["calib"].double().cpu()
    j3_all = out["joints_3d"].double().cpu()
    conf_all = out["confidence"].double().cpu()
    results = []
    for i, (rgb, (_, s, pad_x, pad_y)) in enumerate(zip(rgbs, boxed, strict=True)):
        H, W = rgb.shape[:2]
        pad = torch.tensor([pad_x, pad_y], dtype=torch.float64)
        uv = (uv_all[i] + 0.5) / s - 0.5 - pad
        f, cx, cy, k1, k2 = calib_all[i].tolist()
        predicted = {"model": "kannala_brandt", "fx": f / s, "fy": f / s, "cx": (cx + 0.5) / s - 0.5 - pad_x,
                     "cy": (cy + 0.5) / s - 0.5 - pad_y, "k": [k1, k2, 0.0, 0.0], "width": int(W), "height": int(H),
                     "fov_deg": float(model.config.fov_deg)}
        scores = conf_all[i]
        mean_score = float(scores.mean())
        blank = float(rgb.std()) < 1.0
        low = bool(mean_score < confidence_threshold) or blank
        reason = ""
        if blank:
            reason = "the image is blank (constant colour)"
        elif low:
            reason = (f"mean heatmap peak {mean_score:.3f} is below the model's threshold "
                      f"{confidence_threshold:.3f} (no person, or one the network was not trained for)")
        results.append({
            "estimator": "fisheye",
            "image": images[i],
            "joint_names": names,
            "joints_2d": uv.tolist(),
            "joints_3d_cam": j3_all[i].tolist(),
            "camera": camera if camera is not None else predicted,
            "scores": scores.tolist(),
            "predicted_camera": predicted,
            "low_confidence": low,
            "reason": reason,
        })
    return results


def median_lens(cameras: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """One lens for a clip: the per-parameter median (fx, fy, cx, cy, k) of per-frame predictions
    (pixels; a real camera's calibration does not change over a clip). The median of valid
    Kannala-Brandt lenses inside the network's bounded box is inside that box too."""
    if not cameras:
        raise ValueError("median_lens: no predicted lens")
    out = dict(cameras[0])
    for key in ("fx", "fy", "cx", "cy"):
        out[key] = float(np.median([c[key] for c in cameras]))
    out["k"] = np.median(np.array([c["k"] for c in cameras], dtype=np.float64), axis=0).tolist()
    return out


__all__ = ["confidence_threshold", "estimate_image", "estimate_images", "letterbox", "median_lens", "sample_to_input"]
