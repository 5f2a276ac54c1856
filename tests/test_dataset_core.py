"""bpy-free dataset pieces: config validation, per-sample plans, camera rigs, labels and visibility."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from datagen.core import cameras
from datagen.core.geometry import transform_points
from datagen.dataset.config import ConfigError, load_config
from datagen.dataset.labels import OCCLUDED, OUTSIDE, VISIBLE, make_label, visibility
from datagen.dataset.rigs import VIEWS16, body_facing, egocentric_camera, egocentric_cameras, external_camera
from datagen.dataset.sampling import PlanError, plan_sample, resolve_clips, sample_seed


@pytest.mark.parametrize("preset", ["external_pinhole", "external_fisheye", "egocentric_fisheye"])
def test_presets_load(preset: str) -> None:
    cfg = load_config(preset)
    assert cfg["render"]["width"] == 256
    assert (cfg["camera"]["model"] == "pinhole") == (preset == "external_pinhole")
    assert (cfg["camera"]["rig"] == "egocentric") == (preset == "egocentric_fisheye")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[camera]\nmodle = 'pinhole'\n", r"unknown key camera\.modle; valid keys in \[camera\]: rig, model"),
        ("[cameras]\n", r"unknown section \[cameras\]; valid sections: render, camera"),
        ("[camera]\nk1 = [0.5, 0.1]\n", r"camera\.k1 = \[0\.5, 0\.1\] has low > high"),
        ("[camera]\nmodel = 'kannala_brandt'\nk1 = [-0.5, -0.3]\n", r"camera: FisheyeSampler: k1_range"),
        ("[render]\nwidth = 0\n", r"render\.width must be an integer"),
        ("[camera]\nmodel = 'calibration'\n", r"needs camera\.calibration"),
        ("[body]\nkinds = ['robot']\n", r"body\.kinds must be"),
        ("[render]\ndevice = 'tpu'\n", r"render\.device must be 'auto', 'cpu' or 'gpu'"),
        ("[render]\ngpu_backend = 'vulkan'\n", r"render\.gpu_backend must be one of OPTIX"),
        ("[camera]\ncalibration_size = 'big'\n", r"camera\.calibration_size must be 'native' or 'render'"),
        ("[camera]\ncalibration_fov_deg = 300\n", r"camera\.calibration_fov_deg must be in \[0, 220\]"),
        ("[camera]\ncalibration_mask_valid = 'grey'\n", r"camera\.calibration_mask_valid must be"),
        ("[motion]\ncategories = ['walk', 'flying']\n", r"motion\.categories must be a list from walk, run"),
        ("[motion]\nbalance = 'frames'\n", r"motion\.balance must be 'take', 'category' or 'file'"),
        ("[motion]\nsplit = 'val'\n", r"motion\.split must be 'all', 'train' or 'test'"),
        ("not toml = = 3", "not valid TOML"),
    ],
)
def test_bad_configs_name_the_key(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message) as info:
        load_config(path)
    assert str(path) in str(info.value)


def test_unknown_preset_lists_the_presets() -> None:
    with pytest.raises(ConfigError, match=r"presets: .*egocentric_fisheye"):
        load_config("no_such_preset")


def test_sample_seeds_and_plans_are_deterministic_and_independent_of_order() -> None:
    cfg = load_config("egocentric_fisheye")
    clips = resolve_clips(cfg)
    assert len({sample_seed(3, i) for i in range(1000)}) == 1000
    assert sample_seed(3, 5) != sample_seed(4, 5)
    forward = [plan_sample(cfg, clips, 3, i) for i in range(6)]
    backward = [plan_sample(cfg, clips, 3, i) for i in reversed(range(6))][::-1]
    assert json.dumps(forward) == json.dumps(backward)
    ks = [p["camera"]["k"][:2] for p in forward]
    assert len({tuple(k) for k in ks}) == 6  # random k1, k2 per sample
    for p in forward:
        cameras.from_dict(p["camera"])  # every planned lens is valid


def test_views16_and_empty_mocap(tmp_path: Path) -> None:
    cfg = load_config("external_pinhole")
    cfg["camera"]["azimuth_deg"] = "views16"
    clips = resolve_clips(cfg)
    az = {round(np.degrees(plan_sample(cfg, clips, 0, i)["pose"]["azimuth"]), 6) for i in range(200)}
    assert az == {round(a, 6) for a in np.degrees(VIEWS16)}
    cfg["motion"]["clips"] = [str(tmp_path / "*.bvh")]
    with pytest.raises(PlanError, match="no motion files"):
        resolve_clips(cfg)


def test_external_camera_geometry() -> None:
    target = np.array([0.5, -1.0, 1.0])
    facing = body_facing(np.array([0.1, 0.0, 1.0]), np.array([-0.1, 0.0, 1.0]))  # left = +x -> faces -y
    assert np.allclose(facing, [0, -1, 0])
    T = external_camera(target, facing, azimuth=0.0, elevation=0.0, distance=3.0)
    eye = -T[:3, :3].T @ T[:3, 3]
    assert np.allclose(eye, target + np.array([0, -3, 0]))  # in front of the person
    assert np.allclose(transform_points(T, target[None])[0], [0, 0, 3])
    T = external_camera(target, facing, azimuth=np.pi / 2, elevation=np.radians(30), distance=2.0)
    eye = -T[:3, :3].T @ T[:3, 3]
    assert np.allclose(eye, target + 2.0 * np.array([np.cos(np.radians(30)), 0, np.sin(np.radians(30))]))


def test_egocentric_camera_sees_the_body_below() -> None:
    head = np.array([0.0, 0.0, 1.6])
    T = egocentric_camera(head, head_forward=[0, -1, 0], head_up=[0, 0, 1], pitch=np.radians(65),
                          forward_m=0.1, up_m=0.08)
    eye = -T[:3, :3].T @ T[:3, 3]
    assert np.allclose(eye, [0, -0.1, 1.68])
    feet, chest = np.array([[0.0, 0.05, 0.05]]), np.array([[0.0, 0.0, 1.3]])
    fcam, ccam = transform_points(T, feet)[0], transform_points(T, chest)[0]
    assert fcam[2] > 0 and ccam[2] > 0  # both in front of the lens
    assert ccam[1] / ccam[2] < fcam[1] / fcam[2] < 0  # chest nearer the top edge than the feet, both above centre
    assert abs(fcam[0]) < 1e-9  # the body's midline is the image's vertical centre line


def test_egocentric_cameras_batch_keeps_each_pose_apart() -> None:
    rng = np.random.default_rng(4)
    n = 6
    head = rng.normal(size=(n, 3)) + np.array([0.0, 0.0, 1.6])
    fwd = rng.normal(size=(n, 3))
    up = np.array([0.0, 0.0, 1.0]) + 0.2 * rng.normal(size=(n, 3))
    pitch, jr, js = rng.uniform(0.9, 1.3, n), rng.uniform(-0.05, 0.05, (n, 3)), rng.uniform(-0.01, 0.01, (n, 3))
    T = egocentric_cameras(head, fwd, up, pitch, 0.2, 0.1, jr, js)
    for i in range(n):
        single = egocentric_camera(head[i], fwd[i] / np.linalg.norm(fwd[i]), up[i], pitch[i], 0.2, 0.1, jr[i], js[i])
        np.testing.assert_allclose(T[i], single, atol=1e-12)
        R = T[i, :3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) > 0
    assert not np.allclose(T[0], T[1])


def test_visibility_from_depth_and_parts() -> None:
    H = W = 10
    depth = np.zeros((H, W))
    person = np.zeros((H, W), bool)
    person[2:8, 2:8] = True
    depth[person] = 2.0
    parts = np.zeros((H, W), int)
    parts[person] = 3
    uv = np.array([[4.0, 4.0], [4.0, 4.0], [4.0, 4.0], [20.0, 4.0], [0.0, 0.0], [4.0, 4.0]])
    z = np.array([2.05, 2.5, 2.2, 2.0, 2.0, 2.4])
    inside = np.array([True, True, True, False, True, True])
    vis = visibility(uv, z, inside, depth, person, parts, [[1], [1], [3], [1], [1], [3]])
    # near the surface -> visible; 50 cm behind another surface -> occluded; 20 cm behind its own part ->
    # visible (joints lie inside their part); outside -> 0; background pixel -> occluded (not imaged on
    # the person); 40 cm behind its own part (hips under the belly from a head camera) -> occluded
    assert vis.tolist() == [VISIBLE, OCCLUDED, VISIBLE, OUTSIDE, OCCLUDED, OCCLUDED]


def test_make_label_is_consistent() -> None:
    cam = cameras.from_dict({"model": "kannala_brandt", "f": 80.0, "cx": 63.5, "cy": 63.5, "k": [0.02, -0.004],
                             "width": 128, "height": 128, "fov_deg": 190})
    T = external_camera(np.array([0.0, 0.0, 1.0]), np.array([0.0, -1.0, 0.0]), 0.3, 0.2, 2.0)
    joints = np.array([[0.0, 0.0, 1.0], [0.2, 0.0, 1.5], [0.0, 0.0, 8.0]])
    depth = np.full((128, 128), 1.9)
    label = make_label(sample_id="00000001", seed=5, files={"image": "i.png", "depth": "d.exr", "mask": "m.png"},
                       camera=cam, world_to_camera=T, rig="external", joint_names=["a", "b", "c"],
                       joints_world=joints, depth=depth, person=np.ones((128, 128), bool), parts=None,
                       joint_parts=None, body={"kind": "mannequin"}, motion={"source": "x.bvh", "frame": 3})
    json.dumps(label, allow_nan=False)
    P = np.array(label["joints_3d_cam"])
    assert np.allclose(P, transform_points(np.array(label["camera"]["world_to_camera"]), joints))
    assert np.allclose(label["joints_2d"], cam.project(P))
    assert label["camera"]["rig"] == "external" and label["camera"]["k"][:2] == [0.02, -0.004]
    assert label["depth_definition"] == "camera_z"


def test_calibration_camera_is_planned(tmp_path: Path) -> None:
    cfg = load_config("egocentric_fisheye")
    cfg["camera"].update(model="calibration", calibration="fisheye/opencv_equidistant/tum_vi_kalibr_imucam_chain.yaml")
    clips = resolve_clips(cfg)
    cam = cameras.from_dict(plan_sample(cfg, clips, 0, 0)["camera"])
    # TUM-VI cam0 at its own size by default, imaging out to its corners (capped at 220 degrees)
    assert cam.model == "kannala_brandt" and (cam.width, cam.height) == (512, 512)
    assert cam.fx == 190.97847715128717 and cam.k[0] == 0.0034823894022493434
    assert cam.fov_deg == pytest.approx(220.0)
    # resampled uniformly to render.width: focal and centre halve (pixel-centre convention)
    cfg["camera"]["calibration_size"] = "render"
    cam = cameras.from_dict(plan_sample(cfg, clips, 0, 0)["camera"])
    assert (cam.width, cam.height) == (256, 256)
    assert cam.fx == pytest.approx(190.97847715128717 / 2) and cam.fy == pytest.approx(190.9733070521226 / 2)
    assert cam.cx == pytest.approx((254.93170605935475 + 0.5) / 2 - 0.5)
    assert cam.k[0] == pytest.approx(0.0034823894022493434)
    cfg["camera"]["calibration_size"] = "native"
    # the TUM-VI mask (white = not imaged) limits the field of view to what the lens sees (~189 degrees)
    cfg["camera"]["calibration_mask"] = "fisheye/opencv_equidistant/tum_vi_mask_tumvi0.png"
    cam = cameras.from_dict(plan_sample(cfg, clips, 0, 0)["camera"])
    assert 188.0 < cam.fov_deg < 191.0
    from datagen.render.warp import plan_equidistant, valid_pixels

    corner_and_centre = valid_pixels(cam, np.array([[0.0, 0.0], [511.0, 511.0], [255.0, 256.0], [255.0, 5.0]]))
    assert corner_and_centre.tolist() == [False, False, True, True]  # the mask's white corners are not labelled
    # what that saves: the equidistant render covers ~1.8x the image's pixels at supersample 1.2 (3.7x before)
    render = plan_equidistant(cam, 1.2)
    assert render.size ** 2 * np.pi / 4 / (512 * 512) < 2.0
    cfg["camera"]["calibration_fov_deg"] = 160.0  # an explicit field of view wins
    assert cameras.from_dict(plan_sample(cfg, clips, 0, 0)["camera"]).fov_deg == pytest.approx(160.0)
    cfg["camera"].update(calibration_fov_deg=0.0, calibration_mask="fisheye/no_such_mask.png")
    with pytest.raises(PlanError, match=r"camera\.calibration_mask .*no_such_mask\.png"):
        plan_sample(cfg, clips, 0, 0)
    cfg["camera"]["calibration_mask"] = ""
    # backplates (background.images_dir) are for external rigs: tests/test_worlds.py
    cfg["camera"]["rig"] = "external"
    cfg["world"]["kinds"] = {"backplate": 1.0}
    cfg["background"]["images_dir"] = str(tmp_path)
    with pytest.raises(PlanError, match="holds no"):
        plan_sample(cfg, clips, 0, 0)


def test_calibrations_default_to_a_smaller_supersample(tmp_path: Path) -> None:
    """A calibration renders at its own size: its default supersample (1.2) keeps it within 2x a pinhole's
    cost; an explicit value and every other model keep theirs (1.5 by default)."""
    cal = "fisheye/opencv_equidistant/tum_vi_kalibr_imucam_chain.yaml"
    path = tmp_path / "cal.toml"
    path.write_text(f"[camera]\nmodel = 'calibration'\ncalibration = '{cal}'\n")
    assert load_config(path)["render"]["supersample"] == 1.2
    path.write_text(f"[render]\nsupersample = 2.0\n[camera]\nmodel = 'calibration'\ncalibration = '{cal}'\n")
    assert load_config(path)["render"]["supersample"] == 2.0
    assert load_config("egocentric_fisheye")["render"]["supersample"] == 1.5
    assert load_config()["render"]["supersample"] == 1.5
