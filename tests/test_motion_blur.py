"""Motion blur from the neighbouring mocap frames (bpy): the image is blurred where the body moves,
the labels are exactly those of the unblurred centre frame."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from datagen.core.cameras import from_dict
from datagen.dataset import reader as dataset_io
from datagen.dataset.config import load_config
from datagen.dataset.sampling import plan_sample, resolve_clips

SHUTTER_S = 0.06  # 7.2 frames of the 120 fps walk: the swinging foot moves several pixels


def _joints_2d(stage, plan: dict, offsets: tuple[int, ...], world_to_camera: np.ndarray, camera) -> np.ndarray:  # type: ignore[no-untyped-def]
    """(len(offsets), K, 2) joint pixels of the plan's body posed at retarget frames centre + offset."""
    from datagen.blender.scene import pose_frame, posed_joints

    sample = stage.build(plan)
    out = []
    for off in offsets:
        pose_frame(sample.armature, sample.result, sample.result_frame + off)
        _, J = posed_joints(sample.armature, sample.result)
        cam = (world_to_camera[:3, :3] @ J.T).T + world_to_camera[:3, 3]
        out.append(np.asarray(camera.project(cam)))
    return np.array(out)


@pytest.mark.bpy
def test_motion_blur_blurs_the_moving_limbs_and_keeps_the_centre_frame_labels(tmp_path: Path) -> None:
    pytest.importorskip("bpy")
    from datagen.blender.scene import SampleStage
    from datagen.blender.worker import render_sample

    cfg = load_config("external_pinhole")
    cfg["render"].update(width=96, height=96, samples=8, denoise=False)
    cfg["motion"]["clips"] = ["mocap/cmu_bvh_mb/02_01.bvh"]
    plan = plan_sample(cfg, resolve_clips(cfg), 3, 0)
    plan["sensor"]["params"] = {}  # the ideal camera: only the blur differs
    stage = SampleStage()
    for name, shutter in (("sharp", 0.0), ("blur", SHUTTER_S)):
        p = copy.deepcopy(plan)
        p["id"], p["sensor"]["shutter_s"] = name, shutter
        render_sample(cfg, p, tmp_path, stage)
    sharp, blur = (json.loads((tmp_path / "labels" / f"{n}.json").read_text()) for n in ("sharp", "blur"))
    for key in ("joints_2d", "joints_3d_cam", "joints_3d_world", "visibility", "camera", "keypoints_2d"):
        if key in sharp:
            assert blur[key] == sharp[key], key
    assert blur["motion"]["shutter_s"] == SHUTTER_S and sharp["motion"]["shutter"] == 0.0
    assert blur["motion"]["shutter"] == pytest.approx(SHUTTER_S * blur["motion"]["fps"])
    a, b = ({"image": dataset_io.read_image(tmp_path / lab["image"]),
             "mask": dataset_io.read_mask(tmp_path / lab["mask"]),
             "depth": dataset_io.read_depth(tmp_path / lab["depth"])} for lab in (sharp, blur))
    np.testing.assert_array_equal(a["mask"], b["mask"])
    np.testing.assert_array_equal(a["depth"], b["depth"])

    diff = np.abs(a["image"].astype(float) - b["image"].astype(float)).sum(axis=-1)
    person = cv2.dilate((a["mask"] > 0).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    assert diff[person].sum() > 0.6 * diff.sum()  # the rest: the moving shadow, sampling noise
    # near the fastest-moving joints (over the shutter) the images differ more than near the slowest
    w2c, camera = np.array(sharp["camera"]["world_to_camera"]), from_dict(sharp["camera"])
    uv = _joints_2d(stage, plan, (-3, 0, 3), w2c, camera)
    np.testing.assert_allclose(uv[1], np.array(sharp["joints_2d"]), atol=1e-6)
    speed = np.linalg.norm(uv[2] - uv[0], axis=-1)
    visible = np.array(sharp["visibility"]) == 2
    order = [j for j in np.argsort(speed) if visible[j]]

    def near(j: int) -> float:
        u, v = np.rint(uv[1, j]).astype(int)
        return float(diff[max(v - 3, 0):v + 4, max(u - 3, 0):u + 4].mean())

    slow, fast = np.mean([near(j) for j in order[:3]]), np.mean([near(j) for j in order[-3:]])
    assert speed[order[-3:]].min() > 2 * speed[order[:3]].max()
    assert fast > 2 * slow, (fast, slow)
