"""Estimator A with a known camera pose: levelled virtual camera (elevation, roll) and floor-contact distance.

Oracles: a level camera and a tilted, rolled camera at the same place image the same rays (so the
levelled virtual cameras must agree); poses placed at a known scale along their rays; held-out CMU
poses projected by tilted cameras (the world floor at Z = 0, as in the labels).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from datagen.core.cameras import Pinhole
from datagen.dataset.rigs import external_camera, look_at_world_to_camera
from pipeline.common.metrics import mpjpe
from pipeline.common.models import default_checkpoint
from pipeline.selfocc.stage3d import data
from pipeline.selfocc.stage3d.lift import camera_up, centre_on_root
from pipeline.selfocc.stage3d.model_io import load_stage3d
from pipeline.selfocc.stage3d.placement import FloorPrior, floor_scale, fuse_scales

K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])


def _project(T: np.ndarray, X: np.ndarray) -> np.ndarray:
    c = X @ T[:3, :3].T + T[:3, 3]
    uv = c @ K.T
    return uv[:, :2] / uv[:, 2:3]


def test_levelled_virtual_camera_ignores_elevation_and_roll() -> None:
    rng = np.random.default_rng(0)
    X = rng.normal([0, 0, 1.0], [0.3, 0.3, 0.5], (15, 3))  # world points, Z up
    eye = np.array([3.0, -2.0, 1.6])
    level = look_at_world_to_camera(eye, eye + np.array([-3.0, 2.0, 0.0]), up=np.array([0, 0, 1.0]))
    for target_z, roll in ((0.2, 0.0), (1.0, 0.1), (-0.5, -0.08)):
        tilted = look_at_world_to_camera(eye, np.array([0.0, 0.0, target_z]), up=np.array([0, 0, 1.0]), roll=roll)
        n_level, _ = centre_on_root(_project(level, X), K, 0, camera_up(level))
        n_tilt, _ = centre_on_root(_project(tilted, X), K, 0, camera_up(tilted))
        np.testing.assert_allclose(n_tilt, n_level, atol=1e-9)
        n_assumed, _ = centre_on_root(_project(tilted, X), K, 0, None)  # the paper's level assumption
        if roll:  # the level assumption turns a rolled camera's skeleton by the roll
            assert np.abs(n_assumed - n_level).max() > 0.5 * abs(roll) * np.abs(n_level).max()
    assert camera_up(None) is None
    np.testing.assert_allclose(camera_up(level), [0, -1, 0], atol=1e-12)  # a level camera: up = -y


def test_floor_scale_recovers_a_known_scale_and_takes_the_contact_foot() -> None:
    T = external_camera(np.array([0, 0, 1.0]), np.array([0, -1.0, 0]), 0.3, math.radians(15), 3.5)
    prior = FloorPrior()
    h = prior.ankle_height_m
    # a skeleton with the left ankle (index 0) on the floor at the prior height, the right one raised
    world = np.array([[0.1, 0.0, h], [-0.1, 0.1, h + 0.25], [0.0, 0.0, 1.0]])
    cam = world @ T[:3, :3].T + T[:3, 3]
    for true_scale in (0.9, 1.0, 1.12):
        s, sd = floor_scale(cam / true_scale, T, [0, 1], prior)
        assert s == pytest.approx(true_scale, rel=1e-9)
        z_cam = float(np.linalg.inv(T)[2, 3])
        assert sd == pytest.approx(math.hypot(prior.ankle_height_sd_m / (z_cam - h),
                                              prior.ankle_depth_sd_m / np.linalg.norm(cam[0] / true_scale)))
    # a camera at the ankles' height sees no floor: no scale
    low = external_camera(np.array([0, 0, h]), np.array([0, -1.0, 0]), 0.0, 0.0, 3.0)
    assert floor_scale(world @ low[:3, :3].T + low[:3, 3], low, [0, 1], prior) is None


def test_fuse_scales_weights_and_rejects_an_airborne_floor() -> None:
    p = FloorPrior()
    assert fuse_scales(None, p) == (1.0, "lengths")
    s, by = fuse_scales((1.1, p.length_scale_sd), p)  # equal uncertainties: halfway
    assert by == "floor+lengths" and s == pytest.approx(1.05)
    s, by = fuse_scales((1.0 + 3 * math.hypot(0.01, p.length_scale_sd), 0.01), p)
    assert (s, by) == (1.0, "lengths")  # both feet far above the floor: not a contact


@pytest.fixture(scope="module")
def shipped() -> object:
    return load_stage3d(default_checkpoint("selfocc"))


def test_known_camera_pose_lowers_the_absolute_error_of_tilted_views(shipped) -> None:
    """Held-out CMU walking poses (a foot on the floor at Z = 0) seen by elevated, rolled cameras: with the
    camera's pose the absolute error is lower than with the paper's level-camera assumption. (In runs and
    jumps the lower ankle is often off the floor, where the floor cue helps less or not at all.)"""
    model = shipped
    clips = [c for c in data.split_clips(data.discover_clips())[1] if c.clip_id in ("02_01", "07_05")]
    assert len(clips) == 2
    world, _, _ = data.sample_poses(clips, 8, seed=3)
    names = list(model.joint_names_)
    li, ri = names.index("l_hip"), names.index("r_hip")
    cam = Pinhole(fx=600.0, fy=600.0, cx=319.5, cy=319.5, width=640, height=640)
    rng = np.random.default_rng(5)
    errs = {"pose": [], "level": []}
    for pose in world:
        facing = np.cross([0, 0, 1.0], pose[li] - pose[ri])
        T = external_camera(pose[0], facing, rng.uniform(0, 2 * np.pi), math.radians(rng.uniform(10, 25)),
                            rng.uniform(2.5, 4.5), roll=math.radians(rng.uniform(-5, 5)))
        gt = pose @ T[:3, :3].T + T[:3, 3]
        px = np.asarray(cam.project(gt))
        spec = {**cam.to_dict(), "world_to_camera": T.tolist()}
        for key, use in (("pose", True), ("level", False)):
            est = model.estimate(px, spec, camera_pose=use)
            errs[key].append(mpjpe(est.joints_3d_cam, gt))
            if use:
                assert est.placement["camera_pose"] and est.placement["by"] in ("lengths", "floor+lengths")
            else:
                assert est.placement == {"scale": 1.0, "by": "lengths", "camera_pose": False}
    assert len(errs["pose"]) == 16
    assert np.mean(errs["pose"]) < 0.9 * np.mean(errs["level"])  # measured 185 vs 229 mm
