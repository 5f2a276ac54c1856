"""Estimate files (bpy-free) and their import into Blender as an armature under a camera (bpy).

ROUND TRIP: dataset labels (tests/fixtures_dataset.py: the real on-disk format, pinhole and
Kannala-Brandt, external and egocentric) -> estimate_from_label -> write_estimate -> import_estimate:
the armature's joints (bone tails) in world space equal the labels' joints_3d_world and the camera
object's matrix_world equals the label's world_to_camera (OpenCV -> Blender). The round trip on a
sample rendered by the real generator is in tests/test_addon.py (through the add-on operators).
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from datagen import mocap
from datagen.core.geometry import blender_camera_matrix_world, invert_rigid, transform_points
from datagen.dataset import estimate_file as ef
from datagen.dataset.estimators import EstimatorError, estimator_command, run_estimator

#: Acceptance of the round trip: joints (metres) and camera matrix entries.
JOINT_TOL_M, CAMERA_TOL = 1e-3, 1e-6


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from tests.fixtures_dataset import make_synthetic_dataset

    return make_synthetic_dataset(tmp_path_factory.mktemp("ds"), n=3, width=64, height=48)


@pytest.fixture(scope="module")
def labels(dataset: Path) -> list[dict[str, Any]]:
    return [json.loads(p.read_text()) for p in sorted((dataset / "labels").glob("*.json"))]


@pytest.fixture()
def good(labels: list[dict[str, Any]]) -> dict[str, Any]:
    return ef.estimate_from_label(labels[0])


# =========================================================================== bpy-free: the file format


def test_estimate_from_label_fields(labels: list[dict[str, Any]], dataset: Path) -> None:
    est = ef.estimate_from_label(labels[0], dataset)
    for key in ef.ESTIMATE_FIELDS:
        assert key in est
    assert est["estimator"] == ef.GROUND_TRUTH
    assert Path(est["image"]).is_file() and Path(est["image"]).is_absolute()
    assert est["joints_3d_cam"] == labels[0]["joints_3d_cam"]
    assert est["camera"]["world_to_camera"] == labels[0]["camera"]["world_to_camera"]
    assert est["parents"] == mocap.canonical_parents()
    assert est["scores"] == [1.0] * len(est["joint_names"])


def test_write_and_read_back(tmp_path: Path, good: dict[str, Any]) -> None:
    path = ef.write_estimate(tmp_path / "e.json", good)
    back = ef.read_estimate(path)
    assert back["_path"] == str(path.resolve())
    assert {k: v for k, v in back.items() if k != "_path"} == good
    assert [p.name for p in tmp_path.iterdir()] == ["e.json"]  # no temporary file left


def test_failed_write_leaves_nothing(tmp_path: Path, good: dict[str, Any]) -> None:
    bad = dict(good, joints_3d_cam=[[0.0, 0.0]])
    with pytest.raises(ef.EstimateFileError, match="joints_3d_cam"):
        ef.write_estimate(tmp_path / "e.json", bad)
    assert list(tmp_path.iterdir()) == []


def _mutations() -> list[tuple[str, Any, str]]:
    """(id, mutation of an estimate dict, field the error must name)."""

    def drop(key: str) -> Any:
        return lambda e: e.pop(key)

    def setv(key: str, value: Any) -> Any:
        return lambda e: e.__setitem__(key, value)

    def cam(key: str, value: Any) -> Any:
        return lambda e: e["camera"].__setitem__(key, value)

    rot = np.eye(4)
    rot[0, 0] = 2.0
    return [
        ("missing_joints_3d", drop("joints_3d_cam"), "joints_3d_cam"),
        ("missing_scores", drop("scores"), "scores"),
        ("missing_camera", drop("camera"), "camera"),
        ("estimator_empty", setv("estimator", " "), "estimator"),
        ("image_number", setv("image", 3), "image"),
        ("names_not_list", setv("joint_names", "pelvis"), "joint_names"),
        ("names_duplicate", lambda e: e["joint_names"].__setitem__(1, e["joint_names"][0]), "joint_names"),
        ("joints_3d_shape", lambda e: e.__setitem__("joints_3d_cam", e["joints_3d_cam"][:-1]), "joints_3d_cam"),
        ("joints_3d_nan", lambda e: e["joints_3d_cam"][2].__setitem__(1, float("nan")), "joints_3d_cam"),
        ("joints_3d_text", lambda e: e["joints_3d_cam"][2].__setitem__(1, "x"), "joints_3d_cam"),
        ("joints_2d_shape", lambda e: e.__setitem__("joints_2d", [[1.0, 2.0, 3.0]] * len(e["joint_names"])),
         "joints_2d"),
        ("scores_short", lambda e: e.__setitem__("scores", e["scores"][:3]), "scores"),
        ("camera_not_dict", setv("camera", [1, 2]), "camera"),
        ("camera_model", cam("model", "orthographic"), "camera"),
        ("camera_no_width", lambda e: e["camera"].pop("width"), "camera.width"),
        ("camera_fx_negative", cam("fx", -3.0), "camera"),
        ("w2c_shape", cam("world_to_camera", [[1, 0, 0], [0, 1, 0], [0, 0, 1]]), "camera.world_to_camera"),
        ("w2c_not_rigid", cam("world_to_camera", rot.tolist()), "camera.world_to_camera"),
        ("w2c_last_row", cam("world_to_camera", [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]]),
         "camera.world_to_camera"),
        ("parents_cycle", lambda e: e.__setitem__("parents", [1, 0, *e["parents"][2:]]), "parents"),
        ("parents_range", lambda e: e.__setitem__("parents", [99] * len(e["joint_names"])), "parents"),
        ("unknown_joint", lambda e: (e.pop("parents"), e["joint_names"].__setitem__(0, "tail_tip")), "joint_names"),
        ("version", setv("estimate_version", 7), "estimate_version"),
    ]


@pytest.mark.parametrize(("mutate", "field"), [m[1:] for m in _mutations()], ids=[m[0] for m in _mutations()])
def test_bad_estimates_name_the_file_and_field(tmp_path: Path, good: dict[str, Any], mutate: Any, field: str) -> None:
    est = copy.deepcopy(good)
    mutate(est)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(est))
    with pytest.raises(ef.EstimateFileError) as info:
        ef.read_estimate(path)
    assert info.value.field == field
    assert str(path) in str(info.value) and repr(field) in str(info.value)


def test_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(ef.EstimateFileError, match="not found"):
        ef.read_estimate(tmp_path / "none.json")
    bad = tmp_path / "trunc.json"
    bad.write_text('{"estimator": "x", ')
    with pytest.raises(ef.EstimateFileError, match=r"trunc\.json: not valid JSON"):
        ef.read_estimate(bad)
    bad.write_text("[1, 2]")
    with pytest.raises(ef.EstimateFileError, match="must be a JSON object"):
        ef.read_estimate(bad)


def test_skeleton_parents_of_the_known_sets() -> None:
    for name in ("xr_egopose16", "humaneva15"):
        target = mocap.load_target(name)
        assert ef.skeleton_parents(target.joint_names) == target.parents
    assert ef.skeleton_parents(mocap.canonical_joints()) == mocap.canonical_parents()
    # any order, and subsets: nearest present ancestor
    assert ef.skeleton_parents(["l_knee", "pelvis", "l_ankle"]) == [1, -1, 0]
    assert ef.skeleton_parents(["Head", "LeftFoot", "Neck"]) == [2, 2, -1]
    with pytest.raises(ef.EstimateFileError, match="parents"):
        ef.skeleton_parents(["pelvis", "antenna"])


def test_image_path_resolution(tmp_path: Path, good: dict[str, Any]) -> None:
    est = dict(good, image="images/x.png", _path=str(tmp_path / "est" / "e.json"))
    assert ef.image_path(est) == tmp_path / "est" / "images" / "x.png"
    assert ef.image_path(est, tmp_path) == tmp_path / "images" / "x.png"
    assert ef.image_path(dict(good, image=None)) is None


def test_estimator_command_is_an_argument_list() -> None:
    cmd = estimator_command("/py", "fisheye", "/a b.png", "/o.json", "CUDA", "/c.json", "/w.pt")
    assert cmd == ["/py", "-m", "pipeline", "estimate", "--estimator", "fisheye", "--image", "/a b.png", "--out",
                   "/o.json", "--device", "cuda", "--checkpoint", "/w.pt", "--camera", "/c.json"]


def bare_python(folder: Path) -> Path:
    """The python of a new virtual environment without packages (no numpy, torch or PoseSynth)."""
    import subprocess
    import sys

    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(folder)], check=True)
    return folder / "bin" / "python"


def test_missing_estimator_is_a_clear_error(tmp_path: Path) -> None:
    import sys

    from datagen.core.paths import REPO_ROOT

    img = tmp_path / "i.png"
    img.write_bytes(b"x")
    with pytest.raises(EstimatorError, match="no estimator Python set"):
        run_estimator("", "selfocc", img, tmp_path / "o.json")
    with pytest.raises(EstimatorError, match="does not exist"):
        run_estimator(str(tmp_path / "nopython"), "selfocc", img, tmp_path / "o.json")
    with pytest.raises(EstimatorError, match=r"no estimator is installed: .*No module named pipeline"):
        run_estimator(sys.executable, "selfocc", img, tmp_path / "o.json")  # no checkout on its path
    bare = str(bare_python(tmp_path / "venv"))
    for name in ("selfocc", "fisheye"):  # the checkout's pipeline, but an environment without its packages
        with pytest.raises(EstimatorError, match="no estimator is installed"):
            run_estimator(bare, name, img, tmp_path / "o.json", search_path=REPO_ROOT)
    with pytest.raises(EstimatorError, match="not found"):
        run_estimator(sys.executable, "selfocc", tmp_path / "none.png", tmp_path / "o.json")
    assert not (tmp_path / "o.json").exists()


def fake_estimator(folder: Path, estimate: dict[str, Any]) -> Path:
    """An executable standing in for an estimator environment's python: ``-m pipeline estimate ...``
    writes ``estimate`` (its camera replaced by ``--camera`` when given) and records its arguments."""
    import stat
    import sys

    script = folder / "fake_python"
    script.write_text(f"""#!{sys.executable}
