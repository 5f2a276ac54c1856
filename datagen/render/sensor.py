"""Sensor and camera effects applied to a rendered image (bpy-free: numpy + OpenCV).

A render is an ideal camera: linear Rec.709 radiance, no noise, no lens falloff, no compression.
:func:`apply_sensor` turns it into what a real camera would have written, in the order of a
camera pipeline (docs/rendering.md, "Sensor effects"):

1. **exposure** (scene, linear light): ``x * 2**exposure_ev``.
2. **vignetting** (lens, linear): ``x * (1 - vignetting * rho**2)``, rho the normalised radius
   (:func:`normalised_radius`: pinhole, distance from the principal point over its largest
   value in the image; fisheye, angle from the optical axis over half the field of view).
3. **chromatic aberration** (lens, linear; fisheye lenses): the red channel magnified and the
   blue one shrunk radially about the principal point, by ``chromatic_aberration_px`` pixels at
   the image-circle edge (green unchanged), with ``cv2.remap``.
4. **sensor noise** (linear, Poisson-Gaussian): ``y = P(x / noise_gain) * noise_gain + N(0, read_noise**2)``
   per channel and pixel, so ``Var(y) = noise_gain * x + read_noise**2``: ``noise_gain`` is the linear
   value of one photo-electron (1 / electrons at linear 1.0, higher at a higher ISO), ``read_noise`` the
   read-noise standard deviation in linear units.
5. **white balance** (ISP, linear): per-channel gains :func:`white_balance_gains` of a camera
   white-balanced for an illuminant of ``white_balance_k`` kelvin and ``tint`` (green-magenta), relative
   to the render's white (:data:`REFERENCE_K`); the gains keep the luminance of grey.
6. **to display**: the sRGB OETF to 8 bits (:func:`datagen.render.conversions.linear_to_srgb8`).
7. **JPEG** (``jpeg_quality`` 1..100, 0 = none): encoded with ``cv2.imencode`` and decoded again;
   the dataset keeps its lossless ``images/ID.png``, which then holds the decoded JPEG pixels.

The effects change pixels only: labels stay those of the ideal camera. Chromatic aberration moves
the red and blue channels, not the geometry: labels refer to the green channel and the optical
centre (which stays fixed). Every random value (the noise) comes from ``SensorParams.seed``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import cv2
import numpy as np

from datagen.core.cameras import CameraModel, Pinhole
from datagen.render.conversions import blackbody_rgb, linear_to_srgb8
from datagen.render.warp import pixel_grid

#: The colour temperature (kelvin) a render's light is white at: white balance for it changes nothing.
REFERENCE_K = 6500.0
#: Rec.709 luminance weights (linear RGB).
LUMA = np.array([0.2126, 0.7152, 0.0722])
#: The order :func:`apply_sensor` applies the effects in (recorded in labels).
ORDER = ("exposure", "vignetting", "chromatic_aberration", "noise", "white_balance", "srgb", "jpeg")


@dataclass(frozen=True)
class SensorParams:
    """The sensor effects of one sample (neutral values: the effect is off).

    Attributes:
        exposure_ev: exposure shift in stops (EV): linear values times ``2**exposure_ev``.
        white_balance_k: illuminant (kelvin) the camera white-balances for; :data:`REFERENCE_K` = none.
        tint: green-magenta tint of the white balance (positive: greener); 0 = none.
        vignetting: light lost at normalised radius 1 (0 = none, < 1).
        chromatic_aberration_px: radial red/blue shift at the image-circle edge, pixels (0 = none).
        noise_gain: linear value of one photo-electron (shot noise; 0 = none).
        read_noise: read-noise standard deviation, linear units (0 = none).
        jpeg_quality: JPEG quality 1..100; 0 = not compressed.
        seed: seed of the noise.
    """

    exposure_ev: float = 0.0
    white_balance_k: float = REFERENCE_K
    tint: float = 0.0
    vignetting: float = 0.0
    chromatic_aberration_px: float = 0.0
    noise_gain: float = 0.0
    read_noise: float = 0.0
    jpeg_quality: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 <= self.vignetting < 1.0:
            raise ValueError(f"SensorParams: vignetting must be in [0, 1), got {self.vignetting}")
        if self.noise_gain < 0 or self.read_noise < 0:
            raise ValueError(f"SensorParams: noise_gain and read_noise must be >= 0, got "
                             f"{self.noise_gain}, {self.read_noise}")
        if not (self.jpeg_quality == 0 or 1 <= self.jpeg_quality <= 100):
            raise ValueError(f"SensorParams: jpeg_quality must be 0 (none) or 1..100, got {self.jpeg_quality}")
        if not 1000.0 <= self.white_balance_k <= 40000.0:
            raise ValueError(f"SensorParams: white_balance_k must be in [1000, 40000] K, got {self.white_balance_k}")

    @property
    def is_neutral(self) -> bool:
        """True when no effect changes the image (the 8-bit sRGB image is the plain conversion)."""
        return self == SensorParams(seed=self.seed)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict (what the label's ``sensor`` field holds, with ``order``)."""
        return {**asdict(self), "order": list(ORDER)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SensorParams:
        """Inverse of :meth:`to_dict` (unknown keys such as ``order`` are ignored; missing ones neutral)."""
        names = {f.name for f in fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        if "jpeg_quality" in kw:
            kw["jpeg_quality"] = int(kw["jpeg_quality"])
        if "seed" in kw:
            kw["seed"] = int(kw["seed"])
        return cls(**kw)


# =========================================================================== the single effects


def exposure(linear: np.ndarray, ev: float) -> np.ndarray:
    """Linear radiance times ``2**ev`` (``ev`` in stops)."""
    return np.asarray(linear, dtype=np.float32) * np.float32(2.0 ** ev)


def white_balance_gains(kelvin: float, tint: float = 0.0, reference_k: float = REFERENCE_K) -> np.ndarray:
    """(3,) linear RGB gains of a camera white-balanced for a black-body illuminant of ``kelvin``.

    The gains neutralise that illuminant relative to ``reference_k``: a grey surface lit by ``kelvin``
    (linear RGB proportional to ``blackbody_rgb(kelvin) / blackbody_rgb(reference_k)``) comes out grey.
    ``tint`` multiplies the green gain by ``1 + tint``. Normalised so that grey keeps its Rec.709
    luminance (white balance does not change the exposure).
    """
    gains = np.asarray(blackbody_rgb(reference_k)) / np.asarray(blackbody_rgb(kelvin))
    gains[1] *= 1.0 + float(tint)
    return gains / float(LUMA @ gains)


def white_balance(linear: np.ndarray, kelvin: float, tint: float = 0.0) -> np.ndarray:
    """Linear RGB (H, W, 3) times :func:`white_balance_gains` (``kelvin``, ``tint``)."""
    return np.asarray(linear, dtype=np.float32) * white_balance_gains(kelvin, tint).astype(np.float32)


def _principal_point(model: CameraModel) -> tuple[float, float]:
    return float(model.cx), float(model.cy)


def normalised_radius(model: CameraModel) -> np.ndarray:
    """(H, W) radius rho in [0, 1] of each pixel for vignetting, of the labelled camera ``model``.

    Pinhole: distance from the principal point (cx, cy), pixels, over its largest value in the image.
    Fisheye (any other model): the angle theta of the pixel's ray from the optical axis over half the
    field of view (``model.fov_deg``; else the largest theta in the image); pixels beyond: 1.
    """
    W, H = int(model.width), int(model.height)
    pix = pixel_grid(W, H).reshape(-1, 2)
    cx, cy = _principal_point(model)
    if isinstance(model, Pinhole):
        r = np.hypot(pix[:, 0] - cx, pix[:, 1] - cy)
        return (r / r.max()).reshape(H, W)
    rays = np.asarray(model.unproject(pix), dtype=np.float64)
    theta = np.arctan2(np.hypot(rays[:, 0], rays[:, 1]), rays[:, 2])
    fov = getattr(model, "fov_deg", None)
    half = math.radians(float(fov)) / 2 if fov else float(np.nanmax(theta))
    rho = np.where(np.isfinite(theta), theta / half, 1.0)
    return np.clip(rho, 0.0, 1.0).reshape(H, W)


def vignetting(linear: np.ndarray, rho: np.ndarray, strength: float) -> np.ndarray:
    """Linear RGB times the falloff ``1 - strength * rho**2`` (rho: :func:`normalised_radius`)."""
    falloff = (1.0 - float(strength) * np.asarray(rho, dtype=np.float64) ** 2).astype(np.float32)
    return np.asarray(linear, dtype=np.float32) * falloff[..., None]


def edge_radius(model: CameraModel, valid: np.ndarray | None = None) -> float:
    """Radius (pixels) from the principal point of the image-circle edge: the farthest valid pixel
    (every pixel when ``valid`` is None)."""
    W, H = int(model.width), int(model.height)
    pix = pixel_grid(W, H).reshape(H, W, 2)
    cx, cy = _principal_point(model)
    r = np.hypot(pix[..., 0] - cx, pix[..., 1] - cy)
    return float(r[valid].max() if valid is not None and valid.any() else r.max())


def chromatic_aberration(linear: np.ndarray, centre: tuple[float, float], radius_px: float,
                         shift_px: float) -> np.ndarray:
    """Lateral chromatic aberration: red magnified, blue shrunk about ``centre`` (OpenCV pixels).

    A point at radius r from ``centre`` moves radially by ``+shift_px * r / radius_px`` in red and by
    ``-shift_px * r / radius_px`` in blue (bilinear ``cv2.remap``); green is unchanged.
    """
    img = np.asarray(linear, dtype=np.float32)
    if shift_px == 0.0:
        return img.copy()
    H, W = img.shape[:2]
    xs, ys = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    out = img.copy()
    for channel, sign in ((0, 1.0), (2, -1.0)):
        scale = 1.0 + sign * float(shift_px) / float(radius_px)
        mx = (centre[0] + (xs - centre[0]) / scale).astype(np.float32)
        my = (centre[1] + (ys - centre[1]) / scale).astype(np.float32)
        out[..., channel] = cv2.remap(img[..., channel], mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                      borderValue=0.0)
    return out


def sensor_noise(linear: np.ndarray, gain: float, read_noise: float, rng: np.random.Generator) -> np.ndarray:
    """Poisson-Gaussian noise: ``P(max(x, 0) / gain) * gain + N(0, read_noise**2)``, then clipped at 0.

    Before the clip, mean x and variance ``gain * x + read_noise**2`` (linear units).
    """
    x = np.maximum(np.asarray(linear, dtype=np.float64), 0.0)
    y = rng.poisson(x / gain) * gain if gain > 0 else x
    if read_noise > 0:
        y = y + rng.normal(0.0, float(read_noise), size=x.shape)
    return np.maximum(y, 0.0).astype(np.float32)


def jpeg(srgb8: np.ndarray, quality: int) -> np.ndarray:
    """(H, W, 3) uint8 RGB through a JPEG of ``quality`` (``cv2.imencode``), decoded again."""
    bgr = np.ascontiguousarray(np.asarray(srgb8, dtype=np.uint8)[..., ::-1])
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError(f"cv2.imencode failed to write a JPEG of quality {quality}")
    return np.ascontiguousarray(cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1])


# =========================================================================== the pipeline


def apply_linear(linear: np.ndarray, params: SensorParams, model: CameraModel,
                 valid: np.ndarray | None = None) -> np.ndarray:
    """Steps 1-5 of the module docstring on linear RGB (H, W, 3) of the labelled camera ``model``.

    Pixels outside ``valid`` (a fisheye's field of view) stay 0. Chromatic aberration only
    applies to fisheye models (pinhole: ignored).
    """
    x = np.asarray(linear, dtype=np.float32)
    if params.exposure_ev:
        x = exposure(x, params.exposure_ev)
    if params.vignetting:
        x = vignetting(x, normalised_radius(model), params.vignetting)
    if params.chromatic_aberration_px and not isinstance(model, Pinhole):
        x = chromatic_aberration(x, _principal_point(model), edge_radius(model, valid),
                                 params.chromatic_aberration_px)
    if params.noise_gain or params.read_noise:
        x = sensor_noise(x, params.noise_gain, params.read_noise, np.random.default_rng([int(params.seed), 1]))
    if params.white_balance_k != REFERENCE_K or params.tint:
        x = white_balance(x, params.white_balance_k, params.tint)
    if valid is not None:
        x = np.where(np.asarray(valid)[..., None], x, 0.0).astype(np.float32)
    return x


def apply_sensor(linear: np.ndarray, params: SensorParams, model: CameraModel,
                 valid: np.ndarray | None = None) -> np.ndarray:
    """The 8-bit sRGB image (H, W, 3) a camera with ``params`` writes of linear radiance ``linear``:
    every step of the module docstring, in order. Neutral params: exactly ``linear_to_srgb8(linear)``."""
    srgb = linear_to_srgb8(apply_linear(linear, params, model, valid))
    if params.jpeg_quality:
        srgb = jpeg(srgb, params.jpeg_quality)
        if valid is not None:  # the JPEG's ringing stays inside the image circle
            srgb[~np.asarray(valid)] = 0
    return srgb


__all__ = [
    "ORDER",
    "REFERENCE_K",
    "SensorParams",
    "apply_linear",
    "apply_sensor",
    "chromatic_aberration",
    "edge_radius",
    "exposure",
    "jpeg",
    "normalised_radius",
    "sensor_noise",
    "vignetting",
    "white_balance",
    "white_balance_gains",
]
