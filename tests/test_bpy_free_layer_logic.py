"""bpy-free logic that used to live in the Blender layer, tested without bpy.

Camera models from the add-on panel (:mod:`datagen.core.camera_samplers`), the files next to a
render and the estimators' checkout (:mod:`datagen.dataset.estimators`), the add-on's dataset-job
config (:mod:`datagen.dataset.jobs`), the estimate armature layout
(:mod:`datagen.dataset.estimate_layout`), an estimate as a motion (:mod:`datagen.retarget.estimate`) and
the light colour of a scene (:func:`datagen.render.conversions.blackbody_rgb`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from datagen.core.camera_samplers import random_camera_model, ui_camera_model
from datagen.core.cameras import Equidistant, KannalaBrandt, Pinhole, equidistant_focal
from datagen.core.paths import data_dir
from datagen.dataset.estimate_layout import MIN_BONE_LENGTH, bone_layout
from datagen.dataset.estimators import camera_file_of, known_camera_of, pipeline_checkout
from datagen.retarget.estimate import identity_mapping, kabsch, pose_motion

CLIP = data_dir() / "mocap" / "cmu_bvh_mb" / "02_01.bvh"


def test_ui_camera_model() -> None:
    pin = ui_camera_model("PINHOLE", 640, 480)
    assert isinstance(pin, Pinhole) and (pin.cx, pin.cy) == (319.5, 239.5)
    assert pin.fx == pytest.approx(320.0 / math.tan(math.radians(25.0)))
    assert ui_camera_model("pinhole", 64, 48, focal_px=50.0).fx == 50.0
    eq = ui_camera_model("FISHEYE", 256, 256, fov_deg=190.0)
    assert type(eq) is Equidistant and eq.fx == pytest.approx(equidistant_focal(256, 190.0))
    kb = ui_camera_model("FISHEYE", 256, 256, fov_deg=190.0, k1=0.01, k2=-0.001)
    assert type(kb) is KannalaBrandt and tuple(kb.k[:2]) == (0.01, -0.001)
    with pytest.raises(ValueError, match="expected PINHOLE or FISHEYE"):
        ui_camera_model("ORTHO", 64, 64)


def test_random_camera_model_is_seeded() -> None:
    a, b = random_camera_model("FISHEYE", 128, 128, 3), random_camera_model("FISHEYE", 128, 128, 3)
    assert isinstance(a, KannalaBrandt) and a.to_dict() == b.to_dict()
    assert random_camera_model("FISHEYE", 128, 128, 4).to_dict() != a.to_dict()
    assert isinstance(random_camera_model("PINHOLE", 128, 96, 0), Pinhole)


def test_camera_file_next_to_a_render(tmp_path: Path) -> None:
    image = tmp_path / "preview.png"
    assert camera_file_of(image) == tmp_path / "preview.camera.json"
    assert known_camera_of(image) is None
    spec = {"model": "pinhole", "fx": 10.0, "fy": 10.0, "cx": 1.5, "cy": 1.5, "width": 4, "height": 4}
    camera_file_of(image).write_text(json.dumps(spec))
    assert known_camera_of(image) == spec
    checkout = pipeline_checkout()
    assert checkout is None or (checkout / "pipeline").is_dir()


def test_dataset_config_toml_round_trip(tmp_path: Path) -> None:
    """The config the add-on writes for the dataset Blender reads back as the same resolved config."""
    from datagen.dataset.config import load_config
    from datagen.dataset.jobs import config_toml, dataset_config

    cfg = dataset_config("egocentric_fisheye", 64, 48, 2, [str(CLIP)], ["mannequin"])
    path = tmp_path / "c.toml"
    path.write_text(config_toml(cfg))
    assert load_config(path) == cfg
    assert (cfg["render"]["width"], cfg["render"]["height"], cfg["body"]["kinds"]) == (64, 48, ["mannequin"])


def test_bone_layout_parents_first_and_no_zero_bones() -> None:
    names = ["pelvis", "spine", "head", "l_hip"]
    joints = np.array([[0.0, 0.0, -3.0], [0.0, 0.3, -3.0], [0.0, 0.3, -3.0], [0.1, -0.05, -3.0]])
    bones = bone_layout(names, joints, [-1, 0, 1, 0])
    assert bones[0].name == "pelvis" and {b.name for b in bones} == set(names)
    seen = set()
    for b in bones:
        assert b.parent is None or b.parent in seen
        seen.add(b.name)
        assert np.linalg.norm(np.subtract(b.tail, b.head)) >= MIN_BONE_LENGTH * (1 - 1e-9)


def test_kabsch_recovers_a_rotation() -> None:
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec([0.3, -1.1, 0.7]).as_matrix()
    rest = np.random.default_rng(0).normal(size=(4, 3))
    np.testing.assert_allclose(kabsch(rest, rest @ R.T), R, atol=1e-12)
    assert kabsch(np.array([[1.0, 0, 0], [2.0, 0, 0]]), np.eye(3)[:2]) is None  # collinear: no rotation


def test_pose_motion_reproduces_the_pose() -> None:
    names = ["pelvis", "spine", "head", "l_hip", "l_knee"]
    parents = [-1, 0, 1, 0, 3]
    rest = np.array([[0, 0, 1.0], [0, 0, 1.3], [0, 0, 1.6], [0.1, 0, 1.0], [0.1, 0, 0.55]])
    posed = rest + np.array([[0.2, 0.1, 0.0], [0.25, 0.15, 0.02], [0.3, 0.1, 0.05], [0.3, 0.12, 0.0],
                             [0.4, 0.2, -0.1]])
    motion = pose_motion(names, posed, rest, parents, frames=3)
    assert motion.num_frames == 3
    np.testing.assert_allclose(motion.positions()[1], posed, atol=1e-9)
    mapping = identity_mapping(names)
    assert list(mapping.joints) == names and mapping.skeleton == tuple(names)


def test_blackbody_rgb() -> None:
    from datagen.render.conversions import blackbody_rgb

    warm, day = blackbody_rgb(3200.0), blackbody_rgb(6500.0)
    assert max(warm) == 1.0 and warm[0] > warm[1] > warm[2]
    assert min(day) > 0.95  # nearly white
    assert blackbody_rgb(100.0) == blackbody_rgb(1000.0)  # clamped to the fit's range
