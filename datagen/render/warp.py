"""Exact image warps from what Cycles can render to the camera the labels describe (bpy-free).

Cycles renders two camera models exactly:

* a **pinhole** camera with any fx, fy, cx, cy (sensor width + lens + shift +
  pixel aspect; :func:`blender_pinhole_params` derives the settings, measured exact
  to about 1e-5 relative depth on Blender 3.4, 4.2 and 5.0);
* a square, centred **equidistant fisheye** (``FISHEYE_EQUIDISTANT``): for a
  W x W render, theta = r_px / (W/2) * fov/2 with the optical centre at
  ((W-1)/2, (W-1)/2) in the OpenCV pixel convention (measured: depth of a box
  around the camera agrees with the analytic ray distance to 1e-5).

Cycles' polynomial fisheye is not exact for the Kannala-Brandt model, so a
Kannala-Brandt image is made by rendering an equidistant fisheye that covers
every target pixel (:func:`plan_equidistant`) and resampling it exactly: for each
target pixel, ``target.unproject(pixel)`` gives its ray in the OpenCV camera
frame (the render and the target share the camera pose), and the equidistant
model's ``project(ray)`` gives where to read the render (:func:`fisheye_remap_maps`).

Conventions (DESIGN.md): OpenCV camera frame (x right, y down, z forward,
metres), OpenCV pixels ((0, 0) is the centre of the top-left pixel, which is also
``cv2.remap``'s convention), angles in radians except ``fov_deg``.

Invalid pixels: a target pixel whose ray lies outside the target's field of view
(theta > fov/2) is *invalid*: its maps point far outside the source (so
``cv2.remap`` returns the fill value), :attr:`WarpPlan.valid` is False there, and
:func:`warp_image` writes ``fill`` (0 for colours, masks and indices, ``inf`` for
depth by the convention of :mod:`datagen.blender.render`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from datagen.core.cameras import (
    CameraModel,
    Equidistant,
    KannalaBrandt,
    Pinhole,
    angle_to_axis,
    equidistant_focal,
    kannala_brandt_project,
    kannala_brandt_theta,
    kannala_brandt_unproject,
    max_corner_radius,
)

#: Map value written for invalid target pixels: far outside any source image.
INVALID_MAP = -1.0e6
#: Widest equidistant render (degrees) a plan may ask for (Cycles accepts up to 360).
MAX_RENDER_FOV_DEG = 360.0

Interpolation = Literal["linear", "nearest", "depth"]


# =========================================================================== equidistant render plan


@dataclass(frozen=True)
class EquidistantRender:
    """A square Cycles ``FISHEYE_EQUIDISTANT`` render: what Blender can produce exactly.

    Attributes:
        size: width = height of the render (pixels).
        fov_deg: full field of view spanning the render's width (degrees); Cycles'
            ``fisheye_fov`` is ``radians(fov_deg)``.
    """

    size: int
    fov_deg: float

    def __post_init__(self) -> None:
        if int(self.size) != self.size or self.size <= 0:
            raise ValueError(f"EquidistantRender: size={self.size!r} must be a positive integer (pixels)")
        if not 0.0 < self.fov_deg <= MAX_RENDER_FOV_DEG:
            raise ValueError(f"EquidistantRender: fov_deg={self.fov_deg!r} must be in (0, {MAX_RENDER_FOV_DEG:g}]")

    @property
    def fov(self) -> float:
        """Full field of view (radians): the value of Cycles' ``fisheye_fov``."""
        return math.radians(self.fov_deg)

    @property
    def focal(self) -> float:
        """Focal length (pixels per radian): (size/2) / (fov/2)."""
        return equidistant_focal(self.size, self.fov_deg)

    @property
    def centre(self) -> float:
        """Optical centre (both coordinates, OpenCV pixels): (size - 1) / 2."""
        return (self.size - 1) / 2.0

    @property
    def width(self) -> int:
        """Render width (pixels)."""
        return int(self.size)

    @property
    def height(self) -> int:
        """Render height (pixels)."""
        return int(self.size)

    @property
    def max_theta(self) -> float:
        """Largest angle to the optical axis (radians) the render images: fov/2."""
        return self.fov / 2.0

    def camera(self) -> Equidistant:
        """This render as a :class:`datagen.core.cameras.Equidistant` model (fields up to 220 degrees)."""
        f, c = self.focal, self.centre
        return Equidistant(fx=f, fy=f, cx=c, cy=c, width=self.size, height=self.size, fov_deg=self.fov_deg)

    def project(self, points: np.ndarray) -> np.ndarray:
        """Render pixels (N, 2) of OpenCV-frame points (N, 3): r = focal * theta about the centre."""
        f, c = self.focal, self.centre
        return np.asarray(kannala_brandt_project(np.asarray(points, dtype=np.float64), f, f, c, c))

    def unproject(self, pixels: np.ndarray) -> np.ndarray:
        """Unit rays (N, 3) in the OpenCV camera frame through render pixels (N, 2)."""
        f, c = self.focal, self.centre
        return np.asarray(kannala_brandt_unproject(np.asarray(pixels, dtype=np.float64), f, f, c, c))

    def in_fov(self, points: np.ndarray) -> np.ndarray:
        """Whether points (N, 3) are within fov/2 of the optical axis (Cycles renders them)."""
        return angle_to_axis(points) <= self.max_theta + 1e-12


