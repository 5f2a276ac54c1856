"""Backplates (bpy-free): a photo behind the rendered body, composited in linear light.

A backplate sample is rendered with a transparent film (the world lights the body but camera rays
that miss every object give alpha 0); :func:`composite_over` then puts the render over the photo,
``rgb = render + (1 - alpha) * photo`` in linear Rec.709 (the render is premultiplied), and back
through the sRGB OETF. Where nothing was rendered (alpha 0) the image is the photo's own 8-bit
value exactly; depth there is empty (0 in the dataset) and the mask 0. The photo is cover-fitted to
the image (scaled to cover it, cropped where the plan says: :func:`fit_photo`).

:func:`hdri_backplates` makes photo-like backplates from equirectangular HDRIs (perspective crops,
tone-mapped): photos for tests and measurements that are not anyone's evaluation photos.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from datagen.render.conversions import linear_to_srgb8

os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")


def srgb8_to_linear(rgb8: np.ndarray) -> np.ndarray:
    """Linear Rec.709 (float32) from 8-bit sRGB (the inverse of :func:`linear_to_srgb8` on its 256 levels)."""
    x = np.asarray(rgb8, dtype=np.float64) / 255.0
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(np.float32)


def read_photo(path: str | Path) -> np.ndarray:
    """An 8-bit RGB photo (H, W, 3) from a .jpg/.png file."""
    import cv2

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"backplate {path}: cannot read the image")
    return np.ascontiguousarray(bgr[..., ::-1])


def fit_photo(photo: np.ndarray, width: int, height: int, crop: Sequence[float] = (0.5, 0.5)) -> np.ndarray:
    """``photo`` (H0, W0, 3 uint8) scaled uniformly to cover ``width`` x ``height`` pixels and cropped:
    ``crop`` = (x, y) in [0, 1], the crop's place within the slack (0.5, 0.5: centred)."""
    import cv2

    H0, W0 = photo.shape[:2]
    s = max(width / W0, height / H0)
    w, h = max(width, math.ceil(W0 * s)), max(height, math.ceil(H0 * s))
    scaled = photo if (w, h) == (W0, H0) else cv2.resize(photo, (w, h), interpolation=cv2.INTER_AREA)
    x0, y0 = round(float(crop[0]) * (w - width)), round(float(crop[1]) * (h - height))
    return np.ascontiguousarray(scaled[y0:y0 + height, x0:x0 + width])


def composite_over(rgb_linear: np.ndarray, alpha: np.ndarray, photo: np.ndarray,
                   valid: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(8-bit sRGB, linear) of the premultiplied render ``rgb_linear`` (H, W, 3) with coverage ``alpha`` (H, W)
    over the 8-bit photo (H, W, 3); pixels outside ``valid`` (a fisheye's image circle) stay black."""
    a = np.clip(np.asarray(alpha, dtype=np.float32), 0.0, 1.0)[..., None]
    lin = np.asarray(rgb_linear, dtype=np.float32) + (1.0 - a) * srgb8_to_linear(photo)
    if valid is not None:
        lin = np.where(np.asarray(valid)[..., None], lin, 0.0).astype(np.float32)
    rgb8 = linear_to_srgb8(lin)
    exact = (a[..., 0] <= 0.0) if valid is None else (a[..., 0] <= 0.0) & np.asarray(valid)
    rgb8[exact] = photo[exact]  # the photo itself where nothing was rendered (no round trip)
    return rgb8, lin


def equirect_crop(hdri: np.ndarray, yaw: float, pitch: float, hfov: float, width: int, height: int) -> np.ndarray:
    """A pinhole view (``width`` x ``height``, horizontal fov ``hfov`` radians) into an equirectangular
    image (Blender's mapping: u = -atan2(y, x) / 2 pi + 0.5, v = atan2(z, |xy|) / pi + 0.5, row 0 = top),
    looking at azimuth ``yaw`` and elevation ``pitch`` (radians); nearest-neighbour samples."""
    H0, W0 = hdri.shape[:2]
    f = (width / 2) / math.tan(hfov / 2)
    u, v = np.meshgrid(np.arange(width) - (width - 1) / 2, np.arange(height) - (height - 1) / 2)
    fwd = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)])
    right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    up = np.cross(right, fwd)
    d = f * fwd + u[..., None] * right - v[..., None] * up
    uu = (0.5 - np.arctan2(d[..., 1], d[..., 0]) / (2 * math.pi)) % 1.0
    vv = np.arctan2(d[..., 2], np.hypot(d[..., 0], d[..., 1])) / math.pi + 0.5
    cols = np.clip((uu * W0).astype(int), 0, W0 - 1)
    rows = np.clip(((1.0 - vv) * H0).astype(int), 0, H0 - 1)
    return hdri[rows, cols]


def hdri_backplates(hdri_paths: Sequence[str | Path], out_dir: str | Path, n: int, width: int = 320,
                    height: int = 240, seed: int = 0) -> list[Path]:
    """Write ``n`` photo-like PNG backplates (``width`` x ``height``): random perspective crops (60-80 deg
    horizontal fov, near the horizon) of the HDRIs, exposed so that their median is mid-grey and
    through the sRGB OETF. Returns the files written (``out_dir``/backplate_NNN.png)."""
    import cv2

    rng = np.random.default_rng(seed)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    images = []
    for p in hdri_paths:
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise ValueError(f"{p}: cannot read the HDRI")
        images.append(np.ascontiguousarray(img[..., 2::-1]).astype(np.float32))
    files = []
    for i in range(n):
        hdri = images[i % len(images)]
        view = equirect_crop(hdri, float(rng.uniform(0, 2 * math.pi)), float(rng.uniform(-0.05, 0.25)),
                             math.radians(float(rng.uniform(60, 80))), width, height)
        view = view * (0.18 / max(float(np.median(view)), 1e-6))
        path = out / f"backplate_{i:03d}.png"
        cv2.imwrite(str(path), linear_to_srgb8(view)[..., ::-1])
        files.append(path)
    return files