import json, sys
args = sys.argv[1:]
assert args[:4] == ["-m", "pipeline", "estimate", "--estimator"], args
if "--help" in args:
    sys.exit(0)
est = json.loads({json.dumps(json.dumps(estimate))})
if "--camera" in args:
    est["camera"] = json.load(open(args[args.index("--camera") + 1]))
est["image"] = args[args.index("--image") + 1]
est["estimator"] = args[args.index("--estimator") + 1]
json.dump(est, open(args[args.index("--out") + 1], "w"))
json.dump(args, open({json.dumps(str(folder / "args.json"))}, "w"))
""")
    script.chmod(script.stat().st_mode | stat.S_IXUSR)
    return script


def test_run_estimator_with_a_stand_in(tmp_path: Path, good: dict[str, Any], dataset: Path) -> None:
    img = dataset / "images" / "00000000.png"
    python = fake_estimator(tmp_path, good)
    camera = dict(good["camera"])
    est = run_estimator(str(python), "fisheye", img, tmp_path / "out" / "e.json", "CUDA", camera, "/w.pt")
    assert est["estimator"] == "fisheye" and est["joints_3d_cam"] == good["joints_3d_cam"]
    args = json.loads((tmp_path / "args.json").read_text())
    assert args[args.index("--device") + 1] == "cuda" and args[args.index("--checkpoint") + 1] == "/w.pt"
    assert json.loads(Path(args[args.index("--camera") + 1]).read_text()) == camera


# =========================================================================== bpy: import into Blender


@pytest.fixture()
def bpy_scene() -> Any:
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy


def _check_round_trip(bpy: Any, arm: Any, label: dict[str, Any]) -> dict[str, float]:
    from datagen.blender.estimate_import import armature_joints

    cam = arm.parent
    assert cam is not None and cam.type == "CAMERA"
    names, world = armature_joints(arm)
    assert names == label["joint_names"]
    joint_err = float(np.abs(world - np.asarray(label["joints_3d_world"])).max())
    # the same straight from Blender: every joint is a bone tail, through the camera parent
    mw = np.array(arm.matrix_world)
    tails = np.array([mw[:3, :3] @ np.array(arm.data.bones[n].tail_local) + mw[:3, 3] for n in names])
    # Blender stores bone positions as float32: agreement to float32 rounding (relative 2^-23), not 1e-9 m
    f32 = 8 * float(np.finfo(np.float32).eps) * max(1.0, float(np.abs(world).max()))
    assert float(np.abs(tails - world).max()) <= f32
    T = np.asarray(label["camera"]["world_to_camera"])
    cam_err = float(np.abs(np.array(cam.matrix_world) - blender_camera_matrix_world(T)).max())
    assert joint_err < JOINT_TOL_M, joint_err
    assert cam_err < CAMERA_TOL, cam_err
    _, cam_frame = armature_joints(arm, world=False)
    assert float(np.abs(cam_frame - np.asarray(label["joints_3d_cam"])).max()) < JOINT_TOL_M
    return {"joint_err_m": joint_err, "camera_err": cam_err}


@pytest.mark.bpy
def test_round_trip_world_joints_and_camera(bpy_scene: Any, dataset: Path, labels: list[dict[str, Any]],
                                            tmp_path: Path) -> None:
    """ROUND TRIP over pinhole / fisheye external / fisheye egocentric labels (1 mm, 1e-6)."""
    from datagen.blender.estimate_import import CAMERA_PROP, import_estimate

    bpy = bpy_scene
    models = []
    for label in labels:
        path = ef.write_estimate(tmp_path / f"{label['id']}.json", ef.estimate_from_label(label, dataset))
        arm = import_estimate(path)
        err = _check_round_trip(bpy, arm, label)
        print(label["camera"]["model"], label["camera"]["rig"], err)
        cam = arm.parent
        scene = bpy.context.scene
        assert scene.camera == cam
        assert (scene.render.resolution_x, scene.render.resolution_y) == (64, 48)
        assert json.loads(cam[CAMERA_PROP])["fx"] == pytest.approx(label["camera"]["fx"])
        assert arm["posesynth_image_loaded"] and len(cam.data.background_images) == 1
        assert tuple(cam.data.background_images[0].image.size) == (64, 48)
        assert cam.data.type == ("PERSP" if label["camera"]["model"] == "pinhole" else "PANO")
        models.append(label["camera"]["model"])
        # one bone per joint; chains connected except roots and coincident joints
        bones = arm.data.bones
        assert len(bones) == len(label["joint_names"])
        parents = mocap.canonical_parents()
        for j, name in enumerate(label["joint_names"]):
            b = bones[name]
            assert (b.parent.name if b.parent else None) == (label["joint_names"][parents[j]] if parents[j] >= 0
                                                               else None)
            # roll: the bone's Z axis leans towards the camera centre (armature space = camera frame)
            mid = (np.array(b.head_local) + np.array(b.tail_local)) / 2
            z_axis = np.array(b.matrix_local)[:3, 2]
            assert float(np.dot(z_axis, -mid / np.linalg.norm(mid))) > 0.0, name
        connected = sum(b.use_connect for b in bones)
        assert connected >= len(bones) - 1 - 3  # the root, and the CMU spine/clavicle joints that coincide
    assert sorted(set(models)) == ["kannala_brandt", "pinhole"]


@pytest.mark.bpy
def test_pinhole_camera_reproduces_the_intrinsics(bpy_scene: Any, labels: list[dict[str, Any]]) -> None:
    """The imported Blender camera (lens, sensor, shifts, resolution) is the label's pinhole, exactly."""
    from datagen.blender.estimate_import import CAMERA_PROP, camera_model_of, import_estimate

    bpy = bpy_scene
    label = next(lab for lab in labels if lab["camera"]["model"] == "pinhole")
    arm = import_estimate(ef.estimate_from_label(label))
    cam = arm.parent
    del cam[CAMERA_PROP]  # read it back from Blender's own camera settings
    model = camera_model_of(cam, bpy.context.scene)
    for key in ("fx", "fy", "cx", "cy", "width", "height"):
        assert getattr(model, key) == pytest.approx(label["camera"][key], rel=1e-6, abs=1e-6), key


