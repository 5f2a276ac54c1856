"""A small synthetic dataset in the real on-disk format, written without Blender (test helper).

:func:`make_synthetic_dataset` poses the canonical skeleton from real CMU clips
(``datagen.mocap``), places random cameras (external pinhole, external and head-mounted
Kannala-Brandt fisheye from :class:`datagen.core.camera_samplers.FisheyeSampler`), "renders" the body as
sphere-swept capsules along the canonical bones with a painter's algorithm (cv2 filled
circles, far to near), and writes each sample through :func:`datagen.dataset.writer.write_sample`
with the label of :func:`datagen.dataset.labels.make_label`. Image, mask and depth come from the same
circles, so they agree with each other and with the labels: each disc carries the part id of
its bone (mask = 1 + index into ``body_model.PART_NAMES``), the camera z of the sphere's point
nearest to the camera (an approximation of the capsule's surface, metres) and the distance of
that point along the ray.

Frames and units: world = Blender world (metres, Z up); camera = OpenCV; pixels in the
OpenCV convention.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from datagen import mocap
from datagen.bodies.body_model import PART_IDS, PART_NAMES
from datagen.core.camera_samplers import FisheyeSampler, PinholeSampler
from datagen.core.cameras import CameraModel, Pinhole
from datagen.core.paths import data_path
from datagen.dataset.labels import make_label
from datagen.dataset.layout import sample_files
from datagen.dataset.rigs import body_facing, egocentric_camera, external_camera
from datagen.dataset.sampling import sample_id, sample_seed
from datagen.dataset.writer import make_manifest, write_manifest, write_sample

#: Clips the poses come from (relative to the data directory).
CLIPS = ("mocap/cmu_bvh_mb/02_01.bvh", "mocap/cmu_bvh_mb/07_01.bvh")

#: Body part of the bone ending at each canonical joint (the bone parent -> joint).
BONE_PART: dict[str, str] = {
    "spine_lower": "torso", "spine_mid": "torso", "spine_upper": "torso", "neck": "neck", "head": "head",
    "head_top": "head",
    "l_clavicle": "torso", "l_shoulder": "torso", "l_elbow": "left_upper_arm", "l_wrist": "left_forearm",
    "l_hand_tip": "left_hand",
    "r_clavicle": "torso", "r_shoulder": "torso", "r_elbow": "right_upper_arm", "r_wrist": "right_forearm",
    "r_hand_tip": "right_hand",
    "l_hip": "torso", "l_knee": "left_thigh", "l_ankle": "left_shin", "l_toe": "left_foot", "l_toe_tip": "left_foot",
    "r_hip": "torso", "r_knee": "right_thigh", "r_ankle": "right_shin", "r_toe": "right_foot",
    "r_toe_tip": "right_foot",
}
#: Capsule radius of each part (metres).
PART_RADIUS: dict[str, float] = {
    "head": 0.09, "neck": 0.05, "torso": 0.10,
    "left_upper_arm": 0.045, "left_forearm": 0.04, "left_hand": 0.035,
    "right_upper_arm": 0.045, "right_forearm": 0.04, "right_hand": 0.035,
    "left_thigh": 0.07, "left_shin": 0.05, "left_foot": 0.04,
    "right_thigh": 0.07, "right_shin": 0.05, "right_foot": 0.04,
}
#: Surfaces nearer than this to the camera (metres) are not drawn, like a renderer's clip start.
CLIP_START_M = 0.08
#: Camera kinds cycled over the samples: (rig, model).
CAMERA_KINDS = (("external", "pinhole"), ("external", "kannala_brandt"), ("egocentric", "kannala_brandt"))

#: RGB colour of each part (index = mask value - 1): evenly spaced hues.
_HSV = np.array([[[int(180 * i / len(PART_NAMES)), 200, 230] for i in range(len(PART_NAMES))]], np.uint8)
_PALETTE = cv2.cvtColor(_HSV, cv2.COLOR_HSV2RGB)[0].astype(np.float64)


def _bones() -> list[tuple[int, int, int]]:
    """(parent index, child index, mask value) of every canonical bone."""
    names, parents = mocap.canonical_joints(), mocap.canonical_parents()
    return [(p, j, PART_IDS[BONE_PART[names[j]]]) for j, p in enumerate(parents) if p >= 0]


def joint_parts() -> list[list[int]]:
    """Mask values of the parts adjacent to each canonical joint (for ``make_label``)."""
    out: list[set[int]] = [set() for _ in mocap.canonical_joints()]
    for p, j, part in _bones():
        out[p].add(part)
        out[j].add(part)
    return [sorted(s) for s in out]


def _spheres(joints_cam: np.ndarray) -> list[tuple[np.ndarray, float, int]]:
    """Sphere centres (camera frame, metres), radii and mask values sweeping every bone."""
    out = []
    for p, j, part in _bones():
        radius = PART_RADIUS[PART_NAMES[part - 1]]
        a, b = joints_cam[p], joints_cam[j]
        steps = max(2, math.ceil(np.linalg.norm(b - a) / (0.4 * radius)) + 1)
        out.extend((a + t * (b - a), radius, part) for t in np.linspace(0.0, 1.0, steps))
    return out


def render_capsules(camera: CameraModel, joints_cam: np.ndarray, rng: np.random.Generator,
                    hide_parts: tuple[str, ...] = ()) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Draw the body seen by ``camera``: (rgb uint8, camera-z depth, ray distance, mask uint8).

    ``joints_cam``: canonical joints (K, 3) in the OpenCV camera frame, metres. Depth and ray
    distance are float32 metres, 0 where no disc covers the pixel. ``hide_parts`` are not drawn
    (the wearer's head for a head-mounted camera).
    """
    hidden = {PART_IDS[p] for p in hide_parts}
    W, H = int(camera.width), int(camera.height)
    xx = np.arange(W)[None, :].repeat(H, 0)
    base = rng.uniform(40, 120, 3)
    rgb = np.clip(base + 25 * np.sin(xx / rng.uniform(5, 15))[..., None] + rng.normal(0, 4, (H, W, 3)), 0, 255)
    rgb = rgb.astype(np.uint8)
    depth = np.zeros((H, W), np.float32)
    ray = np.zeros((H, W), np.float32)
    mask = np.zeros((H, W), np.uint8)
    discs = []
    for centre, radius, part in _spheres(joints_cam):
        if part in hidden:
            continue
        dist = float(np.linalg.norm(centre))
        if dist - radius < CLIP_START_M:
            continue  # nearer than the clip plane (e.g. the wearer's own head behind a head-mounted lens)
        if camera.model == "pinhole" and centre[2] < radius + 0.05:
            continue
        if not camera.in_fov(centre[None])[0]:
            continue
        ray_dir = centre / dist
        e1 = np.cross(ray_dir, [0.0, 1.0, 0.0] if abs(ray_dir[1]) < 0.9 else [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(ray_dir, e1)
        pts = np.stack([centre, centre + radius * e1, centre + radius * e2])
        uv = np.asarray(camera.project(pts), dtype=np.float64)
        r_px = float(max(np.linalg.norm(uv[1] - uv[0]), np.linalg.norm(uv[2] - uv[0])))
        r_px = min(max(r_px, 0.75), 2.0 * max(W, H))
        front = dist - radius  # ray distance of the sphere's nearest point
        discs.append((front, uv[0], r_px, centre[2] * front / dist, part))
    discs.sort(key=lambda d: -d[0])  # painter's algorithm: far first
    near = min((d[0] for d in discs), default=1.0)
    far = max((d[0] for d in discs), default=1.0)
    for front, (u, v), r_px, z, part in discs:
        shade = 1.0 - 0.45 * (front - near) / max(far - near, 1e-6)
        colour = tuple(float(c) for c in _PALETTE[part - 1] * shade)
        centre_fx = (round(u * 16), round(v * 16))
        rad_fx = round(r_px * 16)
        cv2.circle(rgb, centre_fx, rad_fx, colour, -1, cv2.LINE_8, 4)
        cv2.circle(depth, centre_fx, rad_fx, float(z), -1, cv2.LINE_8, 4)
        cv2.circle(ray, centre_fx, rad_fx, float(front), -1, cv2.LINE_8, 4)
        cv2.circle(mask, centre_fx, rad_fx, int(part), -1, cv2.LINE_8, 4)
    return rgb, depth, ray, mask


def _camera_pose(rig: str, model: str, names: list[str], joints: np.ndarray,
                 rng: np.random.Generator) -> np.ndarray:
    idx = {n: i for i, n in enumerate(names)}
    facing = body_facing(joints[idx["l_hip"]], joints[idx["r_hip"]])
    if rig == "external":
        distance = (3.0, 4.0) if model == "pinhole" else (1.5, 2.5)
        return external_camera(joints[idx["pelvis"]], facing, azimuth=float(rng.uniform(0, 2 * math.pi)),
                               elevation=math.radians(rng.uniform(0, 20)), distance=float(rng.uniform(*distance)))
    up = joints[idx["head_top"]] - joints[idx["neck"]]
    return egocentric_camera(joints[idx["head"]], head_forward=facing, head_up=up / np.linalg.norm(up),
                             pitch=math.radians(rng.uniform(55, 75)), forward_m=0.10, up_m=0.08)


def make_synthetic_dataset(out_dir: str | Path, n: int = 6, seed: int = 0, width: int = 128,
                           height: int = 128) -> Path:
    """Write ``n`` samples and the manifest to ``out_dir`` (the real format); return ``out_dir``.

    Sample ``i`` uses camera kind ``CAMERA_KINDS[i % 3]`` and clip ``CLIPS[i % 2]``; everything else
    is drawn from ``sample_seed(seed, i)``.
    """
    out = Path(out_dir)
    names = mocap.canonical_joints()
    clips = {rel: mocap.to_canonical(mocap.load(data_path(rel)))[1] for rel in CLIPS}
    jparts = joint_parts()
    models = set()
    for i in range(n):
        sid, s = sample_id(i), sample_seed(seed, i)
        rng = np.random.default_rng(s)
        rig, model = CAMERA_KINDS[i % len(CAMERA_KINDS)]
        rel = CLIPS[i % len(CLIPS)]
        frame = int(rng.integers(len(clips[rel])))
        joints = clips[rel][frame]
        if model == "pinhole":
            camera: CameraModel = PinholeSampler(width, height, (50.0, 70.0)).sample(rng)
        else:
            camera = FisheyeSampler(width, height).sample(rng)
        models.add(camera.model)
        T = _camera_pose(rig, model, names, joints, rng)
        joints_cam = joints @ T[:3, :3].T + T[:3, 3]
        rgb, depth, ray, mask = render_capsules(camera, joints_cam, rng, ("head",) if rig == "egocentric" else ())
        files = sample_files(sid)
        label = make_label(sample_id=sid, seed=s, files=files, camera=camera, world_to_camera=T, rig=rig,
                           joint_names=names, joints_world=joints, depth=depth, person=mask > 0, parts=mask,
                           joint_parts=jparts, body={"kind": "capsules", "height_m": 1.75},
                           motion={"source": rel, "frame": frame})
        write_sample(out, sid, rgb, depth, mask, label, ray_distance=ray if model != "pinhole" else None)
    config: dict[str, Any] = {"generator": "tests/fixtures_dataset.py", "render": {"width": width, "height": height},
                              "clips": list(CLIPS), "camera_kinds": [list(k) for k in CAMERA_KINDS]}
    write_manifest(out, make_manifest(config=config, seed=seed, num_samples=n, joint_names=names,
                                      camera_models=sorted(models), part_names=PART_NAMES, blender_version=None,
                                      code_version="test-fixture"))
    return out


def tiny_sample(sid: str, w: int = 32, h: int = 24) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
    """A small hand-made sample (rgb, depth, mask, label): a red square 2.25 m in front of a pinhole camera."""
    cam = Pinhole(fx=30.0, fy=30.0, cx=(w - 1) / 2, cy=(h - 1) / 2, width=w, height=h)
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[8:16, 10:20] = (255, 0, 0)
    depth = np.zeros((h, w), np.float32)
    depth[8:16, 10:20] = 2.25
    mask = np.zeros((h, w), np.uint8)
    mask[8:16, 10:20] = 3
    joints = np.array([[0.0, 0.0, 2.3], [0.05, 0.0, 2.3]])
    label = make_label(sample_id=sid, seed=1, files=sample_files(sid), camera=cam, world_to_camera=np.eye(4),
                       rig="external", joint_names=["a", "b"], joints_world=joints, depth=depth, person=mask > 0,
                       parts=None, joint_parts=None, body={"kind": "test"}, motion={"source": "x.bvh", "frame": 0})
    return rgb, depth, mask, label
