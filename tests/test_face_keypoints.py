"""Face keypoints (COCO nose, eyes, ears): landmark grammar, the bodies' landmark geometry, surface visibility,
labels from the render, and the 17-keypoint COCO export.

Run: ``.venv/bin/python -m pytest -q tests/test_face_keypoints.py`` (bpy-free + bpy 5.0.1) and
``.venv-bpy42/bin/python -m pytest -q -m bpy tests/test_face_keypoints.py`` (bpy 4.2).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from datagen.bodies.bone_map import BONE_MAP_DIR, BoneMapError, load_bone_map
from datagen.bodies.landmarks import (
    FACE_KEYPOINTS,
    LandmarkError,
    check_vertex_ids,
    face_geometry,
    landmark_points,
    landmarks_to_json,
    load_landmarks,
    same_landmarks,
)
from datagen.dataset.labels import OCCLUDED, OUTSIDE, SURFACE_DEPTH_TOLERANCE_M, VISIBLE, surface_visibility

FRONT = """
[render]
width = 128
height = 128
samples = 4
denoise = false
supersample = 1.0

[motion]
clips = ["mocap/cmu_bvh_mb/02_01.bvh"]

[camera]
rig = "external"
model = "MODEL"
hfov_deg = [50.0, 50.0]
azimuth_deg = [AZ0, AZ1]
elevation_deg = [5.0, 10.0]
distance_m = [3.0, 3.0]
roll_deg = [0.0, 0.0]

