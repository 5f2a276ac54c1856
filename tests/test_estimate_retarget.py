"""An imported estimate retargeted onto a body template (datagen.blender.estimate_retarget).

Oracle: a mannequin driven by a real CMU clip (the retarget of tests/test_addon.py's short clip), posed
at one frame; its canonical joints, seen through a pinhole camera and reduced to an estimator's joint set
(HumanEva 15, xR-EgoPose 16, or all 27), make the estimate. Retargeting that estimate onto a *new*
mannequin must put the new body's corresponding joints on the estimate's (the same proportions: only the
filled-in joints' rules can make a difference), and onto MakeHuman (other proportions) must make every
limb bone point along the estimate's segment, with the pelvis exactly on the estimate's.
Measured (bpy 5.0.1 and 4.2): mannequin, worst joint 5.2 mm (humaneva15, the head: the spine is filled
in as a straight line), 4.6 mm (xr_egopose16), 0.00 mm (canonical); MakeHuman, limb directions within
0.02 degrees.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from datagen import mocap

pytestmark = pytest.mark.bpy

#: Worst corresponding joint (metres), mannequin onto mannequin, per joint set (measured 5.2, 4.6, 0.0 mm).
JOINT_BOUND_M = {"humaneva15": 0.01, "xr_egopose16": 0.01, "canonical": 1e-4}
#: Limb bones on a body of other proportions (degrees; measured 0.02).
LIMB_ANGLE_DEG = 0.5
LIMBS = ("l_shoulder->l_elbow", "l_elbow->l_wrist", "r_shoulder->r_elbow", "r_elbow->r_wrist",
         "l_hip->l_knee", "l_knee->l_ankle", "r_hip->r_knee", "r_knee->r_ankle")


@pytest.fixture(scope="module")
def truth(tmp_path_factory: pytest.TempPathFactory) -> SimpleNamespace:
    bpy = pytest.importorskip("bpy")
    from datagen.blender import addon_actions
    from datagen.blender.estimate_retarget import body_canonical_joints
    from datagen.core.cameras import Pinhole
    from datagen.core.geometry import look_at_world_to_camera
    from tests.test_addon import short_clip

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    clip = short_clip(tmp_path_factory.mktemp("clip") / "clip.bvh", 30)
    body = addon_actions.retarget_mocap(scene, clip, "mannequin")
    scene.frame_set(20)
    joints = body_canonical_joints(body)
    names = mocap.canonical_joints()
    world = np.array([joints[n] for n in names])
    T = look_at_world_to_camera(joints["pelvis"] + np.array([0.8, -3.5, 0.3]), joints["pelvis"])
    camera = dict(Pinhole(fx=300.0, fy=300.0, cx=127.5, cy=127.5, width=256, height=256).to_dict(),
                  world_to_camera=T.tolist())
    return SimpleNamespace(bpy=bpy, scene=scene, names=names, world=world, T=T, camera=camera)


def _estimate(truth: SimpleNamespace, joint_set: str) -> dict:
    from datagen.core.geometry import transform_points

    if joint_set == "canonical":
        names, world = truth.names, truth.world
    else:
        names, world = mocap.load_target(joint_set).apply(truth.world, truth.names)
    return {"estimator": "test", "image": None, "joint_names": list(names), "joints_2d": None,
            "joints_3d_cam": transform_points(truth.T, world).tolist(), "camera": truth.camera, "scores": None}


@pytest.mark.parametrize("joint_set", ["humaneva15", "xr_egopose16", "canonical"])
def test_mannequin_follows_an_estimate_of_a_mannequin(truth: SimpleNamespace, joint_set: str) -> None:
    from datagen.blender.estimate_import import import_estimate
    from datagen.blender.estimate_retarget import SOURCE_PROP, body_canonical_joints, joint_errors, retarget_estimate

    est = _estimate(truth, joint_set)
    arm = import_estimate(est, truth.scene, configure_render=False)
    before = np.array([np.array(b.tail_local) for b in arm.data.bones])
    body = retarget_estimate(arm, "mannequin")
    assert body is not arm and body.type == "ARMATURE" and body[SOURCE_PROP] == arm.name
    assert body.animation_data is None or body.animation_data.action is None  # a pose, no action
    # the oracle: the first mannequin's joints themselves (not the estimate armature we built)
    posed = body_canonical_joints(body)
    want = dict(zip(truth.names, truth.world, strict=True))
    ts = None if joint_set == "canonical" else mocap.load_target(joint_set)
    for name in est["joint_names"]:
        canon = name if ts is None else ts.terms[ts.joint_names.index(name)][0].name
        err = float(np.linalg.norm(posed[canon] - want[canon]))
        assert err < JOINT_BOUND_M[joint_set], (name, err)
    errors = joint_errors(arm, body)
    assert len(errors) == len(est["joint_names"])
    print(joint_set, f"worst joint {1000 * max(errors.values()):.2f} mm ({max(errors, key=errors.get)})")
    # the estimate armature is left as imported
    np.testing.assert_array_equal(before, np.array([np.array(b.tail_local) for b in arm.data.bones]))
    # the pose survives a frame change (no action drives the new body)
    truth.scene.frame_set(5)
    assert max(joint_errors(arm, body).values()) == pytest.approx(max(errors.values()), abs=1e-6)
    truth.scene.frame_set(20)


def test_other_proportions_keep_the_limb_directions(truth: SimpleNamespace) -> None:
    from datagen.blender.estimate_import import import_estimate
    from datagen.blender.estimate_retarget import joint_errors, retarget_estimate, segment_angles

    arm = import_estimate(_estimate(truth, "humaneva15"), truth.scene, configure_render=False)
    body = retarget_estimate(arm, "makehuman")
    angles = segment_angles(arm, body)
    for limb in LIMBS:
        assert angles[limb] < LIMB_ANGLE_DEG, (limb, angles[limb])
    errors = joint_errors(arm, body)
    assert errors["pelvis"] < 1e-4
    print("makehuman: limbs within", f"{max(angles[k] for k in LIMBS):.3f} deg;",
          f"worst joint {1000 * max(errors.values()):.0f} mm (proportions)")


def test_errors_name_what_is_missing(truth: SimpleNamespace) -> None:
    from datagen.blender.estimate_import import import_estimate
    from datagen.blender.estimate_retarget import retarget_estimate
    from datagen.retarget.estimate import EstimateRetargetError

    est = _estimate(truth, "humaneva15")
    keep = [i for i, n in enumerate(est["joint_names"]) if n not in ("l_knee", "r_wrist")]
    est = dict(est, joint_names=[est["joint_names"][i] for i in keep],
               joints_3d_cam=[est["joints_3d_cam"][i] for i in keep])
    arm = import_estimate(est, truth.scene, configure_render=False)
    with pytest.raises(EstimateRetargetError, match=r"lacks r_wrist, l_knee"):
        retarget_estimate(arm, "mannequin")
    with pytest.raises(EstimateRetargetError, match="not an imported PoseSynth estimate"):
        retarget_estimate(arm.parent, "mannequin")


def test_saved_file_keeps_the_pose(truth: SimpleNamespace, tmp_path: Path) -> None:
    """The body's pose is pose-bone data: it is in a saved .blend and comes back when opened."""
    from datagen.blender.estimate_import import import_estimate
    from datagen.blender.estimate_retarget import joint_errors, retarget_estimate

    bpy = truth.bpy
    arm = import_estimate(_estimate(truth, "xr_egopose16"), truth.scene, name="saved estimate",
                          configure_render=False)
    body = retarget_estimate(arm, "mannequin")
    errors = joint_errors(arm, body)
    path = tmp_path / "pose.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    scene_name, body_name = truth.scene.name, body.name
    bpy.ops.wm.open_mainfile(filepath=str(path))
    arm, body = bpy.data.objects["saved estimate"], bpy.data.objects[body_name]
    assert max(joint_errors(arm, body).values()) == pytest.approx(max(errors.values()), abs=1e-5)
    truth.scene = bpy.data.scenes[scene_name]
