"""Retarget an imported estimate onto a body template (issue 7 section 3, "onto a body").

An estimate (:mod:`datagen.dataset.estimate_file`) holds 3D joints only: 15 HumanEva joints (estimator A),
16 xR-EgoPose joints (estimator B) or the 27 canonical ones. :func:`retarget_estimate` poses a body
(mannequin, MakeHuman, Quaternius: :func:`datagen.blender.bodies.build_body`) so that its skeleton
follows them, with the project's own retargeting (:func:`datagen.retarget.transfer.retarget`, the maths every
mocap clip goes through):

1. **World joints.** The estimate armature's joints (:func:`datagen.blender.estimate_import.armature_joints`:
   bone tails, through the estimate's camera object) in the Blender world, metres, Z up.
2. **Canonical joints.** Estimate names map to canonical ones through the target set they come from
   (``datagen/mocap/skeletons/*.json``: ``thorax`` = ``spine_upper``, ``Neck`` = ``neck``, ...). The missing
   canonical joints are filled by :func:`fill_canonical` from the body's own rest skeleton (lengths
   and fractions, metres):

   * ``pelvis``: the midpoint of the hips (its canonical definition);
   * ``spine_upper`` (no ``thorax``): on the line pelvis -> ``neck`` at the body's rest chain fraction;
   * ``spine_lower``, ``spine_mid``: on the line pelvis -> ``spine_upper`` at the rest chain fractions;
   * ``neck`` (no ``Neck``): on the line ``spine_upper`` -> ``head`` at the rest fraction;
   * clavicles: on the line ``spine_upper`` -> shoulder at the rest fraction;
   * ``head_top``, hand tips: the last bone (neck -> head, elbow -> wrist) extended by the rest length;
   * toes (no ``ToeBase``): the foot keeps its rest angle to the shin (the rest foot vector turned by the
     pelvis rotation, then by the minimal rotation of the shin); toe tips: along ankle -> toe by the
     rest length.

   ``pelvis, hips, knees, ankles, shoulders, elbows, wrists, head`` must be in the estimate (both
   estimators have them).
3. **A one-pose Motion.** :func:`pose_motion` builds a :class:`datagen.mocap.Motion` over the
   canonical skeleton whose rest is the body's rest skeleton (so the rest poses already agree and the
   leg-length scale is 1) and whose two identical frames reproduce the filled joints exactly by forward
   kinematics (per-frame translations). Each joint's rotation is the least-squares (Kabsch) rotation of
   its children's (and, when those are collinear, grandchildren's) rest offsets onto the posed ones, or
   the minimal swing from its parent's rotation: that gives the twist; the retarget's per-bone swing makes
   every mapped bone point exactly along its estimate segment whatever the twist.
4. **Retarget and pose.** :func:`datagen.retarget.transfer.retarget` with an identity source mapping; the result's
   first frame is written as the body's pose (quaternion pose-bone rotations, the root bone's location; no
   action, so the scene's frame range and the other animations are left alone). Then the body object is
   translated so that its pelvis is exactly at the estimate's pelvis (the retarget's foot-contact shift
   is meant for clips, not for a single pose).

So the body's bones point along the estimate's segments and its joints match the estimate's up to the
difference in proportions (bone lengths) between the estimated person and the body. Measured with a
mannequin posed from an estimate of a mannequin (``tests/test_estimate_retarget.py``): every corresponding
joint within a few millimetres; on MakeHuman (other proportions) the segment directions agree within a
degree and the joints within the proportion differences.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import bpy
import numpy as np
from mathutils import Quaternion, Vector

from datagen import mocap
from datagen.bodies.bone_map import bone_map_name, load_bone_map
from datagen.retarget.estimate import (
    RIG_TOE_FRACTION,
    EstimateRetargetError,
    _unit,
    canonical_names_of,
    fill_canonical,
    identity_mapping,
    pose_motion,
)
from datagen.retarget.transfer import Retargeted, retarget

#: Custom property of a posed body: the name of the estimate armature it follows.
SOURCE_PROP = "posesynth_estimate_armature"


# =========================================================================== Blender


def rest_template(body: bpy.types.Object) -> dict[str, np.ndarray]:
    """Every canonical joint of ``body``'s rest skeleton (world, metres): its bone map's joints, plus
    ``neck`` (midway between ``spine_upper`` and ``head``) and toes (:data:`RIG_TOE_FRACTION` along ankle ->
    toe tip) where the rig has none."""
    from datagen.blender.retarget import read_rig

    rig = read_rig(body)
    bone_map = load_bone_map(str(bone_map_name(body)))
    names, C = bone_map.positions(rig.bone_names, rig.world_heads, rig.world_tails)
    T = dict(zip(names, C, strict=True))
    if "neck" not in T:
        T["neck"] = 0.5 * (T["spine_upper"] + T["head"])
    for s in "lr":
        if f"{s}_toe" not in T:
            T[f"{s}_toe"] = T[f"{s}_ankle"] + RIG_TOE_FRACTION * (T[f"{s}_toe_tip"] - T[f"{s}_ankle"])
    missing = [n for n in mocap.canonical_joints() if n not in T]
    if missing:
        raise EstimateRetargetError(f"body {body.name!r}: its bone map gives no {', '.join(missing)}")
    return T


def estimate_world_joints(estimate: bpy.types.Object) -> dict[str, np.ndarray]:
    """Canonical joint -> world position (metres) of an imported estimate armature (its bone tails)."""
    from datagen.blender.estimate_import import ESTIMATE_PROP, armature_joints

    if estimate is None or estimate.type != "ARMATURE" or ESTIMATE_PROP not in estimate:
        raise EstimateRetargetError(f"{getattr(estimate, 'name', estimate)!r} is not an imported PoseSynth estimate")
    bpy.context.view_layer.update()
    names, world = armature_joints(estimate, world=True)
    to_canon = canonical_names_of(names)
    return {to_canon[n]: world[i] for i, n in enumerate(names) if n in to_canon}


def _set_pose(body: bpy.types.Object, result: Retargeted, frame: int = 0) -> None:
    quats = result.quaternions()[frame]
    root = result.bone_map.root
    for pb in body.pose.bones:
        pb.location = (0.0, 0.0, 0.0)
        pb.scale = (1.0, 1.0, 1.0)
    for b, name in enumerate(result.rig.bone_names):
        pb = body.pose.bones[name]
        pb.rotation_mode = "QUATERNION"
        pb.rotation_quaternion = Quaternion(tuple(float(x) for x in quats[b]))
        if name == root:
            pb.location = Vector(tuple(float(x) for x in result.root_location[frame]))


def body_canonical_joints(body: bpy.types.Object) -> dict[str, np.ndarray]:
    """Canonical joint -> world position (metres) of a PoseSynth body as posed now."""
    from datagen.blender.addon_actions import body_joints

    bpy.context.view_layer.update()
    names, J = body_joints(body)
    return dict(zip(names, J, strict=True))


def retarget_estimate(estimate: bpy.types.Object, body: str | bpy.types.Object = "mannequin",
                      scene: bpy.types.Scene | None = None, data_dir: str | Path | None = None,
                      name: str | None = None) -> bpy.types.Object:
    """Pose a body so that it follows an imported estimate armature (see the module docstring).

    Args:
        estimate: an armature made by :func:`datagen.blender.estimate_import.import_estimate`.
        body: a body kind (``"mannequin"``, ``"makehuman"``, ``"quaternius"``; a new body is built) or an
            existing PoseSynth body armature without an action (its pose is overwritten).
        scene: where a new body is linked (default: the context's scene).
        data_dir: the data directory for asset bodies.
        name: the new body's object name (default ``"<estimate name> body"``).

    Returns:
        The body armature, posed (no action), its object translated so that its pelvis is the estimate's;
        custom property ``posesynth_estimate_armature`` = the estimate armature's name.
    """
    from datagen.blender.bodies import build_body, clear_pose
    from datagen.blender.retarget import read_rig

    known = estimate_world_joints(estimate)
    scene = scene or bpy.context.scene
    if isinstance(body, str):
        body = build_body(body, data_dir=data_dir or None, name=name or f"{estimate.name} body",
                          collection=scene.collection)
    elif body.animation_data is not None and body.animation_data.action is not None:
        raise EstimateRetargetError(f"body {body.name!r} has an action ({body.animation_data.action.name}); "
                                    "an estimate poses a body without one")
    clear_pose(body)  # the rest skeleton is read from bone rest matrices; start the pose from rest too
    bpy.context.view_layer.update()
    template = rest_template(body)
    names = mocap.canonical_joints()
    parents = mocap.canonical_parents()
    filled = fill_canonical(known, template)
    motion = pose_motion(names, np.array([filled[n] for n in names]), np.array([template[n] for n in names]),
                         parents, source=f"estimate {estimate.name}")
    bone_map = load_bone_map(str(bone_map_name(body)))
    result = retarget(motion, read_rig(body), bone_map, identity_mapping(names))
    _set_pose(body, result)
    posed = body_canonical_joints(body)
    body.location = body.location + Vector(tuple(float(x) for x in filled["pelvis"] - posed["pelvis"]))
    bpy.context.view_layer.update()
    body[SOURCE_PROP] = estimate.name
    body["posesynth_estimate_fill"] = json.dumps(sorted(set(names) - set(known)))
    return body


def joint_errors(estimate: bpy.types.Object, body: bpy.types.Object) -> dict[str, float]:
    """Distance (metres) between each estimate joint that is a canonical joint of the body and that
    joint on the posed body."""
    known = estimate_world_joints(estimate)
    posed = body_canonical_joints(body)
    return {n: float(np.linalg.norm(posed[n] - p)) for n, p in known.items() if n in posed}


def import_estimate_onto_body(source: str | Path | Mapping[str, Any], scene: bpy.types.Scene | None = None,
                              body: str = "mannequin", data_dir: str | Path | None = None,
                              **import_kwargs: Any) -> tuple[bpy.types.Object, bpy.types.Object]:
    """:func:`datagen.blender.estimate_import.import_estimate` then :func:`retarget_estimate`; returns
    (estimate armature, posed body)."""
    from datagen.blender.estimate_import import import_estimate

    arm = import_estimate(source, scene, **import_kwargs)
    return arm, retarget_estimate(arm, body, scene, data_dir)




def segment_angles(estimate: bpy.types.Object, body: bpy.types.Object) -> dict[str, float]:
    """Angle (degrees) between each estimate bone (parent joint -> joint, both canonical joints of the
    body) and the same segment on the posed body, keyed ``"parent->joint"`` (estimate names)."""
    from datagen.blender.estimate_import import ESTIMATE_PROP

    est = json.loads(estimate[ESTIMATE_PROP])
    names, parents = est["joint_names"], est["parents"]
    to_canon = canonical_names_of(names)
    known = estimate_world_joints(estimate)
    posed = body_canonical_joints(body)
    out = {}
    for j, p in enumerate(parents):
        if p < 0 or names[j] not in to_canon or names[p] not in to_canon:
            continue
        a, b = to_canon[names[p]], to_canon[names[j]]
        if a not in posed or b not in posed:
            continue
        u, v = _unit(known[b] - known[a]), _unit(posed[b] - posed[a])
        if u is not None and v is not None:
            out[f"{names[p]}->{names[j]}"] = float(np.degrees(np.arccos(np.clip(u @ v, -1.0, 1.0))))
    return out

__all__ = [
    "SOURCE_PROP",
    "body_canonical_joints",
    "estimate_world_joints",
    "import_estimate_onto_body",
    "joint_errors",
    "rest_template",
    "retarget_estimate",
    "segment_angles",
]