[body]
kinds = ["mannequin", "makehuman"]
"""


def _anatomy(g: dict[str, float], eyes: tuple[float, float], ears: tuple[float, float], mirror: float) -> None:
    """Hold a rest-pose face to anatomical ranges (metres; rest frame: front -Y, left +X)."""
    assert eyes[0] < g["eye_distance"] < eyes[1], g
    assert ears[0] < g["ear_distance"] < ears[1], g
    assert g["mirror_error"] < mirror, g
    assert g["nose_off_midline"] < 1e-3, g
    assert 0.01 < g["eyes_above_nose"] < 0.06, g          # eyes above the nose tip
    assert 0.015 < g["nose_ahead_of_eyes"] < 0.05, g      # the nose tip in front of the eyes
    assert g["left_eye_x"] > 0 and g["left_ear_x"] > g["left_eye_x"], g   # the character's left = +X
    assert g["nose_ahead_of_head"] > 0.1 and g["left_eye_ahead_of_head"] > 0.08, g  # in front of the head joint
    assert -0.02 < g["left_ear_ahead_of_head"] < 0.06 and -0.02 < g["right_ear_ahead_of_head"] < 0.06, g  # level


# =========================================================================== grammar


def _bone_map_with(tmp_path: Path, landmarks: Any) -> Path:
    data = json.loads((BONE_MAP_DIR / "mannequin.json").read_text())
    data["landmarks"] = landmarks
    path = tmp_path / "user_rig.json"
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize(("landmarks", "message"), [
    ({"chin": {"vertices": [1]}}, "unknown landmark 'chin'"),
    ({"nose": {"vertices": []}}, "'landmarks' 'nose': 'vertices' must be a non-empty list"),
    ({"nose": {"vertices": [-1, 2]}}, "'landmarks' 'nose': 'vertices' must be a non-empty list"),
    ({"nose": {"vertices": [1, 1]}}, "lists a vertex twice"),
    ({"left_eye": {"vertices": [1, 2], "weights": [1.0]}}, "'landmarks' 'left_eye': 'weights' must be a list of 2"),
    ({"left_eye": {"vertices": [1, 2], "weights": [1.0, -1.0]}}, "positive numbers"),
    ({"nose": {"vertices": [1], "mesh": 3}}, "'mesh' must be a mesh name"),
    ({"nose": {"vertices": [1], "colour": "red"}}, "unknown keys ['colour']"),
    ([1, 2], "'landmarks' must be an object"),
])
def test_bad_landmarks_are_refused_naming_file_and_field(tmp_path: Path, landmarks: Any, message: str) -> None:
    path = _bone_map_with(tmp_path, landmarks)
    with pytest.raises(BoneMapError) as info:
        load_bone_map(path)
    assert str(path) in str(info.value) and message in str(info.value)


def test_landmark_grammar_round_trip_and_vertex_checks(tmp_path: Path) -> None:
    spec = {"nose": {"vertices": [3]}, "left_ear": {"vertices": [0, 1], "weights": [0.25, 0.75], "mesh": "Head"}}
    bm = load_bone_map(_bone_map_with(tmp_path, spec))
    assert list(bm.landmarks) == ["nose", "left_ear"]          # COCO order, whatever the file's
    assert landmarks_to_json(bm.landmarks) == spec
    V = {None: np.eye(4, 3), "Head": np.array([[0.0, 0, 0], [4.0, 0, 0]])}
    assert np.allclose(landmark_points(bm.landmarks, V), [[0, 0, 0], [3.0, 0, 0]])
    check_vertex_ids(bm.landmarks, {None: 4, "Head": 2}, "x")
    with pytest.raises(LandmarkError, match=r"(?s)x: .*'nose': vertex ids \[3\] beyond the 3 vertices"):
        check_vertex_ids(bm.landmarks, {None: 3, "Head": 2}, "x")
    with pytest.raises(LandmarkError, match="mesh 'Head' not in the body"):
        check_vertex_ids(bm.landmarks, {None: 4, "Body": 2}, "x")
    with pytest.raises(LandmarkError, match="prop: invalid landmarks"):
        load_landmarks({"nose": {}}, "prop")
    assert load_bone_map("mannequin").landmarks == {}          # the mannequin's come from its builder


# =========================================================================== the bodies' landmarks


def test_makehuman_landmarks_are_derived_and_anatomical() -> None:
    pytest.importorskip("datagen.bodies.makehuman")
    from datagen.bodies.landmark_derivation import derive_makehuman
    from datagen.bodies.makehuman import load_makehuman

    bm = load_bone_map("makehuman_cmu_mb")
    derived = derive_makehuman()
    assert landmarks_to_json(derived) == landmarks_to_json(bm.landmarks)   # the bone map holds the derivation
    body = load_makehuman()
    assert (body.source_index == np.arange(len(body.vertices))).all()   # built ids = base.obj ids
    P = landmark_points(bm.landmarks, {None: body.vertices})
    g = face_geometry(dict(zip(bm.landmarks, P, strict=True)), body.bone("Head").head)
    _anatomy(g, eyes=(0.055, 0.075), ears=(0.13, 0.18), mirror=1e-4)
    assert len(bm.landmarks["left_eye"].vertices) == len(bm.landmarks["right_eye"].vertices) == 28


@pytest.mark.parametrize("seed", [None, 3, 11])
def test_mannequin_landmarks_lie_on_its_head(seed: int | None) -> None:
    from datagen.bodies.body_mesh import build_body_mesh, face_landmark_targets
    from datagen.bodies.body_model import PART_IDS, make_body_model

    body = make_body_model(1.75, seed)
    mesh = build_body_mesh(body)
    assert list(mesh.landmarks) == list(FACE_KEYPOINTS)
    P = landmark_points(mesh.landmarks, {None: mesh.vertices})
    targets = face_landmark_targets(body)
    for k, (name, lm) in enumerate(mesh.landmarks.items()):
        assert np.linalg.norm(P[k] - targets[name]) < 2e-3       # on the surface, at the intended place
        assert (mesh.part_ids[list(lm.vertices)] == PART_IDS["head"]).all()
        assert len(lm.vertices) <= 3 and abs(sum(lm.weights) - 1) < 1e-9 and min(lm.weights) > 0
    g = face_geometry(dict(zip(mesh.landmarks, P, strict=True)), body.joint("Head"))
    _anatomy(g, eyes=(0.05, 0.07), ears=(0.13, 0.17), mirror=1e-6)


# =========================================================================== surface visibility


def test_surface_visibility_codes() -> None:
    from datagen.core.cameras import Pinhole
    from datagen.dataset.labels import project_joints

    cam = Pinhole(fx=50.0, fy=50.0, cx=15.5, cy=15.5, width=32, height=32)
    depth = np.full((32, 32), np.inf)
    depth[:, :16] = 2.0                     # a wall on the left half, 2 m away
    person = np.isfinite(depth)
    P = np.array([[-0.3, 0.0, 2.0],         # on the wall: visible
                  [-0.3, 0.0, 2.0 + 2 * SURFACE_DEPTH_TOLERANCE_M],   # behind it: occluded
                  [-0.3, 0.0, 2.0 - 2 * SURFACE_DEPTH_TOLERANCE_M],   # in front of it (no surface there): occluded
                  [0.3, 0.0, 2.0],          # over the background
                  [-0.006, 0.0, 2.0],       # 0.35 px right of the wall's edge pixel: the silhouette, visible
                  [5.0, 0.0, 2.0]])         # outside the image
    Pc, uv, inside, imaged = project_joints(cam, np.eye(4), P)
    vis = surface_visibility(uv, Pc, inside, depth, person, imaged=imaged)
    assert vis.tolist() == [VISIBLE, OCCLUDED, OCCLUDED, OCCLUDED, VISIBLE, OUTSIDE]


# =========================================================================== COCO export (bpy-free)


def test_coco_exports_face_keypoints_and_evaluates_to_one(tmp_path: Path) -> None:
    pytest.importorskip("pycocotools")
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    from datagen.core.cameras import from_dict
    from datagen.dataset import coco
    from datagen.dataset.labels import keypoint_fields
    from datagen.dataset.layout import DatasetError
    from datagen.dataset.reader import read_depth, read_label, read_mask, verify_dataset
    from tests.fixtures_dataset import make_synthetic_dataset

    out = make_synthetic_dataset(tmp_path / "ds", n=3)
    old = coco.build_coco(out)                                  # labels without face keypoints: v = 0
    assert all(a["keypoints"][:15] == [0] * 15 for a in old["annotations"])
    for lp in sorted((out / "labels").glob("*.json")):          # give each label face points near its head joint
        lab = json.loads(lp.read_text())
        head = np.asarray(lab["joints_3d_world"][lab["joint_names"].index("head")])
        pts = head + np.array([[0, -0.1, 0], [0.03, -0.08, 0.03], [-0.03, -0.08, 0.03], [0.08, 0, 0], [-0.08, 0, 0]])
        depth = read_depth(out / lab["depth"])
        lab.update(keypoint_fields(from_dict(lab["camera"]), np.asarray(lab["camera"]["world_to_camera"]),
                                   list(FACE_KEYPOINTS), pts, "test", np.where(depth > 0, depth, np.inf),
                                   read_mask(out / lab["mask"]) > 0))
        lp.write_text(json.dumps(lab))
        read_label(lp)
    assert verify_dataset(out) == []
    data = coco.build_coco(out)
    labels = {int(json.loads(p.read_text())["id"]): json.loads(p.read_text()) for p in (out / "labels").glob("*.json")}
    for ann in data["annotations"]:
        lab = labels[ann["image_id"]]
        kp = np.asarray(ann["keypoints"], float).reshape(17, 3)
        assert kp[:5, 2].tolist() == lab["keypoint_visibility"]
        shown = kp[:5, 2] > 0
        assert np.allclose(kp[:5][shown, :2], np.asarray(lab["keypoints_2d"])[shown] + 0.5)
    assert any(v > 0 for a in data["annotations"] for v in a["keypoints"][2:15:3])
    dest = tmp_path / "coco.json"
    dest.write_text(json.dumps(data))
    gt = COCO(str(dest))
    results = [{"image_id": a["image_id"], "category_id": 1, "keypoints": a["keypoints"], "score": 1.0}
               for a in data["annotations"]]
    ev = COCOeval(gt, gt.loadRes(results), "keypoints")
    ev.evaluate()
    ev.accumulate()
    ev.summarize()
    assert ev.stats[0] == pytest.approx(1.0)                    # OKS of the annotations with themselves
    # a label written before label_version 2 (no face fields) still reads and exports with v = 0
    first = sorted((out / "labels").glob("*.json"))[0]
    lab = json.loads(first.read_text())
    for key in ("keypoint_names", "keypoints_2d", "keypoints_3d_cam", "keypoints_3d_world", "keypoint_visibility",
                "keypoint_source", "keypoint_definition"):
        del lab[key]
    lab["label_version"] = 1
    first.write_text(json.dumps(lab))
    assert read_label(first)["label_version"] == 1 and verify_dataset(out) == []
    ann = next(a for a in coco.build_coco(out)["annotations"] if a["image_id"] == int(lab["id"]))
    assert ann["keypoints"][:15] == [0] * 15
    bad = dict(lab, keypoint_names=["nose"], keypoints_2d=[], keypoints_3d_cam=[], keypoints_3d_world=[],
               keypoint_visibility=[])
    first.write_text(json.dumps(bad))
    with pytest.raises(DatasetError, match="keypoints_2d"):
        read_label(first)


# =========================================================================== in Blender


@pytest.mark.bpy
def test_quaternius_landmarks_are_derived_and_follow_the_head() -> None:
    pytest.importorskip("bpy")
    import bpy

    from datagen.blender import bodies
    from datagen.blender.landmarks import face_keypoints, landmark_meshes
    from datagen.bodies.landmark_derivation import QUATERNIUS_HEAD_MESH, derive_quaternius

    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm = bodies.build_body("quaternius")
    bm = bodies.bone_map_of(arm)
    mesh = landmark_meshes(arm, bodies.body_meshes(arm))[QUATERNIUS_HEAD_MESH].data
    co = np.array([v.co for v in mesh.vertices], dtype=np.float64)
    faces = [tuple(p.vertices) for p in mesh.polygons]
    derived = derive_quaternius(co, faces, [p.material_index for p in mesh.polygons])
    assert same_landmarks(derived, bm.landmarks)    # same ids on this Blender
    names, rest, source = face_keypoints(arm, bodies.body_meshes(arm), bm)
    assert names == list(FACE_KEYPOINTS) and source == "bone_map"
    g = face_geometry(dict(zip(names, rest, strict=True)), np.array(arm.data.bones["Head"].head_local))
    # a stylised head: big eyes far apart; the asset has no right ear (hair there), so only y, z mirror
    _anatomy(g, eyes=(0.07, 0.1), ears=(0.15, 0.22), mirror=0.03)
    assert abs(rest[3, 1] - rest[4, 1]) < 5e-3 and abs(rest[3, 2] - rest[4, 2]) < 5e-3
    # nodding the head moves the points rigidly with it
    bodies.set_pose_rotations(arm, {"Head": (0.4, 0.0, 0.0)})
    _, posed, _ = face_keypoints(arm, bodies.body_meshes(arm), bm)
    assert np.linalg.norm(posed - rest, axis=1).min() > 0.01
    d_rest, d_posed = (np.linalg.norm(p[:, None] - p[None], axis=-1) for p in (rest, posed))
    assert np.abs(d_rest - d_posed).max() < 2e-3


def _render(tmp_path: Path, name: str, model: str, az: tuple[float, float], num: int = 4) -> Path:
    from datagen.cli.generate import main

    cfg = tmp_path / f"{name}.toml"
    cfg.write_text(FRONT.replace("MODEL", model).replace("AZ0", str(az[0])).replace("AZ1", str(az[1])))
    out = tmp_path / name
    assert main(["--config", str(cfg), "--out", str(out), "--num", str(num), "--seed", "1"]) == 0
    return out


def _labels(out: Path) -> list[dict[str, Any]]:
    return [json.loads(p.read_text()) for p in sorted((out / "labels").glob("*.json"))]


def _projection_oracle(lab: dict[str, Any]) -> None:
    """keypoints_2d against OpenCV's own projection of keypoints_3d_world (an independent implementation)."""
    import cv2

    cam = lab["camera"]
    T = np.asarray(cam["world_to_camera"], dtype=np.float64)
    rvec, _ = cv2.Rodrigues(T[:3, :3])
    K = np.array([[cam["fx"], 0, cam["cx"]], [0, cam["fy"], cam["cy"]], [0, 0, 1]], dtype=np.float64)
    Pw = np.asarray(lab["keypoints_3d_world"], dtype=np.float64)
    if cam["model"] == "pinhole":
        uv, _ = cv2.projectPoints(Pw, rvec, T[:3, 3], K, np.zeros(5))
    else:
        k = np.zeros(4)
        k[:len(cam["k"])] = cam["k"]
        uv, _ = cv2.fisheye.projectPoints(Pw.reshape(-1, 1, 3), rvec, T[:3, 3], K, k)
        Pc = Pw @ T[:3, :3].T + T[:3, 3]
        assert (Pc[:, 2] > 0).all()          # cv2.fisheye is only right in front of the camera
    assert np.abs(uv.reshape(-1, 2) - np.asarray(lab["keypoints_2d"])).max() < 1e-6
    assert np.allclose(np.asarray(lab["keypoints_3d_world"]) @ T[:3, :3].T + T[:3, 3], lab["keypoints_3d_cam"],
                       atol=1e-9)


