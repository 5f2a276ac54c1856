"""Camera models: one definition for dataset labels, image warps and estimator losses.

Every model works on numpy arrays and on torch tensors with the same code (the
array functions below dispatch on the input type), so that the labels written by
datagen and the reprojection loss of paper B use exactly the same maths. The torch
path is differentiable with respect to the 3D points and to every intrinsic
parameter (use :func:`kannala_brandt_project` with tensor parameters for that).

Conventions (DESIGN.md):

* 3D points are in the **OpenCV camera frame**: x right, y down, z forward, metres
  (any unit works; only directions matter for the projection).
* Pixels are in the **OpenCV convention**: (0, 0) is the centre of the top-left
  pixel, u to the right, v down.
* Angles are radians inside; ``fov_deg`` (degrees) only at the dict boundary.

Models:

``pinhole``
    u = fx x/z + cx, v = fy y/z + cy.
``kannala_brandt``
    The OpenCV ``cv2.fisheye`` model, written with ``atan2`` so that it stays
    valid beyond 90 degrees off-axis (cv2.fisheye uses atan(r/z) and is wrong
    there): theta = atan2(sqrt(x^2+y^2), z),
    theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8),
    u = fx theta_d x/r + cx, v = fy theta_d y/r + cy.
    Paper B's model is this with fx = fy = f and k3 = k4 = 0.
``equidistant``
    Kannala-Brandt with k = 0 (theta_d = theta), Cycles' FISHEYE_EQUIDISTANT.

``project`` evaluates the formula for every point; use ``in_fov`` to know which
points the model actually images (pinhole: z > 0 and inside the field of view;
fisheye: theta <= fov/2).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from typing import Any, Union

import numpy as np


class _LazyTorch:
    """``torch``, imported on first use only: the numpy path never imports it (importing torch
    makes the Debian Blender 3.4 binary crash at exit), and a tensor argument means it is loaded."""

    def __getattr__(self, name: str) -> Any:
        import torch

        return getattr(torch, name)


torch = _LazyTorch()

Array = Union[np.ndarray, "torch.Tensor"]

#: Widest field of view (degrees) a fisheye model accepts.
MAX_FISHEYE_FOV_DEG = 220.0
#: Default field of view (degrees) of a fisheye model whose spec gives none.
DEFAULT_FISHEYE_FOV_DEG = 180.0
#: Number of Newton iterations used to invert theta_d(theta).
_NEWTON_ITERATIONS = 30

MODEL_NAMES = ("pinhole", "kannala_brandt", "equidistant")
SPEC_KEYS = ("model", "fx", "fy", "f", "cx", "cy", "k", "width", "height", "fov_deg")


class CameraModelError(ValueError):
    """Invalid camera parameters; the message names the offending fields."""


# --------------------------------------------------------------------------- array helpers


def _is_torch(a: Any) -> bool:
    module = sys.modules.get("torch")
    return module is not None and isinstance(a, module.Tensor)


def _sqrt(a: Array) -> Array:
    return torch.sqrt(a) if _is_torch(a) else np.sqrt(a)


def _atan2(y: Array, x: Array) -> Array:
    return torch.atan2(y, x) if _is_torch(y) else np.arctan2(y, x)


def _sin(a: Array) -> Array:
    return torch.sin(a) if _is_torch(a) else np.sin(a)


def _cos(a: Array) -> Array:
    return torch.cos(a) if _is_torch(a) else np.cos(a)


def _stack(parts: list[Array], axis: int = -1) -> Array:
    if _is_torch(parts[0]):
        return torch.stack(parts, dim=axis)
    return np.stack(parts, axis=axis)


def _as_points(points: Array, ncols: int, what: str) -> Array:
    if not _is_torch(points):
        points = np.asarray(points, dtype=np.float64)
    if points.shape[-1] != ncols:
        raise ValueError(f"{what} must have shape (..., {ncols}), got {tuple(points.shape)}")
    return points


def _like(value: Any, ref: Array) -> Any:
    """Return ``value`` as a tensor on ref's device/dtype when ref is a tensor."""
    if _is_torch(ref) and not _is_torch(value):
        return torch.as_tensor(value, dtype=ref.dtype, device=ref.device)
    return value