@pytest.mark.bpy
def test_no_camera_pose_puts_the_camera_at_the_origin_looking_along_y(bpy_scene: Any,
                                                                      labels: list[dict[str, Any]]) -> None:
    from datagen.blender.estimate_import import armature_joints, import_estimate
    from datagen.dataset.estimate_layout import DEFAULT_WORLD_TO_CAMERA

    est = ef.estimate_from_label(labels[0])
    est["camera"].pop("world_to_camera")
    est["image"] = "does/not/exist.png"
    arm = import_estimate(est)
    cam = arm.parent
    np.testing.assert_allclose(np.array(cam.matrix_world), blender_camera_matrix_world(DEFAULT_WORLD_TO_CAMERA),
                               atol=1e-7)
    names, world = armature_joints(arm)
    want = transform_points(invert_rigid(DEFAULT_WORLD_TO_CAMERA), np.asarray(est["joints_3d_cam"]))
    assert float(np.abs(world - want).max()) < JOINT_TOL_M
    # upright in the image (head above the ankles) -> upright in the scene, in front of the camera (+Y)
    assert world[names.index("head"), 2] > world[names.index("l_ankle"), 2]
    assert world[names.index("pelvis"), 1] > 0
    assert not arm["posesynth_image_loaded"] and len(cam.data.background_images) == 0


