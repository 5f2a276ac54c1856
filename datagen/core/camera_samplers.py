"""Random camera models for a dataset: fisheye and pinhole samplers (bpy-free)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from datagen.core.cameras import (
    MAX_FISHEYE_FOV_DEG,
    CameraModel,
    CameraModelError,
    Equidistant,
    KannalaBrandt,
    Pinhole,
    check_monotonic,
    equidistant_focal,
    monotonic_k1k2,
)

# --------------------------------------------------------------------------- random cameras


@dataclass(frozen=True)
class FisheyeSampler:
    """Paper-B-style random fisheye intrinsics: f, cx, cy, k1, k2 (k3 = k4 = 0).

    Paper B adds "different levels of distortion" to xR-EgoPose with
    theta_d = theta (1 + k1 theta^2 + k2 theta^4) but gives no ranges; these defaults
    are our choice (docs/cameras.md): around an equidistant lens whose ``fov_deg``
    spans the image width, f varies by ``f_scale_range``, the principal point moves
    by up to ``principal_jitter`` of the image size, and k1, k2 are uniform in their
    ranges. A draw whose theta_d(theta) is not monotonic over the field of view is
    rejected and redrawn, so every sample is a valid lens.

    Attributes:
        width, height: image size (pixels).
        fov_deg: nominal full field of view (degrees) of the equidistant base lens,
            also the field of view of the sampled model.
        f_scale_range: multiplicative range for f around the equidistant focal length.
        principal_jitter: max |cx - (W-1)/2| as a fraction of W (same for cy, H).
        k1_range, k2_range: uniform ranges for k1 and k2.
    """

    width: int = 256
    height: int = 256
    fov_deg: float = 190.0
    f_scale_range: tuple[float, float] = (0.9, 1.1)
    principal_jitter: float = 0.03
    k1_range: tuple[float, float] = (-0.06, 0.06)
    k2_range: tuple[float, float] = (-0.01, 0.01)

    def __post_init__(self) -> None:
        if not 0 < self.fov_deg <= MAX_FISHEYE_FOV_DEG:
            raise CameraModelError(f"FisheyeSampler: fov_deg={self.fov_deg} must be in (0, {MAX_FISHEYE_FOV_DEG:g}]")
        for name in ("f_scale_range", "k1_range", "k2_range"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise CameraModelError(f"FisheyeSampler: {name}={(lo, hi)} must have low <= high")
        if self.f_scale_range[0] <= 0:
            raise CameraModelError(f"FisheyeSampler: f_scale_range={self.f_scale_range} must be > 0")
        if not 0 <= self.principal_jitter < 0.5:
            raise CameraModelError(f"FisheyeSampler: principal_jitter={self.principal_jitter} must be in [0, 0.5)")
        # Validate the ranges: the worst corners must be monotonic lenses, otherwise
        # rejection sampling could loop forever or bias the draw strongly.
        theta_max = math.radians(self.fov_deg) / 2
        accepted = 0
        for k1 in np.linspace(*self.k1_range, 5):
            for k2 in np.linspace(*self.k2_range, 5):
                try:
                    check_monotonic((k1, k2), theta_max)
                    accepted += 1
                except CameraModelError:
                    pass
        if accepted < 13:
            raise CameraModelError(
                f"FisheyeSampler: k1_range={self.k1_range}, k2_range={self.k2_range} give non-monotonic "
                f"lenses over most of the range at fov_deg={self.fov_deg}; narrow them"
            )

    def sample(self, rng: np.random.Generator) -> KannalaBrandt:
        """Draw one valid Kannala-Brandt model (k3 = k4 = 0) from ``rng``."""
        f0 = equidistant_focal(self.width, self.fov_deg)
        for _ in range(1000):
            f = f0 * rng.uniform(*self.f_scale_range)
            cx = (self.width - 1) / 2 + rng.uniform(-1, 1) * self.principal_jitter * self.width
            cy = (self.height - 1) / 2 + rng.uniform(-1, 1) * self.principal_jitter * self.height
            k1 = rng.uniform(*self.k1_range)
            k2 = rng.uniform(*self.k2_range)
            try:
                return KannalaBrandt(fx=f, fy=f, cx=cx, cy=cy, k=(k1, k2, 0.0, 0.0), width=self.width,
                                     height=self.height, fov_deg=self.fov_deg)
            except CameraModelError:
                continue
        raise CameraModelError("FisheyeSampler: no monotonic lens found in 1000 draws")  # pragma: no cover

    def sample_batch(self, rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
        """``(f, cx, cy, k1, k2)``, each ``(n,)``: ``n`` lenses of :meth:`sample`'s distribution drawn at once
        (pixels, k3 = k4 = 0; non-monotonic draws rejected as there, from a different random stream)."""
        f0 = equidistant_focal(self.width, self.fov_deg)
        out = np.zeros((5, n))
        todo = np.arange(n)
        for _ in range(1000):
            k = len(todo)
            draw = np.stack([f0 * rng.uniform(*self.f_scale_range, k),
                             (self.width - 1) / 2 + rng.uniform(-1, 1, k) * self.principal_jitter * self.width,
                             (self.height - 1) / 2 + rng.uniform(-1, 1, k) * self.principal_jitter * self.height,
                             rng.uniform(*self.k1_range, k), rng.uniform(*self.k2_range, k)])
            ok = monotonic_k1k2(draw[3], draw[4], math.radians(self.fov_deg) / 2)
            out[:, todo[ok]] = draw[:, ok]
            todo = todo[~ok]
            if not len(todo):
                return tuple(out)
        raise CameraModelError("FisheyeSampler: no monotonic lens found in 1000 draws")  # pragma: no cover


@dataclass(frozen=True)
class PinholeSampler:
    """Random pinhole intrinsics: horizontal field of view uniform in ``hfov_deg_range``."""

    width: int = 256
    height: int = 256
    hfov_deg_range: tuple[float, float] = (40.0, 70.0)

    def sample(self, rng: np.random.Generator) -> Pinhole:
        """Draw one pinhole model from ``rng`` (square pixels, centred principal point)."""
        hfov = math.radians(rng.uniform(*self.hfov_deg_range))
        f = (self.width / 2) / math.tan(hfov / 2)
        return Pinhole(fx=f, fy=f, cx=(self.width - 1) / 2, cy=(self.height - 1) / 2, width=self.width,
                       height=self.height)


def ui_camera_model(model: str, width: int, height: int, focal_px: float = 0.0, fov_deg: float = 190.0,
                    k1: float = 0.0, k2: float = 0.0) -> CameraModel:
    """A camera model from the panel's settings.

    ``model`` "PINHOLE" or "FISHEYE"; ``focal_px`` pixels (0: automatic — a 50 degree horizontal
    field of view for a pinhole, the equidistant focal length of ``fov_deg`` for a fisheye);
    principal point at the image centre; fisheye: Kannala-Brandt with k1, k2 (k3 = k4 = 0) and
    field of view ``fov_deg`` (degrees). Raises CameraModelError for invalid values.
    """
    from datagen.core.cameras import equidistant_focal

    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    if model.upper() == "PINHOLE":
        f = focal_px or (width / 2.0) / math.tan(math.radians(50.0) / 2.0)
        return Pinhole(fx=f, fy=f, cx=cx, cy=cy, width=width, height=height)
    if model.upper() != "FISHEYE":
        raise ValueError(f"camera model {model!r}: expected PINHOLE or FISHEYE")
    f = focal_px or equidistant_focal(width, fov_deg)
    if k1 == 0.0 and k2 == 0.0:
        return Equidistant(fx=f, fy=f, cx=cx, cy=cy, width=width, height=height, fov_deg=fov_deg)
    return KannalaBrandt(fx=f, fy=f, cx=cx, cy=cy, k=(k1, k2), width=width, height=height, fov_deg=fov_deg)


def random_camera_model(model: str, width: int, height: int, seed: int, fov_deg: float = 190.0) -> CameraModel:
    """A random camera like the dataset presets draw (PinholeSampler / paper-B FisheyeSampler)."""
    from datagen.core.camera_samplers import FisheyeSampler, PinholeSampler

    rng = np.random.default_rng(seed)
    if model.upper() == "PINHOLE":
        return PinholeSampler(width, height).sample(rng)
    return FisheyeSampler(width, height, fov_deg).sample(rng)