def _polyval_theta_d(theta: Array, k1: Any, k2: Any, k3: Any, k4: Any) -> Array:
    t2 = theta * theta
    return theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))


def _dtheta_d(theta: Array, k1: Any, k2: Any, k3: Any, k4: Any) -> Array:
    t2 = theta * theta
    return 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)))


# --------------------------------------------------------------------------- image geometry


def image_corners(width: float, height: float) -> np.ndarray:
    """The four outer corners (4, 2) of a width x height image's pixel area, OpenCV pixels (-0.5 .. W-0.5)."""
    return np.array([[-0.5, -0.5], [width - 0.5, -0.5], [-0.5, height - 0.5], [width - 0.5, height - 0.5]],
                    dtype=np.float64)


def angle_to_axis(points: np.ndarray) -> np.ndarray:
    """Angle (radians) between each OpenCV-frame point (N, 3) and the optical axis: atan2(hypot(x, y), z)."""
    pts = np.asarray(points, dtype=np.float64)
    return np.arctan2(np.hypot(pts[:, 0], pts[:, 1]), pts[:, 2])


def max_corner_radius(fx: float, fy: float, cx: float, cy: float, width: float, height: float) -> float:
    """Largest normalised radius |((u - cx) / fx, (v - cy) / fy)| over the image corners."""
    c = image_corners(width, height)
    return np.hypot((c[:, 0] - cx) / fx, (c[:, 1] - cy) / fy).max()


def monotonic_limit(k: tuple[float, ...], theta_cap: float, samples: int = 20001) -> tuple[float, float]:
    """``(theta, theta_d(theta))`` at the end of the grid range in [0, theta_cap] where theta_d still increases.

    The last of ``samples`` grid angles before theta_d'(theta) first becomes <= 0 (theta_cap when it
    never does). The polynomials are written out term by term, not in the Horner form of
    :func:`_polyval_theta_d`, so that calibrated ``fov_deg`` values stay bit-identical.
    """
    k1, k2, k3, k4 = k
    theta = np.linspace(0.0, theta_cap, samples)
    deriv = 1 + 3 * k1 * theta**2 + 5 * k2 * theta**4 + 7 * k3 * theta**6 + 9 * k4 * theta**8
    bad = np.flatnonzero(deriv <= 0)
    theta_mono = theta[bad[0] - 1] if bad.size else theta[-1]
    td_mono = theta_mono * (1 + k1 * theta_mono**2 + k2 * theta_mono**4 + k3 * theta_mono**6 + k4 * theta_mono**8)
    return theta_mono, td_mono


# --------------------------------------------------------------------------- functional forms


def pinhole_project(points: Array, fx: Any, fy: Any, cx: Any, cy: Any) -> Array:
    """Project OpenCV-frame points (..., 3) to pixels (..., 2) with a pinhole camera.

    Parameters may be floats or tensors broadcastable to ``points[..., 0]``.
    Points with z <= 0 give meaningless (mirrored or infinite) pixels; check ``z > 0``.
    """
    points = _as_points(points, 3, "points")
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    return _stack([fx * x / z + cx, fy * y / z + cy])


def pinhole_unproject(pixels: Array, fx: Any, fy: Any, cx: Any, cy: Any) -> Array:
    """Unit rays (..., 3) in the OpenCV camera frame through pixels (..., 2)."""
    pixels = _as_points(pixels, 2, "pixels")
    mx = (pixels[..., 0] - cx) / fx
    my = (pixels[..., 1] - cy) / fy
    norm = _sqrt(mx * mx + my * my + 1.0)
    return _stack([mx / norm, my / norm, 1.0 / norm])