@pytest.mark.bpy
@pytest.mark.parametrize("target", ["xr_egopose16", "humaneva15"])
def test_estimator_joint_sets(bpy_scene: Any, labels: list[dict[str, Any]], target: str) -> None:
    """Estimates in the estimators' own joint sets import with their skeletons' hierarchy."""
    from datagen.blender.estimate_import import armature_joints, import_estimate

    label = labels[0]
    ts = mocap.load_target(target)
    names, cam = ts.apply(np.asarray(label["joints_3d_cam"]), label["joint_names"])
    est = {"estimator": "test", "image": None, "joint_names": names, "joints_2d": None,
           "joints_3d_cam": cam.tolist(), "camera": label["camera"], "scores": None}
    arm = import_estimate(est)
    for j, name in enumerate(names):
        b = arm.data.bones[name]
        assert (b.parent.name if b.parent else None) == (names[ts.parents[j]] if ts.parents[j] >= 0 else None)
    _, back = armature_joints(arm, world=False)
    assert float(np.abs(back - cam).max()) < JOINT_TOL_M
    assert "posesynth_score" not in arm.data.bones[names[0]]


@pytest.mark.bpy
def test_explicit_parents_and_coincident_joints(bpy_scene: Any, labels: list[dict[str, Any]]) -> None:
    from datagen.blender.estimate_import import armature_joints, import_estimate

    joints = [[0.0, 0.0, 3.0], [0.0, -0.5, 3.0], [0.0, -0.5, 3.0], [0.2, -0.6, 3.1]]
    est = {"estimator": "custom", "image": None, "joint_names": ["root", "a", "b", "c"], "joints_2d": None,
           "joints_3d_cam": joints, "camera": {k: labels[0]["camera"][k] for k in ("model", "fx", "fy", "cx", "cy",
                                                                                  "width", "height")},
           "scores": [0.9, 0.8, 0.7, 0.6], "parents": [-1, 0, 1, 2]}
    arm = import_estimate(est)
    _, back = armature_joints(arm, world=False)
    np.testing.assert_allclose(back, joints, atol=1e-6)  # b coincides with a: still its own (tiny) bone
    bones = arm.data.bones
    assert bones["a"].use_connect and not bones["b"].use_connect and bones["c"].use_connect
    assert bones["c"]["posesynth_score"] == pytest.approx(0.6)
    with pytest.raises(ef.EstimateFileError, match="joint_names"):
        import_estimate(dict(est, parents=None))


@pytest.mark.bpy
def test_import_keeps_render_settings_when_asked(bpy_scene: Any, labels: list[dict[str, Any]]) -> None:
    from datagen.blender.estimate_import import import_estimate

    bpy = bpy_scene
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = 320, 200
    arm = import_estimate(ef.estimate_from_label(labels[1]), configure_render=False)
    assert (scene.render.resolution_x, scene.render.resolution_y) == (320, 200)
    assert scene.camera is None or scene.camera != arm.parent
    with pytest.raises(ef.EstimateFileError, match="joints_3d_cam"):
        import_estimate(dict(ef.estimate_from_label(labels[1]), joints_3d_cam=[]))