# long function: one rendered set (front, back, fisheye) is checked end to end: files, oracle, COCO, checker
@pytest.mark.bpy
def test_rendered_face_keypoints_front_back_fisheye_and_coco(tmp_path: Path) -> None:
    pytest.importorskip("bpy")
    pytest.importorskip("pycocotools")
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    from datagen.dataset import coco
    from datagen.dataset.reader import read_depth, read_mask, verify_dataset
    from tests.generate_checks import run_checker

    front = _render(tmp_path, "front", "pinhole", (-15.0, 15.0))
    back = _render(tmp_path, "back", "pinhole", (170.0, 190.0))
    fish = _render(tmp_path, "fisheye", "kannala_brandt", (-20.0, 20.0), num=2)
    kinds = set()
    for out in (front, back, fish):
        proc = run_checker(out)
        assert proc.returncode == 0, proc.stdout + proc.stderr          # check_dataset still passes
        assert verify_dataset(out) == []
        for lab in _labels(out):
            kinds.add(lab["body"]["kind"])
            assert lab["label_version"] == 2 and lab["keypoint_names"] == list(FACE_KEYPOINTS)
            assert lab["keypoint_source"] == ("body" if lab["body"]["kind"] == "mannequin" else "bone_map")
            _projection_oracle(lab)
            uv = np.asarray(lab["keypoints_2d"])
            inside = (uv > -0.5).all(axis=1) & (uv[:, 0] < lab["width"] - 0.5) & (uv[:, 1] < lab["height"] - 0.5)
            assert ((np.asarray(lab["keypoint_visibility"]) == 0) == ~inside).all()
            depth, mask = read_depth(out / lab["depth"]), read_mask(out / lab["mask"]) > 0
            for (u, v), P, vis in zip(lab["keypoints_2d"], lab["keypoints_3d_cam"], lab["keypoint_visibility"],
                                      strict=True):
                if vis != 2:
                    continue
                r, c = round(v), round(u)
                win = (slice(max(r - 1, 0), r + 2), slice(max(c - 1, 0), c + 2))
                on = mask[win] & (depth[win] > 0)
                assert on.any()                                       # on the person mask
                err = np.abs(depth[win][on] - P[2]).min() * np.linalg.norm(P) / P[2]
                assert err <= SURFACE_DEPTH_TOLERANCE_M + 1e-6        # and at its depth
    assert kinds == {"mannequin", "makehuman"}
    for lab in _labels(front):                # seen from the front: the nose and both eyes
        assert lab["keypoint_visibility"][:3] == [2, 2, 2], lab["body"]
    for lab in _labels(back):                 # from behind: the back of the head hides the nose and the eyes
        assert lab["keypoint_visibility"][:3] == [1, 1, 1], lab["body"]
    data = coco.build_coco(front)
    assert all(a["keypoints"][2] == 2 for a in data["annotations"])  # nose, v = 2
    dest = tmp_path / "coco.json"
    dest.write_text(json.dumps(data))
    gt = COCO(str(dest))
    res = [{"image_id": a["image_id"], "category_id": 1, "keypoints": a["keypoints"], "score": 1.0}
           for a in data["annotations"]]
    ev = COCOeval(gt, gt.loadRes(res), "keypoints")
    ev.evaluate()
    ev.accumulate()
    ev.summarize()
    assert ev.stats[0] == pytest.approx(1.0)


@pytest.mark.bpy
def test_posed_landmarks_equal_linear_blend_skinning() -> None:
    """The evaluated mesh's landmark points against skinning them in numpy from the weights and bone matrices."""
    pytest.importorskip("bpy")
    import bpy

    from datagen.blender import bodies
    from datagen.blender.landmarks import body_landmarks, face_keypoints
    from tests.skinning_oracle import lbs_points

    bpy.ops.wm.read_factory_settings(use_empty=True)
    for kind in ("mannequin", "makehuman"):
        arm = bodies.build_body(kind)
        bodies.set_pose_rotations(arm, {"Head": (0.3, 0.2, -0.1), "Neck": (0.2, 0.0, 0.3)})
        meshes = bodies.body_meshes(arm)
        bm = bodies.bone_map_of(arm)
        _, P, _ = face_keypoints(arm, meshes, bm)
        lms, _ = body_landmarks(arm, bm)
        ref = lbs_points(arm, meshes[0], lms)
        for k, lm in enumerate(lms.values()):
            assert np.linalg.norm(ref[k] - P[k]) < 1e-5, (kind, lm.name)
        assert math.isfinite(float(P.sum()))