def is_native_equidistant(model: CameraModel, tol: float = 1e-9) -> bool:
    """Whether ``model`` is exactly a Cycles equidistant render (square, centred, f = (W/2)/(fov/2))."""
    if not isinstance(model, Equidistant) or model.width is None or model.width != model.height:
        return False
    spec = EquidistantRender(int(model.width), float(model.fov_deg))
    f, c = spec.focal, spec.centre
    return all(abs(a - b) <= tol * max(1.0, abs(b)) for a, b in
               ((model.fx, f), (model.fy, f), (model.cx, c), (model.cy, c)))


def _theta_of_normalised_radius(model: CameraModel, rho: np.ndarray) -> np.ndarray:
    """Angle to the axis (radians) of normalised radius rho = |((u-cx)/fx, (v-cy)/fy)|."""
    if isinstance(model, KannalaBrandt):
        return np.asarray(kannala_brandt_theta(rho, *model.k))
    if isinstance(model, Pinhole):
        return np.arctan(rho)
    raise TypeError(f"unsupported camera model {type(model).__name__}")


def _normalised_radius_of_theta(model: CameraModel, theta: np.ndarray) -> np.ndarray:
    if isinstance(model, KannalaBrandt):
        return np.asarray(model.theta_d(theta))
    if isinstance(model, Pinhole):
        return np.tan(theta)
    raise TypeError(f"unsupported camera model {type(model).__name__}")


def max_view_angle(model: CameraModel) -> float:
    """Largest angle to the optical axis (radians) that any pixel *area* of the image sees.

    The normalised radius is largest at an image corner (pixel-area corners,
    -0.5 .. W-0.5), and theta grows with it, so this is theta at the farthest corner,
    capped at fov/2 for a fisheye (beyond it the model images nothing).
    """
    if model.width is None or model.height is None:
        raise ValueError(f"{model.model}: the camera needs width and height to plan a render")
    rho = max_corner_radius(model.fx, model.fy, model.cx, model.cy, model.width, model.height)
    if isinstance(model, KannalaBrandt):
        theta_max = model.max_theta
        if rho >= float(model.theta_d(theta_max)):
            return theta_max
    return float(_theta_of_normalised_radius(model, np.array([rho]))[0])


def required_focal(model: CameraModel, theta_max: float, supersample: float = 1.0, samples: int = 2049) -> float:
    """Smallest equidistant focal length (pixels/radian) that samples ``model`` ``supersample`` times as finely.

    Both models are radial in normalised coordinates, so compare their pixel
    densities along the radius and across it at every theta in [0, theta_max]:
    the target has radial density f r'(theta) and tangential density
    f r(theta)/theta (pixels per radian of azimuth over theta), the equidistant
    render f_e for both; f = max(fx, fy).
    """
    theta = np.linspace(1e-6, max(theta_max, 2e-6), samples)
    r = _normalised_radius_of_theta(model, theta)
    dr = np.gradient(r, theta)
    density = np.maximum(dr, r / theta).max()
    return float(supersample * max(model.fx, model.fy) * density)


