"""Colour and depth conversions (bpy-free): linear <-> sRGB, hex colours, ray distance <-> camera z."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

# =========================================================================== pass post-processing


def linear_to_srgb8(rgb: np.ndarray) -> np.ndarray:
    """8-bit sRGB (H, W, 3) from linear Rec.709 radiance: the sRGB OETF, clipped to [0, 1], rounded.

    Equals Blender's ``Standard`` view transform (exposure 0, gamma 1, no look), without dither.
    """
    x = np.clip(np.asarray(rgb, dtype=np.float64), 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
    return np.round(s * 255.0).astype(np.uint8)


def ray_z(rays: np.ndarray) -> np.ndarray:
    """z component of unit rays (..., 3): camera z of a point at ray distance 1."""
    rays = np.asarray(rays, dtype=np.float64)
    return rays[..., 2] / np.linalg.norm(rays, axis=-1)


def camera_z_from_ray_distance(distance: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """Camera z (OpenCV frame, metres) = ray distance * z of the unit ray; inf stays inf.

    z is negative for surfaces behind the image plane (fisheye, theta > 90 degrees).
    """
    d = np.asarray(distance, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        z = d * ray_z(rays)
    return np.where(np.isfinite(d), z, np.inf).astype(np.float32)


def ray_distance_from_camera_z(z: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """Ray distance (metres) = camera z / z of the unit ray (pinhole rays: z > 0); inf stays inf."""
    z = np.asarray(z, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        d = z / ray_z(rays)
    return np.where(np.isfinite(z), d, np.inf).astype(np.float32)


def srgb_to_linear(c: Sequence[float]) -> tuple[float, float, float]:
    """sRGB (0..1, display-encoded) to linear RGB (IEC 61966-2-1), what Blender colour sockets take."""
    out = []
    for x in c[:3]:
        x = float(x)
        out.append(x / 12.92 if x <= 0.04045 else ((x + 0.055) / 1.055) ** 2.4)
    return out[0], out[1], out[2]


def hex_to_linear(h: str) -> tuple[float, float, float]:
    """``"rrggbb"`` sRGB hex to linear RGB."""
    h = h.lstrip("#")
    return srgb_to_linear([int(h[i:i + 2], 16) / 255.0 for i in (0, 2, 4)])


def blackbody_rgb(kelvin: float) -> tuple[float, float, float]:
    """Approximate linear RGB (max 1) of a black body at ``kelvin`` (Tanner Helland's fit, 1000-40000 K)."""
    t = max(1000.0, min(40000.0, kelvin)) / 100.0
    r = 255.0 if t <= 66 else 329.698727446 * (t - 60) ** -0.1332047592
    g = 99.4708025861 * math.log(t) - 161.1195681661 if t <= 66 else 288.1221695283 * (t - 60) ** -0.0755148492
    b = 255.0 if t >= 66 else (0.0 if t <= 19 else 138.5177312231 * math.log(t - 10) - 305.0447927307)
    srgb = [min(max(c, 0.0), 255.0) / 255.0 for c in (r, g, b)]
    lin = [c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4 for c in srgb]
    m = max(lin)
    return (lin[0] / m, lin[1] / m, lin[2] / m)
