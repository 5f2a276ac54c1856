"""Absolute placement of a lifted pose: its distance from the floor contact where the camera's pose is known.

The lift (:func:`pipeline.selfocc.stage3d.lift.lift`) fixes the pose's distance from bone lengths: it
scales the skeleton, along the joints' rays, until its bones match the 3D model's mean lengths. A
person larger than that mean is placed too far by the same factor (on held-out CMU takes the depth
ratio has a 3 % spread: 146.7 mm absolute error, 37.8 mm with the true depth, at 5 m). A camera
whose pose above the floor is known (a label's ``world_to_camera``, world Z up, floor at Z = 0) gives
a second, independent distance: the lower ankle stands about :attr:`FloorPrior.ankle_height_m`
above the floor, so the scale ``s`` along the rays that puts it there is

    s = (h - z_C) / (u . A)

with ``u`` the world's up in the camera frame, ``z_C`` the camera's height and ``A`` the ankle in
the camera frame. Its relative uncertainty combines ``sd(h) / |h - z_C|`` (a camera high above the
floor pins the depth down; a camera at ankle height gives nothing) with the lift's error of the
ankle's place in the pose (``sd / |A|``), and it is only used for ankle rays at
least :attr:`FloorPrior.min_depression_deg` below the horizon. The two scales are fused by their
inverse variances; a floor scale far above the length scale (both feet off the ground: a jump, a
raised leg) is not used. Scaling along the rays keeps the 2D projection exactly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FloorPrior:
    """Priors of :func:`floor_scale` and :func:`fuse_scales`.

    Attributes:
        ankle_height_m, ankle_height_sd_m: height of the lower ankle joint above the floor (metres):
            median 0.079 m and robust sd 0.015 m over every frame of the shared CMU takes (the sd here
            is wider for the rendered bodies' shoes and ankle placements).
        ankle_depth_sd_m: sd of the lifted ankle's position relative to the rest of the pose along
            its ray (metres; the lift's own error, about its aligned MPJPE).
        length_scale_sd: relative sd of the bone-length distance: the spread of people's size about
            the 3D model's mean (0.031 on the held-out CMU takes; 0.066 for bodies uniform in
            1.55-1.95 m, the renders' default) with the lift's length error.
        max_sigmas: a floor scale this many combined sds above the length scale is not used.
        min_depression_deg: ankle rays flatter than this (degrees below the horizon) are not used.
    """

    ankle_height_m: float = 0.08
    ankle_height_sd_m: float = 0.025
    ankle_depth_sd_m: float = 0.08
    length_scale_sd: float = 0.06
    max_sigmas: float = 2.5
    min_depression_deg: float = 2.0


def floor_scale(joints_cam: np.ndarray, world_to_camera: np.ndarray, ankles: Sequence[int],
                prior: FloorPrior = FloorPrior()) -> tuple[float, float] | None:
    """``(s, relative sd)`` putting the lower ankle at the prior height above the floor; None where no ankle
    ray points far enough below the horizon or the camera is not above the ankles.

    Args:
        joints_cam: ``(J, 3)`` the lifted joints (metres, OpenCV frame of the camera).
        world_to_camera: 4x4 (or 3x4) OpenCV world-to-camera, world Z up with the floor at Z = 0.
        ankles: indices of the ankle joints.
    """
    T = np.asarray(world_to_camera, dtype=np.float64)
    R, t = T[:3, :3], T[:3, 3]
    u = R[:, 2] / np.linalg.norm(R[:, 2])
    z_cam = -float(u @ t)
    h = prior.ankle_height_m
    if z_cam - h <= 0.05:
        return None
    best: tuple[float, float] | None = None
    for a in ankles:
        A = np.asarray(joints_cam[a], dtype=np.float64)
        norm = float(np.linalg.norm(A))
        ua = float(u @ A)
        if norm <= 0 or ua / norm > -math.sin(math.radians(prior.min_depression_deg)):
            continue
        s = (h - z_cam) / ua
        if best is None or s < best[0]:  # the lower (contact) foot needs the smaller scale
            best = (s, math.hypot(prior.ankle_height_sd_m / (z_cam - h), prior.ankle_depth_sd_m / norm))
    return best


def fuse_scales(floor: tuple[float, float] | None, prior: FloorPrior = FloorPrior()) -> tuple[float, str]:
    """The scale to apply to the bone-length placement (1 = keep it) and which cue decided it:
    ``"lengths"`` (no floor scale, or one rejected as off the ground) or ``"floor+lengths"``."""
    if floor is None:
        return 1.0, "lengths"
    s, sd = floor
    sl = prior.length_scale_sd
    if s - 1.0 > prior.max_sigmas * math.hypot(sd, sl):
        return 1.0, "lengths"
    w = sl * sl / (sl * sl + sd * sd)
    return 1.0 + w * (s - 1.0), "floor+lengths"


__all__ = ["FloorPrior", "floor_scale", "fuse_scales"]
