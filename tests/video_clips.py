"""Test helper: short videos of consecutive mocap frames, "rendered" as capsules (tests/fixtures_dataset.py),
written with cv2.VideoWriter, with the exact labels of every frame.

:func:`make_clip` poses the canonical skeleton from consecutive frames of a CMU clip and renders
it through an external pinhole (fixed camera, person in front) or a head-mounted paper-B fisheye
(the camera follows the head), like the synthetic dataset of the other tests. :func:`photo_clip`
makes a clip out of a real photo (a slow pan over an MPII image) for the MediaPipe front end, which
does not see capsule people. Frames and units: OpenCV camera frame, metres; pixels (0, 0) = centre of
the top-left pixel; frame k of the video is ``labels[k]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from datagen import mocap
from datagen.core.camera_samplers import FisheyeSampler
from datagen.core.cameras import CameraModel, Pinhole
from datagen.core.paths import data_path
from datagen.dataset.rigs import body_facing, egocentric_camera, external_camera
from tests.fixtures_dataset import render_capsules

#: The clip the frames come from (a walk).
CLIP = "mocap/cmu_bvh_mb/02_01.bvh"


@dataclass
class Clip:
    """A written video and its labels: ``joints_cam`` (F, 27, 3) canonical joints, metres, OpenCV camera;
    ``joints_2d`` (F, 27, 2) pixels; ``camera`` the model every frame was rendered with."""

    path: Path
    frames: list[np.ndarray]
    joints_cam: np.ndarray
    joints_2d: np.ndarray
    camera: CameraModel
    fps: float


def write_video(path: Path, frames: list[np.ndarray], fps: float = 30.0) -> Path:
    """Write RGB frames (H, W, 3 uint8) with cv2.VideoWriter: ``.avi`` as MJPG, ``.mp4`` as mp4v."""
    H, W = frames[0].shape[:2]
    fourcc = cv2.VideoWriter_fourcc(*("MJPG" if path.suffix == ".avi" else "mp4v"))
    writer = cv2.VideoWriter(str(path), fourcc, fps, (W, H))
    assert writer.isOpened(), f"cv2.VideoWriter cannot write {path}"
    for f in frames:
        writer.write(np.ascontiguousarray(f[..., ::-1]))
    writer.release()
    return path


def make_clip(path: Path, n: int = 24, size: int = 128, rig: str = "external", step: int = 2,
              start: int = 40, fps: float = 30.0) -> Clip:
    """Render ``n`` consecutive frames (every ``step``-th of :data:`CLIP` from ``start``) and write ``path``."""
    names = mocap.canonical_joints()
    idx = {nm: i for i, nm in enumerate(names)}
    _, J = mocap.to_canonical(mocap.load(data_path(CLIP)))
    J = J[start:start + n * step:step]
    rng = np.random.default_rng(7)
    if rig == "external":
        f = (size / 2) / math.tan(math.radians(27.5))
        camera: CameraModel = Pinhole(fx=f, fy=f, cx=(size - 1) / 2, cy=(size - 1) / 2, width=size, height=size)
        facing = body_facing(J[0, idx["l_hip"]], J[0, idx["r_hip"]])
        T = external_camera(J[:, idx["pelvis"]].mean(axis=0), facing, azimuth=0.3, elevation=math.radians(8),
                            distance=4.0)
        poses = [T] * len(J)
    else:
        camera = FisheyeSampler(size, size).sample(rng)
        poses = []
        for j in J:
            facing = body_facing(j[idx["l_hip"]], j[idx["r_hip"]])
            up = j[idx["head_top"]] - j[idx["neck"]]
            poses.append(egocentric_camera(j[idx["head"]], head_forward=facing, head_up=up / np.linalg.norm(up),
                                           pitch=math.radians(65), forward_m=0.10, up_m=0.08))
    frames, cams, uvs = [], [], []
    for j, T in zip(J, poses, strict=True):
        jc = j @ T[:3, :3].T + T[:3, 3]
        rgb, _, _, _ = render_capsules(camera, jc, np.random.default_rng(3), ("head",) if rig != "external" else ())
        frames.append(rgb)
        cams.append(jc)
        uvs.append(np.asarray(camera.project(jc), dtype=np.float64))
    write_video(path, frames, fps)
    return Clip(path, frames, np.stack(cams), np.stack(uvs), camera, fps)


def photo_clip(path: Path, n: int = 12, size: int = 256, fps: float = 30.0,
               photo: str = "images/mpii/051423444.jpg", centre_x: float = 0.72) -> list[np.ndarray]:
    """A video of ``n`` frames panning slowly (1 px a frame) over a real photo (default: one standing man,
    his whole body in the square crop around ``centre_x`` of the width), resized to ``size``; the frames."""
    bgr = cv2.imread(str(data_path(photo)))
    assert bgr is not None, photo
    H, W = bgr.shape[:2]
    side = min(H, W) - 20
    frames = []
    for k in range(n):
        x0 = int(np.clip(centre_x * W - side / 2 - n / 2 + k, 0, W - side))
        crop = bgr[10:10 + side, x0:x0 + side]
        frames.append(cv2.resize(crop, (size, size), interpolation=cv2.INTER_AREA)[..., ::-1].copy())
    write_video(path, frames, fps)
    return frames
