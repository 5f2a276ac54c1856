"""Asset bodies (MakeHuman, Quaternius) and bone maps.

bpy-free: the asset parsing (datagen.bodies.makehuman), the MakeHuman coordinate
convention, bone-map validation. bpy (``-m bpy``, both wheels): the bodies built
in Blender, measured by tests/blender_scripts/bodies_check.py, which the
Blender-binary tests (3.4) run too.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from datagen import mocap
from datagen.bodies import makehuman as ba
from datagen.bodies.assets import BodyAssetError, MissingAssetError, asset_path
from datagen.bodies.bone_map import BONE_MAP_DIR, BoneMapError, Segment, list_bone_maps, load_bone_map
from datagen.bodies.gltf import QUATERNIUS_FILE, read_glb, read_gltf_skeleton
from datagen.core.paths import REPO_ROOT, data_dir
from tests.script_loading import load_script

SCRIPTS = Path(__file__).parent / "blender_scripts"
BUILD_SCRIPT = REPO_ROOT / "blend_templates" / "build_bodies.py"

HAVE_MAKEHUMAN = all((data_dir() / p).is_file() for p in ba.MAKEHUMAN_FILES.values())
HAVE_QUATERNIUS = (data_dir() / QUATERNIUS_FILE).is_file()
needs_makehuman = pytest.mark.skipif(not HAVE_MAKEHUMAN, reason=f"MakeHuman asset files not in {data_dir()}")
needs_quaternius = pytest.mark.skipif(not HAVE_QUATERNIUS, reason=f"Quaternius asset file not in {data_dir()}")
needs_assets = pytest.mark.skipif(not (HAVE_MAKEHUMAN and HAVE_QUATERNIUS), reason=f"asset files not in {data_dir()}")


@pytest.fixture(scope="module")
def makehuman() -> ba.MakeHumanBody:
    if not HAVE_MAKEHUMAN:
        pytest.skip(f"MakeHuman asset files not in {data_dir()}")
    return ba.load_makehuman()


# =========================================================================== bone maps (bpy-free)


def _write_map(tmp_path: Path, **changes: Any) -> Path:
    """A copy of the quaternius map with top-level keys changed (None removes a key)."""
    data = json.loads((BONE_MAP_DIR / "quaternius.json").read_text())
    for k, v in changes.items():
        if v is None:
            data.pop(k, None)
        else:
            data[k] = v
    path = tmp_path / "edited.json"
    path.write_text(json.dumps(data))
    return path


def _bones(**changes: Any) -> dict[str, Any]:
    bones = json.loads((BONE_MAP_DIR / "quaternius.json").read_text())["bones"]
    bones.update(changes)
    return bones


def test_builtin_bone_maps_load() -> None:
    assert {"makehuman_cmu_mb", "quaternius"} <= set(list_bone_maps())
    mh = load_bone_map("makehuman_cmu_mb")
    q = load_bone_map("quaternius")
    assert mh.root == q.root == "Hips"
    assert mh.bones["LeftArm"] == Segment("l_shoulder", "l_elbow")
    assert q.bones["UpperArm.L"] == Segment("l_shoulder", "l_elbow")
    assert mh.bones["LeftHandFinger1"] is None and "LThumb" in mh.follow_parent
    assert mh.rest_pose == ba.MAKEHUMAN_FILES["tpose"] and q.rest_pose is None
    assert mh.unrealised == () and set(q.unrealised) == {"neck", "l_toe", "r_toe"}
    assert len(mh.bones) == 31 and len(q.bones) == 49
    # Loading by path gives the same map.
    assert load_bone_map(BONE_MAP_DIR / "quaternius.json").bones == q.bones
    # The pelvis is the midpoint of the hips on both rigs, as the canonical definition says.
    assert mh.joint_terms()["pelvis"] == ((0.5, "head", "LeftUpLeg"), (0.5, "head", "RightUpLeg"))
    assert set(q.joint_terms()) == set(mocap.canonical_joints()) - set(q.unrealised)


@needs_makehuman
def test_makehuman_bone_map_matches_the_rig() -> None:
    rig = ba.read_rig(asset_path(ba.MAKEHUMAN_FILES["rig"]))
    load_bone_map("makehuman_cmu_mb").check_bones([b.name for b in rig])
    assert load_bone_map("makehuman_cmu_mb").rest_pose_path().is_file()


@needs_quaternius
def test_quaternius_bone_map_matches_the_gltf_joints() -> None:
    skel = read_gltf_skeleton(asset_path(QUATERNIUS_FILE))
    load_bone_map("quaternius").check_bones(skel.joint_names)


def test_check_bones_lists_both_ways() -> None:
    bm = load_bone_map("makehuman_cmu_mb")
    names = [b for b in bm.bones if b != "LThumb"] + ["Tail"]
    with pytest.raises(BoneMapError, match=r"not in the bone map: \['Tail'\].*not in the rig: \['LThumb'\]"):
        bm.check_bones(names)


@pytest.mark.parametrize("changes, expected", [
    ({"bones": _bones(**{"UpperArm.L": {"head": "l_sholder", "tail": "l_elbw"}})},
     ["unknown canonical joint names", "l_sholder", "l_elbw"]),
    ({"bones": _bones(**{"Abdomen": {"head": "pelvis", "tail": "spine_lower"}})},
     ["segments realised by more than one bone", "Abdomen", "Hips"]),
    ({"bones": _bones(**{"Abdomen": {"head": "spine_lower", "tail": "spine_upper"}})},
     ["canonical joints pointed to by more than one bone", "spine_upper"]),
    ({"bones": _bones(**{"UpperArm.L": {"head": "l_elbow", "tail": "l_shoulder"}})},
     ["'l_shoulder' is not below 'l_elbow'"]),
    ({"bones": _bones(**{"UpperArm.L": "follow"})}, ["bone 'UpperArm.L'", "follow_parent"]),
    ({"bones": _bones(**{"UpperArm.L": {"head": "l_shoulder"}})}, ["bone 'UpperArm.L'"]),
    ({"bones": {}}, ["'bones' must be a non-empty object"]),
    ({"root": "Root"}, ["root bone 'Root' must realise a segment"]),
    ({"root": "Pelvis"}, ["root bone 'Pelvis' is not in 'bones'"]),
    ({"root": None}, ["'root' must name"]),
    ({"kind": "source"}, ["'kind' must be \"bone_map\""]),
    ({"rest_pose": "/abs/t-pose.json"}, ["'rest_pose' must be null or a path relative"]),
    ({"unrealised": ["neck"]}, ["realised by no bone and not listed in 'unrealised': ['l_toe', 'r_toe']"]),
    ({"unrealised": ["neck", "l_toe", "r_toe", "head"]}, ["listed in 'unrealised' but realised by a bone: ['head']"]),
    ({"unrealised": ["neck", "l_toe", "r_toe", "nose"]}, ["unknown canonical joint names in 'unrealised'"]),
    ({"rest_poses": None, "extra": 1}, ["unknown keys ['extra']"]),
    ({"joints": {"pelvis": {"middle": "Hips"}}}, ["'joints' 'pelvis'"]),
    ({"joints": {"pelvis_": {"head": "Hips"}}}, ["unknown canonical joint name 'pelvis_'"]),
])
def test_bone_map_errors_list_the_problems(tmp_path: Path, changes: dict[str, Any], expected: list[str]) -> None:
    path = _write_map(tmp_path, **changes)
    with pytest.raises(BoneMapError) as info:
        load_bone_map(path)
    message = str(info.value)
    assert str(path) in message
    for text in expected:
        assert text in message, message


def test_bone_map_errors_are_collected(tmp_path: Path) -> None:
    path = _write_map(tmp_path, root="Root", bones=_bones(**{"UpperArm.L": {"head": "x", "tail": "l_elbow"}}))
    with pytest.raises(BoneMapError) as info:
        load_bone_map(path)
    assert "unknown canonical joint names" in str(info.value) and "root bone 'Root'" in str(info.value)


def test_duplicate_bones_in_the_file_are_reported(tmp_path: Path) -> None:
    text = (BONE_MAP_DIR / "quaternius.json").read_text()
    text = text.replace('"Root": "follow_parent",', '"Root": "follow_parent",\n    "Hips": "follow_parent",')
    path = tmp_path / "dup.json"
    path.write_text(text)
    with pytest.raises(BoneMapError, match=r"duplicate keys \(bones listed twice\?\): \['Hips'\]"):
        load_bone_map(path)


def test_unknown_bone_map_name_and_bad_json(tmp_path: Path) -> None:
    with pytest.raises(BoneMapError, match=r"unknown bone map 'nope'.*quaternius"):
        load_bone_map("nope")
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(BoneMapError, match="not valid JSON"):
        load_bone_map(bad)
    with pytest.raises(BoneMapError, match="not found"):
        load_bone_map(tmp_path / "absent.json")


# =========================================================================== MakeHuman files (bpy-free)


@needs_makehuman
def test_obj_and_vertex_groups() -> None:
    obj = ba.read_obj(asset_path(ba.MAKEHUMAN_FILES["mesh"]))
    assert obj.vertices.shape == (19158, 3) and obj.uvs.shape == (21334, 2)
    assert len(obj.face_sizes) == 18486 and set(obj.face_sizes.tolist()) == {4}
    assert len(obj.groups) == 139 and obj.groups[0] == "body"  # 172 "g" lines, 139 distinct names
    groups = ba.read_vertex_groups(asset_path(ba.MAKEHUMAN_FILES["vertex_groups"]))
    assert np.array_equal(groups["body"], np.arange(13380))
    cubes, helpers = groups["JointCubes"], groups["HelperGeometry"]
    assert len(cubes) == 1000 and len(helpers) == 226 + 4552
    assert len(np.intersect1d(groups["body"], np.concatenate([cubes, helpers]))) == 0
    assert all(len(v) == 8 for k, v in groups.items() if k.startswith("joint-"))
    # Body faces use body vertices only; the "g body" faces are exactly those.
    body_group = obj.groups.index("body")
    corner_face = np.repeat(np.arange(len(obj.face_sizes)), obj.face_sizes)
    in_body = np.bincount(corner_face, weights=obj.face_vertices >= 13380) == 0
    assert np.array_equal(in_body, obj.face_groups == body_group)


@needs_makehuman
def test_obj_is_decimetres_y_up_and_matches_default_positions() -> None:
    """The coordinate finding: OBJ (x, y, z) dm, Y up, front +Z -> 0.1 (x, -z, y) m = MPFB's frame.

    The joint-cube centroids so mapped agree with the rig's ``default_position``
    to a few cm; the best similarity transform between the two is the identity
    (scale 0.998, 0.3 degrees, 1.5 cm shift), so the residual is a shape
    difference (MPFB's default human vs the raw base mesh), not a frame one.
    """
    r = ba.cube_centroids_vs_default_positions()
    A, B = r["computed"], r["default"]
    assert len(r["names"]) == 62
    err = np.linalg.norm(A - B, axis=1)
    assert err.mean() < 0.04 and err.max() < 0.06, (err.mean(), err.max())
    mA, mB = A.mean(axis=0), B.mean(axis=0)
    U, S, Vt = np.linalg.svd((B - mB).T @ (A - mA))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    scale = float((S * np.diag(D)).sum() / ((A - mA) ** 2).sum())
    angle = math.degrees(math.acos(min(1.0, (np.trace(R) - 1) / 2)))
    assert abs(scale - 1.0) < 0.01 and angle < 1.0, (scale, angle)
    assert np.linalg.norm(mB - scale * R @ mA) < 0.02
    # Other conventions are far off: no axis change, no unit change, a mirrored front.
    for transform in (0.1 * np.eye(3), ba.OBJ_TO_BLENDER * 10, 0.1 * np.array([[1, 0, 0], [0, 0, 1], [0, 1, 0]])):
        alt = ba.cube_centroids_vs_default_positions(transform=transform)
        assert np.linalg.norm(alt["computed"] - alt["default"], axis=1).mean() > 0.15
    # The character's left is +X in both.
    left = r["names"].index("LeftArm.head")
    assert A[left, 0] > 0.1 and B[left, 0] > 0.1


@needs_makehuman
def test_makehuman_body(makehuman: ba.MakeHumanBody) -> None:
    b = makehuman
    assert b.vertices.shape == (13380, 3) and len(b.face_sizes) == 13378
    assert b.face_vertices.max() < 13380 and np.array_equal(b.source_index, np.arange(13380))
    assert b.corner_uvs.shape == (len(b.face_vertices), 2) and 0.0 <= b.corner_uvs.min() <= b.corner_uvs.max() <= 1.0
    assert 1.5 <= b.height <= 2.0 and abs(b.height - 1.66589) < 1e-4
    assert b.vertices[:, 2].min() == 0.0
    hips = b.bone("Hips")
    assert np.allclose(hips.head[:2], 0.0)
    assert np.allclose(b.translation, [0.0, 0.014454, 0.81676], atol=1e-5)  # metres: 8.1676 dm feet below origin
    lo, hi = b.vertices.min(axis=0), b.vertices.max(axis=0)
    for bone in b.bones:
        for p in (bone.head, bone.tail):
            assert np.all(p >= lo - 1e-3) and np.all(p <= hi + 1e-3), bone.name
    # Parents first; 31 bones; the rig's own rolls.
    seen: set[str] = set()
    for bone in b.bones:
        assert bone.parent is None or bone.parent in seen
        seen.add(bone.name)
    assert len(b.bones) == 31 and abs(b.bone("LeftArm").roll - 2.368) < 1e-3
    # Weights: every body vertex weighted, normalised.
    total = np.zeros(len(b.vertices))
    for idx, w in b.weights.values():
        np.add.at(total, idx, w)
        assert np.all(w > 0)
    assert np.abs(total - 1.0).max() < 1e-9
    # Facing -Y with the left at +X: the toes are in front of the ankles.
    assert b.bone("LeftUpLeg").head[0] > 0.05 and b.bone("RightUpLeg").head[0] < -0.05
    assert b.bone("LeftToeBase").tail[1] < b.bone("LeftFoot").head[1] - 0.1
    # A-pose rest: the upper arm points 50 degrees down.
    d = b.bone("LeftArm").tail - b.bone("LeftArm").head
    assert -0.85 < d[2] / np.linalg.norm(d) < -0.65


@needs_makehuman
def test_tpose_rotations() -> None:
    rot = ba.tpose_rotations()
    assert len(rot) == 10 and set(rot) <= {b for b in load_bone_map("makehuman_cmu_mb").bones}
    assert rot["LeftArm"] == pytest.approx((0.0, 0.0, math.radians(25.0)), abs=1e-6)
    for left, right in (("LeftArm", "RightArm"), ("LeftShoulder", "RightShoulder"), ("LHipJoint", "RHipJoint")):
        assert rot[left][2] == pytest.approx(-rot[right][2])


def test_read_pose_refuses_what_it_cannot_apply(tmp_path: Path) -> None:
    p = tmp_path / "pose.json"
    p.write_text(json.dumps({"bone_rotations": {"A": [1.0, 0.0, 0.0, 0.0]}, "bone_translations": {}}))
    with pytest.raises(BodyAssetError, match=r"only XYZ Euler rotations.*\['A'\]"):
        ba.read_pose(p)
    p.write_text(json.dumps({"bone_rotations": {}, "bone_translations": {"root": [0, 0, 1]}}))
    with pytest.raises(BodyAssetError, match="translations are not supported"):
        ba.read_pose(p)


def test_placement_strategies() -> None:
    V = np.array([[0.0, 0, 0], [2, 0, 0], [0, 4, 0], [0, 0, 6]])
    groups = {"joint-x": np.array([0, 1, 2, 3])}
    P = ba.placement_position
    assert np.allclose(P(ba.JointPlacement("CUBE", cube_name="joint-x"), V, groups), [0.5, 1.0, 1.5])
    assert np.allclose(P(ba.JointPlacement("MEAN", vertex_indices=(1, 2)), V, groups), [1.0, 2.0, 0.0])
    assert np.allclose(P(ba.JointPlacement("VERTEX", vertex_indices=(3,), offset=(0, 0, 1)), V, groups), [0, 0, 7])
    assert np.allclose(P(ba.JointPlacement("XYZ", vertex_indices=(1, 2, 3)), V, groups), [2, 4, 6])
    with pytest.raises(BodyAssetError, match="joint-y"):
        P(ba.JointPlacement("CUBE", cube_name="joint-y"), V, groups)


def test_read_rig_orders_and_validates(tmp_path: Path) -> None:
    def bone(parent: str) -> dict[str, Any]:
        end = {"strategy": "VERTEX", "vertex_index": 0, "default_position": [0, 0, 0]}
        return {"head": end, "tail": end, "parent": parent, "roll": 0.5, "use_connect": False}

    p = tmp_path / "rig.json"
    p.write_text(json.dumps({"c": bone("b"), "b": bone("a"), "a": bone(""), "d": bone("a")}))
    assert [b.name for b in ba.read_rig(p)] == ["a", "b", "c", "d"]
    p.write_text(json.dumps({"bones": {"a": bone(""), "b": bone("z")}, "version": 110}))
    with pytest.raises(BodyAssetError, match=r"parent is not in the rig: \['b -> z'\]"):
        ba.read_rig(p)
    p.write_text(json.dumps({"a": bone(""), "b": bone("c"), "c": bone("b")}))
    with pytest.raises(BodyAssetError, match=r"parent cycle: \['b', 'c'\]"):
        ba.read_rig(p)
    p.write_text(json.dumps({"a": {**bone(""), "head": {"strategy": "MAGIC"}}}))
    with pytest.raises(BodyAssetError, match="unknown strategy 'MAGIC'"):
        ba.read_rig(p)


def test_rig_weight_mismatch_lists_the_bones() -> None:
    with pytest.raises(BodyAssetError) as info:
        ba.check_rig_weights(["Hips", "LThumb", "Spine"], ["Hips", "Spine", "Tail", "Ear"])
    assert "rig bones missing from the weights: ['LThumb']" in str(info.value)
    assert "weights naming bones not in the rig: ['Ear', 'Tail']" in str(info.value)


@needs_makehuman
def test_load_makehuman_reports_weight_mismatch(tmp_path: Path) -> None:
    """A data directory whose weights lack a rig bone and name an unknown one (the other files linked)."""
    for key, rel in ba.MAKEHUMAN_FILES.items():
        target = tmp_path / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        if key != "weights":
            os.symlink(data_dir() / rel, target)
    weights = json.loads((data_dir() / ba.MAKEHUMAN_FILES["weights"]).read_text())
    weights["weights"]["Tail"] = weights["weights"].pop("LThumb")
    (tmp_path / ba.MAKEHUMAN_FILES["weights"]).write_text(json.dumps(weights))
    with pytest.raises(BodyAssetError, match=r"missing from the weights: \['LThumb'\].*not in the rig: \['Tail'\]"):
        ba.load_makehuman(tmp_path)


def test_missing_asset_names_the_file_and_the_data_dir(tmp_path: Path) -> None:
    with pytest.raises(MissingAssetError) as info:
        ba.load_makehuman(tmp_path)
    assert "bodies/makehuman/base.obj" in str(info.value) and str(tmp_path) in str(info.value)
    with pytest.raises(FileNotFoundError, match=r"modular_men_Casual\.glb.*" + re.escape(str(tmp_path))):
        asset_path(QUATERNIUS_FILE, tmp_path)


# =========================================================================== Quaternius file (bpy-free)


@needs_quaternius
def test_gltf_skeleton() -> None:
    path = asset_path(QUATERNIUS_FILE)
    doc, binary = read_glb(path)
    assert doc["asset"]["version"] == "2.0" and len(binary) > 100_000 and "animations" not in doc
    skel = read_gltf_skeleton(path)
    assert len(skel.joint_names) == 49 and skel.parents["Root"] is None and skel.parents["Hips"] == "Root"
    assert {"Hips", "Abdomen", "Torso", "Chest", "Neck", "Head", "UpperArm.L", "LowerLeg.R", "Thumb3.L"} \
        <= set(skel.joint_names)
    assert len(skel.end_sites) == 13 and "Foot.L" in skel.end_sites and "Hand.L" not in skel.end_sites
    P = skel.positions
    # Blender axes (Z up), metres: head top about 1.84 m, left at +X, toes in front (-Y) of the ankle.
    assert 1.7 < skel.end_sites["Head"][2] < 1.95
    assert P["UpperArm.L"][0] > 0.1 and P["UpperArm.R"][0] < -0.1
    assert skel.end_sites["Foot.L"][1] < P["Foot.L"][1] - 0.1
    # T-pose rest: the arm chain is horizontal.
    d = P["Hand.L"] - P["UpperArm.L"]
    assert abs(d[2]) / np.linalg.norm(d) < 0.05
    with pytest.raises(BodyAssetError, match="no skin 7"):
        read_gltf_skeleton(path, skin=7)


def test_read_glb_refuses_other_files(tmp_path: Path) -> None:
    p = tmp_path / "x.glb"
    p.write_bytes(b"not a glb file at all")
    with pytest.raises(BodyAssetError, match="not a binary glTF"):
        read_glb(p)


# =========================================================================== Blender (bpy wheel)


def _load_build_script() -> ModuleType:
    return load_script(BUILD_SCRIPT)


@pytest.mark.bpy
@needs_assets
def test_bodies_in_this_bpy() -> None:
    pytest.importorskip("bpy")
    from tests.blender_scripts.bodies_check import assert_body_checks, run_body_checks

    out = run_body_checks()
    assert set(out) == {"makehuman", "quaternius"}
    assert_body_checks(out)


@pytest.mark.bpy
@needs_assets
def test_build_twice_into_a_collection_from_edit_mode() -> None:
    """Names that are taken, a target collection, an armature left in edit mode: nothing stray is left."""
    bpy = pytest.importorskip("bpy")
    from datagen.blender import bodies

    bpy.ops.wm.read_factory_settings(use_empty=True)
    first = bodies.build_body("quaternius")
    coll = bpy.data.collections.new("Bodies")
    bpy.context.scene.collection.children.link(coll)
    bpy.context.view_layer.objects.active = first
    bpy.ops.object.mode_set(mode="EDIT")
    second = bodies.build_body("quaternius", collection=coll)
    mh = bodies.build_makehuman(name="Person", collection=coll)
    assert first.mode == "OBJECT"
    assert second.name == "Quaternius.001" and mh.name == "Person"
    assert {o.name for o in coll.objects} == {second.name, mh.name, "Person_Body",
                                               *(m.name for m in bodies.body_meshes(second))}
    assert all(m.name.startswith("Quaternius.001_Casual_") for m in bodies.body_meshes(second))
    kinds = {o.type for o in bpy.data.objects}
    assert kinds == {"ARMATURE", "MESH"} and len(bpy.data.objects) == 2 * 5 + 2
    assert len(bpy.data.actions) == 0 and [c.name for c in bpy.data.collections] == ["Bodies"]
    assert len(bpy.data.meshes) == 9  # 4 + 4 + 1: no bone-shape or other leftovers
    a = np.array([b.head_local for b in first.data.bones])
    b = np.array([b.head_local for b in second.data.bones])
    assert np.abs(a - b).max() < 1e-6  # reproducible
    bpy.ops.wm.read_factory_settings(use_empty=True)


@pytest.mark.bpy
def test_build_body_errors(tmp_path: Path) -> None:
    bpy = pytest.importorskip("bpy")
    from datagen.blender import bodies

    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert {"mannequin", "makehuman", "quaternius"} <= set(bodies.body_kinds())
    with pytest.raises(ValueError, match=r"unknown body kind 'robot'.*makehuman"):
        bodies.build_body("robot")
    with pytest.raises(MissingAssetError, match=r"base\.obj.*" + re.escape(str(tmp_path))):
        bodies.build_body("makehuman", data_dir=tmp_path)
    with pytest.raises(MissingAssetError, match=r"modular_men_Casual\.glb.*" + re.escape(str(tmp_path))):
        bodies.build_body("quaternius", data_dir=tmp_path)
    assert len(bpy.data.objects) == 0


@pytest.mark.bpy
def test_mannequin_hook() -> None:
    bpy = pytest.importorskip("bpy")
    from datagen.blender import bodies

    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm = bodies.build_body("mannequin")
    assert arm.type == "ARMATURE" and arm[bodies.BODY_PROP] == "mannequin"
    if (BONE_MAP_DIR / "mannequin.json").is_file():
        assert arm[bodies.BONE_MAP_PROP] == "mannequin"
    bpy.ops.wm.read_factory_settings(use_empty=True)


@pytest.mark.bpy
@needs_makehuman
def test_pose_helpers() -> None:
    bpy = pytest.importorskip("bpy")
    from datagen.blender import bodies

    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm = bodies.build_makehuman()
    with pytest.raises(KeyError, match="Tail"):
        bodies.set_pose_rotations(arm, {"Tail": (0, 0, 1)})
    bodies.set_pose_rotations(arm, {"LeftArm": (0.0, 0.0, 0.3)})
    assert arm.pose.bones["LeftArm"].rotation_mode == "XYZ"
    assert tuple(arm.pose.bones["LeftArm"].rotation_euler) == pytest.approx((0.0, 0.0, 0.3))
    rot = bodies.apply_tpose(arm)
    assert rot == ba.tpose_rotations() and tuple(arm.pose.bones["LeftArm"].rotation_euler)[2] == pytest.approx(
        math.radians(25.0))
    bodies.clear_pose(arm)
    assert tuple(arm.pose.bones["LeftArm"].rotation_euler) == pytest.approx((0.0, 0.0, 0.0))
    bpy.ops.wm.read_factory_settings(use_empty=True)


@pytest.mark.bpy
@needs_assets
def test_build_script_writes_blends_that_reopen(tmp_path: Path) -> None:
    bpy = pytest.importorskip("bpy")
    from tests.blender_scripts.bodies_check import assert_body_checks, check_blend

    written = _load_build_script().main(["--out", str(tmp_path / "out")])
    assert [p.name for p in written] == ["makehuman.blend", "quaternius.blend"]
    result: dict[str, Any] = {}
    for path in written:
        result.update(check_blend(str(path)))
    assert set(result) == {"makehuman", "quaternius"}
    assert_body_checks(result)
    bpy.ops.wm.read_factory_settings(use_empty=True)


@pytest.mark.bpy
@needs_makehuman
def test_build_script_cli_with_the_wheel(tmp_path: Path) -> None:
    """``python blend_templates/build_bodies.py --out DIR`` with this environment's bpy wheel."""
    pytest.importorskip("bpy")
    proc = subprocess.run([sys.executable, str(BUILD_SCRIPT), "--out", str(tmp_path), "--kinds", "makehuman"],
                          capture_output=True, text=True, timeout=120, cwd=str(tmp_path), check=False)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert (tmp_path / "makehuman.blend").stat().st_size > 500_000
    bad = subprocess.run([sys.executable, str(BUILD_SCRIPT), "--out", str(tmp_path), "--kinds", "robot"],
                         capture_output=True, text=True, timeout=120, cwd=str(tmp_path), check=False)
    assert bad.returncode != 0 and "unknown body kinds ['robot']" in bad.stderr


# =========================================================================== Blender binary (3.4)


@pytest.mark.blender_binary
@needs_assets
def test_bodies_in_blender_binary(tmp_path: Path) -> None:
    from datagen.core.blender_process import run_blender
    from tests.blender_scripts.bodies_check import assert_body_checks

    out = tmp_path / "bodies.json"
    proc = run_blender(SCRIPTS / "bodies_check.py", ["--out", out], timeout=180)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads(out.read_text())
    assert set(result) == {"makehuman", "quaternius"}
    assert all(r["version"][:2] == [3, 4] for r in result.values())  # the Debian bookworm binary
    assert_body_checks(result)


@pytest.mark.blender_binary
@needs_assets
def test_build_script_in_blender_binary(tmp_path: Path) -> None:
    """``blender -b --python blend_templates/build_bodies.py -- --out DIR``, then reopen the files."""
    from datagen.core.blender_process import run_blender
    from tests.blender_scripts.bodies_check import assert_body_checks

    proc = run_blender(BUILD_SCRIPT, ["--out", tmp_path], timeout=180)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    blends = [tmp_path / "makehuman.blend", tmp_path / "quaternius.blend"]
    assert all(p.is_file() for p in blends)
    out = tmp_path / "blend.json"
    proc = run_blender(SCRIPTS / "bodies_check.py", ["--out", out, "--blend", *blends], timeout=180)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads(out.read_text())
    assert set(result) == {"makehuman", "quaternius"} and all(r["version"][:2] == [3, 4] for r in result.values())
    assert_body_checks(result)