def kannala_brandt_project(
    points: Array, fx: Any, fy: Any, cx: Any, cy: Any, k1: Any = 0.0, k2: Any = 0.0, k3: Any = 0.0, k4: Any = 0.0
) -> Array:
    """Project OpenCV-frame points (..., 3) to pixels (..., 2) with the Kannala-Brandt model.

    theta = atan2(r, z) with r = sqrt(x^2 + y^2) — valid for any direction, also beyond
    90 degrees. Parameters may be floats, numpy arrays or torch tensors broadcastable
    to ``points[..., 0]`` (e.g. shape (B, 1) for points (B, J, 3)); with tensors the
    result is differentiable w.r.t. points and parameters, also on the optical axis.
    """
    points = _as_points(points, 3, "points")
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    r2 = x * x + y * y
    # A tiny floor keeps sqrt and theta_d / r finite (and their gradients) on the axis;
    # it changes r by < 1e-15 relative for any off-axis point.
    r = _sqrt(r2 + 1e-300) if not _is_torch(r2) else _sqrt(r2 + torch.finfo(r2.dtype).tiny)
    theta = _atan2(r, z)
    scale = _polyval_theta_d(theta, k1, k2, k3, k4) / r
    return _stack([fx * scale * x + cx, fy * scale * y + cy])


def kannala_brandt_theta(theta_d: Array, k1: Any = 0.0, k2: Any = 0.0, k3: Any = 0.0, k4: Any = 0.0) -> Array:
    """Invert theta_d(theta) by Newton's method (valid where the polynomial is monotonic)."""
    theta = theta_d
    for _ in range(_NEWTON_ITERATIONS):
        theta = theta - (_polyval_theta_d(theta, k1, k2, k3, k4) - theta_d) / _dtheta_d(theta, k1, k2, k3, k4)
    return theta


def kannala_brandt_unproject(
    pixels: Array, fx: Any, fy: Any, cx: Any, cy: Any, k1: Any = 0.0, k2: Any = 0.0, k3: Any = 0.0, k4: Any = 0.0
) -> Array:
    """Unit rays (..., 3) in the OpenCV camera frame through pixels (..., 2)."""
    pixels = _as_points(pixels, 2, "pixels")
    mx = (pixels[..., 0] - cx) / fx
    my = (pixels[..., 1] - cy) / fy
    tiny = torch.finfo(mx.dtype).tiny if _is_torch(mx) else 1e-300
    theta_d = _sqrt(mx * mx + my * my + tiny)
    theta = kannala_brandt_theta(theta_d, k1, k2, k3, k4)
    s = _sin(theta) / theta_d
    return _stack([s * mx, s * my, _cos(theta)])


# --------------------------------------------------------------------------- model classes


