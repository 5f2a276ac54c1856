"""Demo step 1, geometry: a CMU clip through an external pinhole and a head-mounted fisheye (sheet, projections)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from datagen import mocap
from datagen.core.camera_samplers import FisheyeSampler, PinholeSampler
from datagen.core.cameras import CameraModel
from datagen.core.files import atomic_write, atomic_write_json
from datagen.core.geometry import look_at_world_to_camera, transform_points
from datagen.render.draw import draw_skeleton

DEFAULT_CLIP = Path("mocap") / "cmu_bvh_mb" / "02_01.bvh"
TILE = 256


def render_tile(camera: CameraModel, world_to_camera: np.ndarray, joints_world: np.ndarray, names: list[str],
                parents: list[int], caption: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """A TILE x TILE picture of the skeleton seen by ``camera``; returns (image, joints_2d)."""
    cam_pts = transform_points(world_to_camera, joints_world)
    uv = np.asarray(camera.project(cam_pts))
    ok = camera.in_fov(cam_pts) & np.isfinite(uv).all(axis=1)
    canvas = np.full((TILE, TILE, 3), 38, np.uint8)
    if camera.model != "pinhole":
        # the image circle: where the field of view ends
        rays = np.array([[np.sin(camera.max_theta) * np.cos(a), np.sin(camera.max_theta) * np.sin(a),
                          np.cos(camera.max_theta)] for a in np.linspace(0, 2 * np.pi, 181)])
        circle = np.round(np.asarray(camera.project(rays)) * 16).astype(np.int32)
        cv2.polylines(canvas, [circle], True, (70, 70, 70), 1, cv2.LINE_AA, 4)
    draw_skeleton(canvas, uv, ok, names, parents)
    for i, line in enumerate(caption):
        cv2.putText(canvas, line, (5, 14 + 13 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (235, 235, 235), 1, cv2.LINE_AA)
    return canvas, uv


def egocentric_camera(joints: np.ndarray, names: list[str]) -> np.ndarray:
    """World-to-camera of a head-mounted camera 10 cm in front of the head, looking down the body."""
    head, pelvis = joints[names.index("head")], joints[names.index("pelvis")]
    l_sh, r_sh = joints[names.index("l_shoulder")], joints[names.index("r_shoulder")]
    up = head - pelvis
    up /= np.linalg.norm(up)
    side = l_sh - r_sh
    forward = np.cross(side, up)  # body facing direction (right-handed, Z up)
    forward /= np.linalg.norm(forward)
    eye = head + 0.10 * forward + 0.05 * up
    target = eye + 0.35 * forward - up  # mostly down, slightly forward
    return look_at_world_to_camera(eye, target, up=forward)


def run(clip: Path, out: Path, frames: int = 4, seed: int = 0) -> dict:
    """Run the demo on ``clip``; write ``out/contact_sheet.png`` and ``out/projections.json``."""
    motion = mocap.load(clip)
    height, how = mocap.standing_height(motion, mocap.detect_mapping(motion))
    print(f"clip     {clip}")
    print(f"joints   {motion.num_joints} ({', '.join(motion.joint_names[:6])}, ...)")
    print(f"frames   {motion.num_frames} at {motion.fps:g} fps = {motion.duration:.2f} s")
    print(f"height   {height:.2f} m ({how})")
    names, canonical = mocap.to_canonical(motion)
    parents = mocap.canonical_parents()
    ego_names, _ = mocap.to_target(canonical, "xr_egopose16")
    print(f"mapping  {mocap.detect_mapping(motion).name} -> canonical ({len(names)} joints) -> "
          f"xr_egopose16 ({len(ego_names)} joints)")

    rng = np.random.default_rng(seed)
    pinhole = PinholeSampler(TILE, TILE, hfov_deg_range=(50.0, 50.0)).sample(rng)
    fisheye_sampler = FisheyeSampler(TILE, TILE)
    picks = np.linspace(0, motion.num_frames - 1, frames + 2).round().astype(int)[1:-1]
    rows: list[list[np.ndarray]] = [[], []]
    record = []
    for frame in picks:
        joints = canonical[frame]
        pelvis = joints[names.index("pelvis")]
        azimuth = rng.uniform(0, 2 * np.pi)
        eye = pelvis + np.array([4.0 * np.cos(azimuth), 4.0 * np.sin(azimuth), 0.3])
        ext = look_at_world_to_camera(eye, pelvis)
        caption = [f"frame {frame}", f"pinhole f={pinhole.fx:.0f}px", f"az {np.degrees(azimuth):.0f} deg"]
        tile, uv_ext = render_tile(pinhole, ext, joints, names, parents, caption)
        rows[0].append(tile)
        fisheye = fisheye_sampler.sample(rng)
        ego = egocentric_camera(joints, names)
        k1, k2 = fisheye.k[:2]
        tile, uv_ego = render_tile(fisheye, ego, joints, names, parents,
                                   [f"frame {frame} ego", f"f={fisheye.fx:.0f} k1={k1:+.3f}", f"k2={k2:+.4f}"])
        rows[1].append(tile)
        record.append({"frame": int(frame), "joint_names": names, "joints_3d_world": joints.tolist(),
                       "external": {"camera": {**pinhole.to_dict(), "world_to_camera": ext.tolist()},
                                    "joints_2d": uv_ext.round(4).tolist()},
                       "egocentric": {"camera": {**fisheye.to_dict(), "world_to_camera": ego.tolist()},
                                      "joints_2d": uv_ego.round(4).tolist()}})
    sheet = np.vstack([np.hstack(r) for r in rows])
    out.mkdir(parents=True, exist_ok=True)
    sheet_path = atomic_write(out / "contact_sheet.png", lambda p: cv2.imwrite(str(p), sheet))
    json_path = atomic_write_json(out / "projections.json", {"clip": str(clip), "samples": record})
    print(f"wrote    {sheet_path}")
    print(f"wrote    {json_path}")
    return {"sheet": sheet_path, "projections": json_path}
