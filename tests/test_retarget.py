"""Retargeting: maths (bpy-free), bake + Blender's own evaluation (bpy), thresholds of the issue."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from datagen.bodies import body_model
from datagen.bodies.bone_map import BoneMapError, load_bone_map
from datagen.retarget.quality import check_quality, quality
from datagen.retarget.rig import RetargetError, TargetRig
from datagen.retarget.transfer import check_bone_map, matrices_to_quaternions, retarget, rotation_between
from tests.retarget_checks import SHORT_CLIPS, assert_report, short_motion


def rig_from_body_model() -> TargetRig:
    """The mannequin's rest rig without Blender: bone frames with Y along each bone."""
    body = body_model.make_body_model()
    heads, tails = body.joints, body.tails
    rots = []
    for h, t in zip(heads, tails, strict=True):
        y = (t - h) / np.linalg.norm(t - h)
        x = np.cross(y, [0.0, 0.0, 1.0]) if abs(y[2]) < 0.9 else np.cross(y, [0.0, 1.0, 0.0])
        x /= np.linalg.norm(x)
        rots.append(np.stack([x, y, np.cross(x, y)], axis=1))
    return TargetRig("bodymodel", list(body.joint_names), list(body.parents), np.array(rots), heads, tails)


def test_rotation_between() -> None:
    rng = np.random.default_rng(0)
    u, v = rng.normal(size=(200, 3)), rng.normal(size=(200, 3))
    u[0], v[0] = [0, 0, 1], [0, 0, -1]  # antiparallel
    u[1], v[1] = [1, 0, 0], [1, 0, 0]  # equal
    R = rotation_between(u, v)
    un, vn = u / np.linalg.norm(u, axis=1, keepdims=True), v / np.linalg.norm(v, axis=1, keepdims=True)
    assert np.abs(np.einsum("nij,nj->ni", R, un) - vn).max() < 1e-12
    assert np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)).max() < 1e-12
    assert np.allclose(np.linalg.det(R), 1.0)
    # minimal: the rotation axis is perpendicular to both vectors
    w = np.cross(un[2:], vn[2:])
    assert np.abs(np.einsum("nij,nj->ni", R[2:], w) - w).max() < 1e-10


def test_quaternions_are_continuous() -> None:
    angles = np.linspace(0, 4 * np.pi, 200)
    R = np.zeros((200, 1, 3, 3))
    R[:, 0] = [[[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]] for a in angles]
    q = matrices_to_quaternions(R)
    assert np.all(np.sum(q[1:, 0] * q[:-1, 0], axis=-1) > 0)


@pytest.mark.parametrize(("rel", "start", "count"), SHORT_CLIPS, ids=[Path(c[0]).stem for c in SHORT_CLIPS])
def test_retarget_maths_meets_thresholds(rel: str, start: int, count: int) -> None:
    result = retarget(short_motion(rel, start, count), rig_from_body_model(), load_bone_map("mannequin"))
    report = quality(result)
    assert not check_quality(report), check_quality(report)
    # the rig keeps its own bone lengths
    lengths = np.linalg.norm(result.world_tails - result.world_heads, axis=-1)
    rig = result.rig
    assert np.abs(lengths - np.linalg.norm(rig.tails - rig.heads, axis=1)).max() < 1e-9
    assert 0.8 < result.scale_ratio < 1.25


def test_rest_pose_difference_is_absorbed(monkeypatch: pytest.MonkeyPatch) -> None:
    """CMU rests splay the legs 20 degrees; the rig's legs hang straight: thighs still match exactly
    (with the foot-contact IK off, which otherwise bends the legs a few degrees in contacts)."""
    import datagen.retarget.transfer

    monkeypatch.setattr(datagen.retarget.transfer, "IK_MAX_TURN_RAD", 0.0)
    result = retarget(short_motion("mocap/cmu_bvh_mb/02_01.bvh", 1, 30), rig_from_body_model(),
                      load_bone_map("mannequin"))
    assert quality(result)["segments"]["thigh"]["max_deg"] < 1e-4


