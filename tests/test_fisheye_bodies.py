"""Estimator B's body-proportion augmentation: bank bodies drawn as datagen draws them, their rigs built
without Blender equal to the rendered ones (oracle: the dataset stage's own posed rig and camera in
Blender), and the vectorised pair batches (oracle: the KannalaBrandt camera class, the clip's joints)."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import torch

from datagen import mocap
from datagen.core.cameras import KannalaBrandt, equidistant_focal
from datagen.core.paths import data_dir
from datagen.dataset.config import DEFAULTS, load_config
from datagen.dataset.rigs import egocentric_camera
from pipeline.fisheye.body_bank import BodyBank, build_body, draw_body_plans, retarget_clip
from pipeline.fisheye.mocap_pretrain import MocapPairs

needs_data = pytest.mark.skipif(not (data_dir() / "mocap").is_dir(), reason="shared mocap data not found")
CLIPS = ("mocap/cmu_bvh_mb/35_11.bvh", "mocap/cmu_asfamc/06/06_12.amc")


def test_body_plans_follow_the_dataset_defaults() -> None:
    plans = draw_body_plans(12, seed=5)
    assert [p["kind"] for p in plans] == ["mannequin", "makehuman"] * 6
    lo, hi = DEFAULTS["body"]["height_m"]
    assert all(lo <= p["height_m"] <= hi for p in plans)
    assert len({round(p["height_m"], 6) for p in plans}) == 12  # independent draws
    for p in plans:
        assert (p["shape"] is None) == (p["kind"] == "mannequin")
        if p["shape"] is not None:
            assert all(0.0 <= p["shape"][k] <= 1.0 for k in ("gender", "age", "muscle", "weight", "height"))
    assert draw_body_plans(12, seed=5) == plans and draw_body_plans(12, seed=6) != plans
    with pytest.raises(ValueError, match="quaternius"):
        build_body({"kind": "quaternius", "height_m": 1.7, "seed": 0})


@needs_data
def test_bank_rigs_have_the_planned_heights_and_move_with_the_take() -> None:
    bank = BodyBank(2, seed=1)
    motion = mocap.load(data_dir() / CLIPS[0], scale="auto").slice(0, 40)
    legs = []
    for i in range(2):
        body = bank[i]
        assert bank[i] is body  # built once
        rest_names, rest = body.bone_map.positions(body.rig.bone_names, body.rig.world_heads, body.rig.world_tails)
        r = {n: rest[k] for k, n in enumerate(rest_names)}
        legs.append(np.linalg.norm(r["l_hip"] - r["l_knee"]) + np.linalg.norm(r["l_knee"] - r["l_ankle"]))
        moved = retarget_clip(motion, body)
        assert moved.joints.shape == (40, len(moved.names), 3) and moved.head_turn.shape == (40, 3, 3)
        np.testing.assert_allclose(moved.head_turn @ np.swapaxes(moved.head_turn, 1, 2), np.broadcast_to(np.eye(3),
                                   (40, 3, 3)), atol=1e-9)
        # bone lengths are the rig's, not the take's: thigh + shin on every frame equals the rest's
        j = {n: moved.joints[:, k] for k, n in enumerate(moved.names)}
        posed = np.linalg.norm(j["l_hip"] - j["l_knee"], axis=1) + np.linalg.norm(j["l_knee"] - j["l_ankle"], axis=1)
        np.testing.assert_allclose(posed, legs[-1], rtol=1e-6)
    # taller body, longer legs (heights drawn in [1.55, 1.95])
    h = [bank.plans[i]["height_m"] for i in range(2)]
    assert (legs[0] > legs[1]) == (h[0] > h[1])


@needs_data
def test_draw_batch_is_the_pairs_distribution_vectorised() -> None:
    bank = BodyBank(2, seed=1)
    pairs = MocapPairs("train", clips=CLIPS, held_out=(), length=1000, seed=2, bodies=bank, bodies_per_clip=1)
    assert sorted({c.body for c in pairs.clips}) == sorted({"source", *[c.body for c in pairs.clips[1::2]]})
    a, b = pairs.draw_batch(4, 256), pairs.draw_batch(4, 256)
    for key in ("joints_2d", "joints_3d_cam", "visibility", "intrinsics", "world_to_camera", "frame"):
        assert torch.equal(a[key], b[key]), key
    assert not torch.equal(pairs.draw_batch(5, 256)["joints_2d"], a["joints_2d"])
    f0 = equidistant_focal(256, 190.0)
    for i in range(256):
        fx, fy, cx, cy, *k = a["intrinsics"][i].double().tolist()
        assert fx == fy and 0.9 * f0 - 1e-3 <= fx <= 1.1 * f0 + 1e-3 and abs(cx - 127.5) <= 0.03 * 256 + 1e-3
        cam = KannalaBrandt(fx=fx, fy=fy, cx=cx, cy=cy, k=tuple(k), width=256, height=256, fov_deg=190.0)
        p3 = a["joints_3d_cam"][i].double().numpy()
        np.testing.assert_allclose(np.asarray(cam.project(p3)), a["joints_2d"][i].double().numpy(), atol=2e-3)
        assert np.array_equal(np.where(cam.in_image(p3), 2, 0), a["visibility"][i].numpy())
        # the camera frame is the clip variant's joints at that frame through the returned world_to_camera
        clip = next(c for c in pairs.clips if str(c.path) == a["clip"][i] and c.body == a["body"][i])
        f = int(np.flatnonzero(clip.frames == int(a["frame"][i]))[0])
        T = a["world_to_camera"][i].double().numpy()
        np.testing.assert_allclose(clip.joints[f] @ T[:3, :3].T + T[:3, 3], p3, atol=2e-5)
        # the mount: the camera sits within the jitter of 0.20 m ahead and 0.10 m above the head
        centre = -T[:3, :3].T @ T[:3, 3]
        nominal = clip.head[f] + 0.20 * clip.forward[f] + 0.10 * clip.up[f]
        assert np.linalg.norm(centre - nominal) <= np.sqrt(3) * 0.01 + 1e-4
    # same distribution as the per-sample draws
    slow = pairs.batch(range(256))
    assert abs(float(a["joints_3d_cam"][..., 2].mean() - slow["joints_3d_cam"][..., 2].mean())) < 0.05
    assert abs(float((a["visibility"] > 0).float().mean() - (slow["visibility"] > 0).float().mean())) < 0.03


@needs_data
@pytest.mark.bpy
def test_bank_bodies_are_the_rendered_rigs(tmp_path: Path) -> None:
    """A MakeHuman and a mannequin sample built by the dataset stage in Blender: the bank's rig, retargeted on
    the stage's window, gives the same joints and the same egocentric camera."""
    pytest.importorskip("bpy")
    from datagen.blender.scene import RETARGET_WINDOW_S, SampleStage, camera_pose
    from datagen.dataset.sampling import plan_sample, resolve_clips

    cfg = load_config("egocentric_fisheye")
    cfg["motion"]["clips"] = list(CLIPS)
    cfg["body"]["clothes"] = "none"
    clips = resolve_clips(cfg)
    stage = SampleStage()
    seen = set()
    for index in range(12):
        plan = plan_sample(cfg, clips, 7, index)
        kind = plan["body"]["kind"]
        if kind in seen or kind not in ("mannequin", "makehuman"):
            continue
        seen.add(kind)
        sample = stage.build(copy.deepcopy(plan))
        w2c = camera_pose(plan, sample)
        motion = mocap.load(plan["clip"], scale="auto")
        window = round(RETARGET_WINDOW_S * motion.fps)
        frame = int(plan["frame"])
        start = max(0, frame - window)
        moved = retarget_clip(motion.slice(start, frame + window + 1), build_body(plan["body"]))
        names = list(sample.joint_names)
        P = moved.joints[frame - start][[moved.names.index(n) for n in names]]
        J = np.asarray(sample.joints_world)
        pelvis = names.index("pelvis")
        np.testing.assert_allclose(P - P[pelvis], J - J[pelvis], atol=1e-4)  # Blender stores float32
        pose = plan["pose"]
        turn = moved.head_turn[frame - start]
        T = egocentric_camera(P[names.index("head")], turn @ moved.rest_facing, turn @ np.array([0.0, 0.0, 1.0]),
                              pose["pitch"], pose["forward_m"], pose["up_m"], np.asarray(pose["jitter_rot"]),
                              np.asarray(pose["jitter_shift_m"]))
        np.testing.assert_allclose(P @ T[:3, :3].T + T[:3, 3], J @ w2c[:3, :3].T + w2c[:3, 3], atol=1e-4)
    assert seen == {"mannequin", "makehuman"}


def test_gpu_recipe_needs_a_gpu_unless_dry_run(tmp_path: Path) -> None:
    """scripts/gpu_recipe.py without a CUDA device stops before rendering (exit 2, one message); its dry run on
    the CPU is a README command (tests/test_readme_commands.py runs it and loads the model it exports)."""
    import subprocess
    import sys

    if torch.cuda.is_available():
        pytest.skip("a CUDA device is present: the no-GPU exit cannot be checked here")
    root = Path(__file__).resolve().parent.parent
    r = subprocess.run([sys.executable, str(root / "scripts" / "gpu_recipe.py"), "--out", str(tmp_path / "real")],
                       capture_output=True, text=True, timeout=120, check=False, cwd=root)
    assert r.returncode == 2 and "no CUDA device" in r.stderr, r.stderr
    assert not (tmp_path / "real" / "test").exists()