def plan_equidistant(target: CameraModel, supersample: float = 1.0, margin_px: float = 2.0,
                     max_size: int = 8192) -> EquidistantRender:
    """The equidistant render that covers every pixel of ``target`` at ``supersample`` times its resolution.

    Args:
        target: the camera of the labelled image (Kannala-Brandt, equidistant or pinhole),
            with width and height.
        supersample: minimum ratio of render pixels to target pixels, in every direction and
            everywhere in the image (1: never coarser than the target).
        margin_px: extra render pixels beyond the widest target ray, so that bilinear
            interpolation at the edge of the field of view reads rendered pixels only.
        max_size: refuse plans larger than this (pixels).

    Returns:
        The render spec: its field of view is 2 (theta_need + margin_px / f) where theta_need
        is :func:`max_view_angle`, and its size is the smallest integer with
        focal >= :func:`required_focal`.
    """
    if supersample <= 0:
        raise ValueError(f"plan_equidistant: supersample={supersample!r} must be > 0")
    theta_need = max_view_angle(target)
    f_req = required_focal(target, theta_need, supersample)
    half = min(theta_need + margin_px / f_req, math.radians(MAX_RENDER_FOV_DEG) / 2)
    size = math.ceil(2.0 * half * f_req - 1e-9)
    if size > max_size:
        raise ValueError(f"plan_equidistant: {target.model} {target.width}x{target.height} at supersample "
                         f"{supersample:g} needs a {size}x{size} render (max_size={max_size})")
    return EquidistantRender(size=size, fov_deg=math.degrees(2.0 * half))


# =========================================================================== remap maps


def pixel_grid(width: int, height: int) -> np.ndarray:
    """(H, W, 2) float64 OpenCV pixel coordinates (u, v) of every pixel centre."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    return np.stack([u, v], axis=-1)


def valid_pixels(target: CameraModel, pixels: np.ndarray) -> np.ndarray:
    """Which target pixels (..., 2) see a ray inside the target's field of view.

    Kannala-Brandt: the distorted radius is at most theta_d(fov/2) (decided in pixel
    space, where the model is exact, not after inverting it); pinhole: every pixel.
    """
    if isinstance(target, KannalaBrandt):
        mx = (pixels[..., 0] - target.cx) / target.fx
        my = (pixels[..., 1] - target.cy) / target.fy
        return np.hypot(mx, my) <= float(target.theta_d(target.max_theta)) * (1 + 1e-12)
    return np.ones(pixels.shape[:-1], dtype=bool)


@dataclass
class WarpPlan:
    """Everything needed to resample a source render into a target image.

    Attributes:
        target: camera model of the output image (H x W = target.height x target.width).
        source: camera model of the rendered image (same camera pose).
        map_x, map_y: (H, W) float32 source pixel coordinates to read for each target pixel
            (OpenCV convention, ``cv2.remap`` maps); ``INVALID_MAP`` where invalid.
        valid: (H, W) bool, target pixels whose ray is inside both fields of view.
        rays: (H, W, 3) float64 unit rays of the target pixel centres (OpenCV camera frame), NaN where
            the pixel is outside the target's field of view.
    """

    target: CameraModel
    source: CameraModel | EquidistantRender
    map_x: np.ndarray
    map_y: np.ndarray
    valid: np.ndarray
    rays: np.ndarray = field(repr=False)

    @property
    def maps(self) -> tuple[np.ndarray, np.ndarray]:
        """(map_x, map_y) for ``cv2.remap`` / :func:`warp_image`."""
        return self.map_x, self.map_y

    def warp(self, img: np.ndarray, interpolation: Interpolation = "linear", fill: float = 0.0,
             **kw: float) -> np.ndarray:
        """:func:`warp_image` with this plan's maps (invalid pixels get ``fill``)."""
        out = warp_image(img, self.maps, interpolation, fill=fill, **kw)
        out[~self.valid] = fill
        return out


def make_warp(target: CameraModel, source: CameraModel | EquidistantRender) -> WarpPlan:
    """Maps that resample an image of ``source`` into ``target`` (same camera pose, any two models).

    ``source`` needs ``project`` and ``in_fov`` (a camera model or an :class:`EquidistantRender`).
    """
    if target.width is None or target.height is None:
        raise ValueError(f"{target.model}: the target camera needs width and height")
    pix = pixel_grid(int(target.width), int(target.height))
    valid = valid_pixels(target, pix)
    rays = np.full((*pix.shape[:2], 3), np.nan)
    with np.errstate(all="ignore"):
        rays[valid] = np.asarray(target.unproject(pix[valid]), dtype=np.float64)
    valid &= np.all(np.isfinite(rays), axis=-1)
    valid[valid] = source.in_fov(rays[valid])
    uv = np.full(pix.shape, INVALID_MAP, dtype=np.float64)
    uv[valid] = np.asarray(source.project(rays[valid]))
    return WarpPlan(target=target, source=source, map_x=uv[..., 0].astype(np.float32),
                    map_y=uv[..., 1].astype(np.float32), valid=valid, rays=rays)