def test_bad_inputs_have_clear_errors(tmp_path: Path) -> None:
    rig = rig_from_body_model()
    bm = load_bone_map("mannequin")
    with pytest.raises(RetargetError, match="1 frame"):
        retarget(short_motion("mocap/cmu_bvh_mb/02_01.bvh", 0, 1), rig, bm)
    # a rig missing mapped bones: all of them listed
    data = json.loads(load_bone_map("mannequin").path.read_text())
    data["bones"]["Shin_L"] = data["bones"].pop("LeftLeg")
    data["bones"]["Thigh_L"] = data["bones"].pop("LeftUpLeg")
    renamed = tmp_path / "renamed.json"
    renamed.write_text(json.dumps(data))
    with pytest.raises(RetargetError, match=r"lacks bones.*Shin_L, Thigh_L"):
        check_bone_map(load_bone_map(renamed), rig)
    data["bones"]["Thigh_L"] = {"head": "l_hip", "tail": "l_kne"}
    renamed.write_text(json.dumps(data))
    with pytest.raises(BoneMapError, match=r"unknown canonical joint.*l_kne"):
        load_bone_map(renamed)
    with pytest.raises(BoneMapError, match=r"bone map file .*nope\.json not found"):
        load_bone_map(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{"bones": {}}')
    with pytest.raises(BoneMapError, match="'bones' must be a non-empty object"):
        load_bone_map(bad)
    with pytest.raises(RetargetError, match=r"zero-length bones.*Hips"):
        TargetRig("r", ["Hips"], [-1], np.eye(3)[None], np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(RetargetError, match="duplicate bone names"):
        TargetRig("r", ["A", "A"], [-1, 0], np.stack([np.eye(3)] * 2), np.zeros((2, 3)), np.ones((2, 3)))


@pytest.mark.bpy
@pytest.mark.parametrize(("rel", "start", "count"), SHORT_CLIPS[:4], ids=[Path(c[0]).stem for c in SHORT_CLIPS[:4]])
def test_bake_on_this_blender_meets_thresholds(rel: str, start: int, count: int) -> None:
    pytest.importorskip("bpy")
    from tests.retarget_checks import retarget_and_measure

    assert_report(retarget_and_measure("mannequin", rel, start, count))


@pytest.mark.bpy
@pytest.mark.parametrize("body", ["makehuman", "quaternius"])
@pytest.mark.parametrize(("rel", "start", "count"), [SHORT_CLIPS[1], SHORT_CLIPS[4]],
                         ids=[Path(SHORT_CLIPS[1][0]).stem, Path(SHORT_CLIPS[4][0]).stem])
def test_asset_bodies_meet_thresholds(body: str, rel: str, start: int, count: int) -> None:
    pytest.importorskip("bpy")
    from tests.retarget_checks import retarget_and_measure

    assert_report(retarget_and_measure(body, rel, start, count))



def test_foot_contact_correction_reduces_skating(monkeypatch: pytest.MonkeyPatch) -> None:
    import datagen.retarget.transfer

    motion = short_motion("mocap/cmu_asfamc/49_08_cartwheel.amc", 0, 575)
    rig, bm = rig_from_body_model(), load_bone_map("mannequin")
    with_ik = quality(retarget(motion, rig, bm))["foot_skating_ratio"]
    monkeypatch.setattr(datagen.retarget.transfer, "IK_MAX_TURN_RAD", 0.0)
    monkeypatch.setattr(datagen.retarget.transfer, "_contact_offset", lambda C, *a: np.zeros((len(C), 2)))
    plain = quality(retarget(motion, rig, bm))["foot_skating_ratio"]
    assert with_ik < plain - 0.05 and with_ik < 1.1, (with_ik, plain)