@dataclass
class CameraModel:
    """Base class: intrinsics in pixels, optional image size, field of view.

    Attributes:
        fx, fy: focal lengths in pixels.
        cx, cy: principal point in pixels (OpenCV convention).
        width, height: image size in pixels, or None when not known.
        fov_deg: the full field of view (degrees) over which the model is valid and
            images points (for pinhole: diagonal of the image when the size is known).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int | None = None
    height: int | None = None
    fov_deg: float | None = None
    model: str = field(default="", init=False)

    def project(self, points: Array) -> Array:  # pragma: no cover - abstract
        """Project OpenCV-frame points (N, 3) to pixels (N, 2)."""
        raise NotImplementedError

    def unproject(self, pixels: Array) -> Array:  # pragma: no cover - abstract
        """Unit rays (N, 3) in the OpenCV camera frame through pixels (N, 2)."""
        raise NotImplementedError

    def in_fov(self, points: Array) -> np.ndarray:
        """Boolean mask: which points (N, 3) lie inside the model's field of view."""
        raise NotImplementedError  # pragma: no cover

    def in_image(self, points: Array, margin: float = 0.0) -> np.ndarray:
        """Boolean mask: points inside the field of view whose pixel lies in the image.

        A pixel (u, v) is inside when -0.5 <= u < width - 0.5 (same for v), i.e. it
        falls on a pixel's area in the OpenCV convention; ``margin`` (pixels) shrinks
        the accepted region.
        """
        if self.width is None or self.height is None:
            raise CameraModelError("in_image needs the camera's width and height")
        pts = np.asarray(points.detach().cpu() if _is_torch(points) else points, dtype=np.float64)
        ok = self.in_fov(pts)
        uv = np.asarray(self.project(pts))
        with np.errstate(invalid="ignore"):
            ok &= (uv[:, 0] >= -0.5 + margin) & (uv[:, 0] < self.width - 0.5 - margin)
            ok &= (uv[:, 1] >= -0.5 + margin) & (uv[:, 1] < self.height - 0.5 - margin)
        return ok

    def intrinsic_matrix(self) -> np.ndarray:
        """The 3x3 matrix K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def to_dict(self) -> dict[str, Any]:
        """The spec dict (DESIGN.md keys); ``from_dict(m.to_dict())`` gives the same model."""
        out: dict[str, Any] = {
            "model": self.model,
            "fx": float(self.fx),
            "fy": float(self.fy),
            "cx": float(self.cx),
            "cy": float(self.cy),
        }
        if self.width is not None:
            out["width"] = int(self.width)
        if self.height is not None:
            out["height"] = int(self.height)
        if self.fov_deg is not None:
            out["fov_deg"] = float(self.fov_deg)
        return out

    def _validate_common(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise CameraModelError(f"{self.model}: {name}={value!r} must be a finite number")
        for name in ("fx", "fy"):
            if getattr(self, name) <= 0:
                raise CameraModelError(f"{self.model}: {name}={getattr(self, name)!r} must be > 0 (pixels)")
        for name in ("width", "height"):
            value = getattr(self, name)
            if value is not None and (int(value) != value or value <= 0):
                raise CameraModelError(f"{self.model}: {name}={value!r} must be a positive integer")


@dataclass
class Pinhole(CameraModel):
    """Pinhole camera (no distortion)."""

    def __post_init__(self) -> None:
        self.model = "pinhole"
        self._validate_common()
        if self.fov_deg is None and self.width is not None and self.height is not None:
            rays = self.unproject(image_corners(self.width, self.height))
            self.fov_deg = float(2.0 * np.degrees(np.arccos(np.clip(rays[:, 2].min(), -1.0, 1.0))))
        if self.fov_deg is not None and not 0.0 < self.fov_deg < 180.0:
            raise CameraModelError(f"pinhole: fov_deg={self.fov_deg!r} must be in (0, 180) degrees")

    def project(self, points: Array) -> Array:
        """Project OpenCV-frame points (N, 3) to pixels (N, 2); z <= 0 is not imaged."""
        points = _as_points(points, 3, "points")
        return pinhole_project(points, *(_like(v, points) for v in (self.fx, self.fy, self.cx, self.cy)))

    def unproject(self, pixels: Array) -> Array:
        """Unit rays (N, 3) in the OpenCV camera frame through pixels (N, 2)."""
        pixels = _as_points(pixels, 2, "pixels")
        return pinhole_unproject(pixels, *(_like(v, pixels) for v in (self.fx, self.fy, self.cx, self.cy)))

    def in_fov(self, points: Array) -> np.ndarray:
        """z > 0 and, when fov_deg is known, the angle to the optical axis <= fov/2."""
        pts = np.asarray(points.detach().cpu() if _is_torch(points) else points, dtype=np.float64)
        ok = pts[:, 2] > 0
        if self.fov_deg is not None:
            theta = angle_to_axis(pts)
            ok &= theta <= np.radians(self.fov_deg) / 2 + 1e-12
        return ok


@dataclass
class KannalaBrandt(CameraModel):
    """Kannala-Brandt fisheye (OpenCV cv2.fisheye model, valid beyond 90 degrees).

    ``k`` holds (k1, k2, k3, k4); shorter lists are padded with zeros. The model
    refuses parameters for which theta_d(theta) is not strictly increasing over
    [0, fov/2], since such a lens would image two directions at one pixel.
    """

    k: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        self.model = "kannala_brandt"
        self._setup()

    def _setup(self) -> None:
        self._validate_common()
        k = tuple(float(v) for v in self.k)
        if len(k) > 4:
            raise CameraModelError(f"{self.model}: k has {len(k)} values, at most 4 (k1..k4) are allowed")
        if not all(math.isfinite(v) for v in k):
            raise CameraModelError(f"{self.model}: k={list(k)} must be finite numbers")
        self.k = k + (0.0,) * (4 - len(k))
        if self.fov_deg is None:
            self.fov_deg = DEFAULT_FISHEYE_FOV_DEG
        if not 0.0 < self.fov_deg <= MAX_FISHEYE_FOV_DEG:
            raise CameraModelError(
                f"{self.model}: fov_deg={self.fov_deg!r} must be in (0, {MAX_FISHEYE_FOV_DEG:g}] degrees"
            )
        check_monotonic(self.k, math.radians(self.fov_deg) / 2, self.model, self.fov_deg)

    @property
    def max_theta(self) -> float:
        """Largest angle to the optical axis (radians) the model images: fov/2."""
        return math.radians(float(self.fov_deg)) / 2

    def project(self, points: Array) -> Array:
        """Project OpenCV-frame points (N, 3) to pixels (N, 2)."""
        points = _as_points(points, 3, "points")
        params = (self.fx, self.fy, self.cx, self.cy, *self.k)
        return kannala_brandt_project(points, *(_like(v, points) for v in params))

    def unproject(self, pixels: Array) -> Array:
        """Unit rays (N, 3) in the OpenCV camera frame through pixels (N, 2)."""
        pixels = _as_points(pixels, 2, "pixels")
        params = (self.fx, self.fy, self.cx, self.cy, *self.k)
        return kannala_brandt_unproject(pixels, *(_like(v, pixels) for v in params))

    def in_fov(self, points: Array) -> np.ndarray:
        """The angle to the optical axis is at most fov/2."""
        pts = np.asarray(points.detach().cpu() if _is_torch(points) else points, dtype=np.float64)
        return angle_to_axis(pts) <= self.max_theta + 1e-12

    def theta_d(self, theta: Array) -> Array:
        """The distorted angle theta_d(theta) (radians; the radius in focal units)."""
        return _polyval_theta_d(theta, *self.k)

    def to_dict(self) -> dict[str, Any]:
        out = super().to_dict()
        out["k"] = [float(v) for v in self.k]
        return out


@dataclass
class Equidistant(KannalaBrandt):
    """Equidistant fisheye: r = f theta (Kannala-Brandt with k = 0)."""

    def __post_init__(self) -> None:
        self.model = "equidistant"
        if any(v != 0.0 for v in self.k):
            raise CameraModelError(f"equidistant: k={list(self.k)} must be all zero (use kannala_brandt)")
        self._setup()

    def to_dict(self) -> dict[str, Any]:
        out = super().to_dict()
        out.pop("k")
        return out


def monotonic_k1k2(k1: np.ndarray, k2: np.ndarray, theta_max: float) -> np.ndarray:
    """Bool array: True where the lens ``(k1, k2, 0, 0)`` is monotonic on [0, theta_max] (:func:`check_monotonic`'s
    test, vectorised for k3 = k4 = 0: the minimum of the quadratic 1 + 3 k1 s + 5 k2 s^2 over s in [0, theta_max^2])."""
    k1, k2 = np.asarray(k1, dtype=np.float64), np.asarray(k2, dtype=np.float64)
    s_max = float(theta_max) ** 2
    vertex = np.clip(np.divide(-3 * k1, 10 * k2, out=np.full(np.shape(k1), s_max), where=k2 > 0), 0.0, s_max)
    return np.minimum(1 + 3 * k1 * s_max + 5 * k2 * s_max ** 2, 1 + 3 * k1 * vertex + 5 * k2 * vertex ** 2) > 0


def check_monotonic(k: tuple[float, ...], theta_max: float, model: str = "kannala_brandt",
                    fov_deg: float | None = None) -> None:
    """Raise CameraModelError unless theta_d(theta) strictly increases on [0, theta_max].

    theta_d'(theta) = 1 + 3 k1 t^2 + 5 k2 t^4 + 7 k3 t^6 + 9 k4 t^8 is a quartic in
    s = theta^2; the model is monotonic exactly when it has no root with
    0 < s <= theta_max^2 (it is 1 at s = 0).
    """
    k1, k2, k3, k4 = (tuple(k) + (0.0,) * 4)[:4]
    coeffs = np.array([9.0 * k4, 7.0 * k3, 5.0 * k2, 3.0 * k1, 1.0])
    nz = np.flatnonzero(coeffs)
    roots = np.roots(coeffs[nz[0]:]) if nz[0] < 4 else np.array([])
    bad = [
        math.sqrt(s.real)
        for s in roots
        if abs(s.imag) <= 1e-9 * max(1.0, abs(s)) and 0.0 < s.real <= theta_max**2 * (1 + 1e-12)
    ]
    # Guard against round-off in the root finder with a dense check as well.
    grid = np.linspace(0.0, theta_max, 4097)
    deriv = _dtheta_d(grid, k1, k2, k3, k4)
    if bad or np.any(deriv <= 0):
        where = min(bad) if bad else float(grid[np.argmax(deriv <= 0)])
        fov = f"fov_deg={fov_deg:g}" if fov_deg is not None else f"theta_max={math.degrees(theta_max):.2f} deg"
        raise CameraModelError(
            f"{model}: k1={k1:g}, k2={k2:g}, k3={k3:g}, k4={k4:g} make r(theta) non-monotonic at "
            f"theta={math.degrees(where):.2f} deg, inside the field of view ({fov}); "
            "reduce the distortion or the field of view"
        )


# --------------------------------------------------------------------------- dict boundary


def _number(spec: dict[str, Any], key: str, model: str) -> float:
    value = spec[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CameraModelError(f"{model}: field {key!r}={value!r} must be a number")
    return float(value)


def from_dict(spec: dict[str, Any]) -> CameraModel:
    """Build a camera model from a spec dict (DESIGN.md keys).

    Keys: ``model`` ("pinhole" | "kannala_brandt" | "equidistant"), ``fx`` and ``fy``
    (or ``f`` for both), ``cx``, ``cy`` (pixels), ``k`` (fisheye, up to 4 values),
    ``width``, ``height`` (pixels, optional), ``fov_deg`` (degrees, optional; fisheye
    default 180). Unknown keys raise an error listing the valid ones, except the
    extra label fields ``rig`` and ``world_to_camera``, which are ignored here.
    """
    if not isinstance(spec, dict):
        raise CameraModelError(f"camera spec must be a dict, got {type(spec).__name__}")
    model = spec.get("model")
    if model not in MODEL_NAMES:
        raise CameraModelError(f"camera field 'model'={model!r} must be one of {', '.join(MODEL_NAMES)}")
    unknown = sorted(set(spec) - set(SPEC_KEYS) - {"rig", "world_to_camera"})
    if unknown:
        raise CameraModelError(f"{model}: unknown camera field(s) {unknown}; valid fields: {', '.join(SPEC_KEYS)}")
    values: dict[str, Any] = {}
    if "f" in spec:
        if "fx" in spec or "fy" in spec:
            raise CameraModelError(f"{model}: give either 'f' or 'fx'/'fy', not both")
        values["fx"] = values["fy"] = _number(spec, "f", model)
    for key in ("fx", "fy", "cx", "cy"):
        if key in values:
            continue
        if key not in spec:
            raise CameraModelError(f"{model}: missing camera field {key!r}")
        values[key] = _number(spec, key, model)
    for key in ("width", "height"):
        if spec.get(key) is not None:
            values[key] = spec[key]
    if spec.get("fov_deg") is not None:
        values["fov_deg"] = _number(spec, "fov_deg", model)
    if model == "pinhole":
        if spec.get("k") and any(float(v) != 0.0 for v in spec["k"]):
            raise CameraModelError("pinhole: field 'k' must be empty (no distortion in this model)")
        return Pinhole(**values)
    k = spec.get("k", [])
    if not isinstance(k, (list, tuple)):
        raise CameraModelError(f"{model}: field 'k'={k!r} must be a list of up to 4 numbers")
    if model == "equidistant":
        return Equidistant(k=tuple(k) if k else (0.0,) * 4, **values)
    return KannalaBrandt(k=tuple(k), **values)


def equidistant_focal(width: int, fov_deg: float) -> float:
    """Focal length (pixels) of an equidistant fisheye whose fov spans ``width`` pixels.

    Matches Cycles' FISHEYE_EQUIDISTANT for a square image: theta = r_px / (W/2) * fov/2.
    """
    return (width / 2.0) / (math.radians(fov_deg) / 2.0)