def remap_maps(target: CameraModel, source: CameraModel | EquidistantRender) -> tuple[np.ndarray, np.ndarray]:
    """(map_x, map_y) float32 (H, W) that resample an image of ``source`` into ``target``."""
    return make_warp(target, source).maps


def fisheye_remap_maps(target: CameraModel, render: EquidistantRender) -> tuple[np.ndarray, np.ndarray]:
    """(map_x, map_y) that resample the equidistant ``render`` into the ``target`` image.

    For each target pixel: ray = target.unproject(pixel), then the render pixel
    render.camera().project(ray). Pixels outside the target's field of view get
    ``INVALID_MAP`` (``cv2.remap`` with ``BORDER_CONSTANT`` then writes its border value).
    """
    return remap_maps(target, render)


# =========================================================================== warping


def _taps(img: np.ndarray, map_x: np.ndarray, map_y: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray],
                                                                          np.ndarray, np.ndarray]:
    """The four bilinear taps of every target pixel: values, weights, and which maps are inside."""
    H, W = img.shape[:2]
    x = map_x.astype(np.float64)
    y = map_y.astype(np.float64)
    inside = (x >= 0.0) & (x <= W - 1) & (y >= 0.0) & (y <= H - 1)
    x = np.where(inside, x, 0.0)
    y = np.where(inside, y, 0.0)
    x0 = np.minimum(np.floor(x).astype(np.int64), max(W - 2, 0))
    y0 = np.minimum(np.floor(y).astype(np.int64), max(H - 2, 0))
    x1 = np.minimum(x0 + 1, W - 1)
    y1 = np.minimum(y0 + 1, H - 1)
    fx, fy = x - x0, y - y0
    vals = [img[y0, x0], img[y0, x1], img[y1, x0], img[y1, x1]]
    wts = [(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy]
    return vals, wts, inside, np.stack([fx, fy])


def _consistent_jumps(d: np.ndarray, rel_tol: float, ramp_factor: float) -> np.ndarray:
    """For each pair (i, i+1) along the last axis: is the step part of the surface, not an edge?

    A step is surface when it is small (<= rel_tol of the nearer value) or when a neighbouring
    step on the same line has the same sign and at least 1/ramp_factor of its size (a ramp,
    e.g. a surface seen at a grazing angle). A step between flat runs (an occluding edge) or
    with opposite-signed neighbours (a one-pixel-thin object) is an edge.
    """
    with np.errstate(invalid="ignore"):
        s = d[..., 1:] - d[..., :-1]
        small = np.abs(s) <= rel_tol * np.minimum(np.abs(d[..., 1:]), np.abs(d[..., :-1]))
        pad = np.zeros((*s.shape[:-1], 1))
        left = np.concatenate([pad, s[..., :-1]], axis=-1)
        right = np.concatenate([s[..., 1:], pad], axis=-1)

        def ramp(n: np.ndarray) -> np.ndarray:
            return np.isfinite(n) & (n * s > 0) & (np.abs(s) <= ramp_factor * np.abs(n))

        ok = small | ramp(left) | ramp(right)
    return ok & np.isfinite(s)


def smooth_depth_cells(d: np.ndarray, rel_tol: float = 0.05, ramp_factor: float = 2.0) -> np.ndarray:
    """(H-1, W-1) bool: the 2x2 cell with top-left pixel (y, x) lies on one surface (no depth edge).

    All four values are finite and all four of its steps pass :func:`_consistent_jumps`.
    """
    d = np.asarray(d, dtype=np.float64)
    if d.shape[0] < 2 or d.shape[1] < 2:
        return np.zeros((max(d.shape[0] - 1, 1), max(d.shape[1] - 1, 1)), dtype=bool)
    h = _consistent_jumps(d, rel_tol, ramp_factor)  # (H, W-1)
    v = _consistent_jumps(d.T, rel_tol, ramp_factor).T  # (H-1, W)
    return h[:-1, :] & h[1:, :] & v[:, :-1] & v[:, 1:]


def warp_image(img: np.ndarray, maps: tuple[np.ndarray, np.ndarray] | WarpPlan,
               interpolation: Interpolation = "linear", fill: float = 0.0, depth_rel_tol: float = 0.05) -> np.ndarray:
    """Resample ``img`` (Hs, Ws[, C]) through ``maps`` into the target grid (H, W[, C]).

    Args:
        img: the source image (a render).
        maps: ``(map_x, map_y)`` float32 (H, W) in source pixels (OpenCV convention) or a
            :class:`WarpPlan` (its ``valid`` mask is then applied too).
        interpolation:
            * ``"linear"``: bilinear (``cv2.remap`` INTER_LINEAR, 1/32 px map resolution) —
              for colour (linear radiance) and alpha;
            * ``"nearest"``: the source pixel whose centre is nearest (exact, numpy) — for
              masks and index passes, any dtype;
            * ``"depth"``: bilinear in float64 inside cells that lie on one surface
              (:func:`smooth_depth_cells`: finite, and every step either below ``depth_rel_tol``
              of the depth or part of a same-signed ramp), else the nearest tap, so that no
              value is invented across an occluding edge — for depth or ray distance.
        fill: value for target pixels that map outside the source (and, with a plan, invalid ones).
        depth_rel_tol: steps below this fraction of the depth always count as surface.

    Returns:
        The warped image, float32 for ``"linear"``/``"depth"`` on float input, else img's dtype.
    """
    if isinstance(maps, WarpPlan):
        return maps.warp(img, interpolation, fill=fill, depth_rel_tol=depth_rel_tol)
    map_x, map_y = maps
    img = np.asarray(img)
    if interpolation == "linear":
        src = img if img.dtype in (np.uint8, np.uint16, np.float32) else img.astype(np.float32)
        chans = 1 if src.ndim == 2 else src.shape[2]
        border = (float(fill),) * min(chans, 4) if chans > 1 else float(fill)
        if chans <= 4:
            import cv2  # only the warps need OpenCV; camera maths and planning work in a bare Blender

            return cv2.remap(src, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                             borderValue=border)
        return np.stack([warp_image(src[..., c], maps, "linear", fill) for c in range(chans)], axis=-1)
    if interpolation == "nearest":
        H, W = img.shape[:2]
        xi = np.floor(map_x.astype(np.float64) + 0.5).astype(np.int64)
        yi = np.floor(map_y.astype(np.float64) + 0.5).astype(np.int64)
        inside = (xi >= 0) & (xi < W) & (yi >= 0) & (yi < H)
        out = img[np.where(inside, yi, 0), np.where(inside, xi, 0)].copy()
        out[~inside] = fill
        return out
    if interpolation == "depth":
        if img.ndim != 2:
            raise ValueError(f"warp_image: depth interpolation needs a (H, W) image, got {img.shape}")
        d = img.astype(np.float64)
        vals, wts, inside, frac = _taps(d, map_x, map_y)
        stack = np.stack(vals)
        smooth_cell = smooth_depth_cells(d, depth_rel_tol)
        y0 = np.minimum(np.floor(np.where(inside, map_y, 0.0)).astype(np.int64), max(d.shape[0] - 2, 0))
        x0 = np.minimum(np.floor(np.where(inside, map_x, 0.0)).astype(np.int64), max(d.shape[1] - 2, 0))
        smooth = smooth_cell[np.minimum(y0, smooth_cell.shape[0] - 1), np.minimum(x0, smooth_cell.shape[1] - 1)]
        with np.errstate(invalid="ignore"):
            lin = sum(w * v for w, v in zip(wts, vals, strict=True))
        nearest_idx = (frac[0] >= 0.5).astype(np.int64) + 2 * (frac[1] >= 0.5).astype(np.int64)
        near = np.choose(nearest_idx, stack)
        out = np.where(smooth, lin, near)
        out[~inside] = fill
        return out.astype(np.float32)
    raise ValueError(f"warp_image: interpolation={interpolation!r} must be 'linear', 'nearest' or 'depth'")
