"""Retarget an imported estimate onto a body template (issue 7 section 3, "onto a body").

An estimate (:mod:`datagen.estimate_file`) holds 3D joints only: 15 HumanEva joints (estimator A),
16 xR-EgoPose joints (estimator B) or the 27 canonical ones. :func:`retarget_estimate` poses a body
(mannequin, MakeHuman, Quaternius: :func:`datagen.blender.bodies.build_body`) so that its skeleton
follows them, with the project's own retargeting (:func:`datagen.retarget.retarget`, the maths every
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
4. **Retarget and pose.** :func:`datagen.retarget.retarget` with an identity source mapping; the result's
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

import itertools
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import bpy
import numpy as np
from mathutils import Quaternion, Vector

from datagen import mocap
from datagen.mocap.skeleton import SourceMapping, Term
from datagen.retarget.rig import BoneMap
from datagen.retarget.transfer import Retargeted, retarget, rotation_between

#: Canonical joints an estimate must have (directly or through its joint set) to drive a body.
REQUIRED_JOINTS = ("head", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist",
                   "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle")
#: Custom property of a posed body: the name of the estimate armature it follows.
SOURCE_PROP = "posesynth_estimate_armature"
#: Fraction along ankle -> toe tip used for a rig's toe base when its rig has no toe bone (Quaternius).
RIG_TOE_FRACTION = 0.7
_EPS = 1e-6


class EstimateRetargetError(ValueError):
    """The estimate cannot drive a body (joints missing, unknown joint names); the message says which."""


# =========================================================================== joint names


def canonical_names_of(names: Sequence[str]) -> dict[str, str]:
    """Estimate joint name -> canonical joint name, for the joints that are one canonical joint.

    Canonical names map to themselves; other names through the first target set
    (``datagen/mocap/skeletons``, e.g. ``humaneva15``, ``xr_egopose16``) that has them all. Joints defined as a
    mean of canonical joints are left out. Raises EstimateRetargetError for names no set knows.
    """
    canon = set(mocap.canonical_joints())
    if all(n in canon for n in names):
        return {n: n for n in names}
    for set_name in mocap.list_mappings("target"):
        target = mocap.load_target(set_name)
        if all(n in target.joint_names for n in names):
            out = {}
            for n in names:
                terms = target.terms[target.joint_names.index(n)]
                if len(terms) == 1:
                    out[n] = terms[0].name
            return out
    unknown = [n for n in names if n not in canon]
    raise EstimateRetargetError(f"joint names {unknown} are neither canonical nor of one target joint set "
                                f"({', '.join(mocap.list_mappings('target'))})")


# =========================================================================== filling (numpy)


def _unit(v: np.ndarray) -> np.ndarray | None:
    n = float(np.linalg.norm(v))
    return None if n < _EPS else v / n


def kabsch(rest: np.ndarray, posed: np.ndarray) -> np.ndarray | None:
    """The rotation R (3x3) minimising sum |R rest_i - posed_i|^2 over vectors (N, 3); None when the rest
    vectors do not span a plane (collinear or zero)."""
    rest, posed = np.asarray(rest, float), np.asarray(posed, float)
    if len(rest) < 2 or np.linalg.matrix_rank(rest, tol=1e-4 * max(1e-9, float(np.abs(rest).max()))) < 2:
        return None
    U, _, Vt = np.linalg.svd(posed.T @ rest)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    return U @ D @ Vt


def _chain_fraction(template: Mapping[str, np.ndarray], chain: Sequence[str], upto: str) -> float:
    """Rest length of ``chain`` from its start to ``upto`` over its whole rest length (0..1)."""
    lengths = [float(np.linalg.norm(template[b] - template[a])) for a, b in itertools.pairwise(chain)]
    total = sum(lengths)
    if total < _EPS:
        return 0.0
    return sum(lengths[:list(chain).index(upto)]) / total


def fill_canonical(known: Mapping[str, np.ndarray], template: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """All canonical joints from the ``known`` ones (name -> (3,) world, metres) by the module's rules.

    ``template``: every canonical joint of the body's rest skeleton (world, metres), the source of the
    lengths and fractions used. Raises EstimateRetargetError naming the required joints that are missing.
    """
    missing = [j for j in REQUIRED_JOINTS if j not in known]
    if missing:
        raise EstimateRetargetError(f"the estimate lacks {', '.join(missing)}: a body needs at least "
                                    f"{', '.join(REQUIRED_JOINTS)}")
    T = {k: np.asarray(v, float) for k, v in template.items()}
    P = {k: np.asarray(v, float) for k, v in known.items()}

    def rest_len(a: str, b: str) -> float:
        return float(np.linalg.norm(T[b] - T[a]))

    if "pelvis" not in P:
        P["pelvis"] = 0.5 * (P["l_hip"] + P["r_hip"])
    if "spine_upper" not in P:
        if "neck" in P:
            chain = ["pelvis", "spine_lower", "spine_mid", "spine_upper", "neck"]
            P["spine_upper"] = P["pelvis"] + _chain_fraction(T, chain, "spine_upper") * (P["neck"] - P["pelvis"])
        else:
            P["spine_upper"] = 0.5 * (P["l_shoulder"] + P["r_shoulder"])
    chain = ["pelvis", "spine_lower", "spine_mid", "spine_upper"]
    for j in ("spine_lower", "spine_mid"):
        if j not in P:
            P[j] = P["pelvis"] + _chain_fraction(T, chain, j) * (P["spine_upper"] - P["pelvis"])
    if "neck" not in P:
        P["neck"] = P["spine_upper"] + _chain_fraction(T, ["spine_upper", "neck", "head"], "neck") * (
            P["head"] - P["spine_upper"])
    if "head_top" not in P:
        d = _unit(P["head"] - P["neck"])
        if d is None:
            d = _unit(P["head"] - P["spine_upper"])
        P["head_top"] = P["head"] + rest_len("head", "head_top") * (d if d is not None else np.array([0, 0, 1.0]))
    for s in "lr":
        if f"{s}_clavicle" not in P:
            t = _chain_fraction(T, ["spine_upper", f"{s}_clavicle", f"{s}_shoulder"], f"{s}_clavicle")
            P[f"{s}_clavicle"] = P["spine_upper"] + t * (P[f"{s}_shoulder"] - P["spine_upper"])
        if f"{s}_hand_tip" not in P:
            d = _unit(P[f"{s}_wrist"] - P[f"{s}_elbow"])
            P[f"{s}_hand_tip"] = P[f"{s}_wrist"] + rest_len(f"{s}_wrist", f"{s}_hand_tip") * (
                d if d is not None else np.zeros(3))
    # the pelvis rotation (rest -> posed), for the feet
    keys = ["l_hip", "r_hip", "spine_upper"]
    R_pelvis = kabsch(np.array([T[k] - T["pelvis"] for k in keys]), np.array([P[k] - P["pelvis"] for k in keys]))
    R_pelvis = np.eye(3) if R_pelvis is None else R_pelvis
    for s in "lr":
        ankle, knee = f"{s}_ankle", f"{s}_knee"
        shin_rest = R_pelvis @ (T[ankle] - T[knee])
        shin_now = P[ankle] - P[knee]
        ok = np.linalg.norm(shin_rest) > _EPS and np.linalg.norm(shin_now) > _EPS
        R_foot = (rotation_between(shin_rest, shin_now) if ok else np.eye(3)) @ R_pelvis
        if f"{s}_toe" not in P:
            P[f"{s}_toe"] = P[ankle] + R_foot @ (T[f"{s}_toe"] - T[ankle])
            if f"{s}_toe_tip" not in P:
                P[f"{s}_toe_tip"] = P[ankle] + R_foot @ (T[f"{s}_toe_tip"] - T[ankle])
        if f"{s}_toe_tip" not in P:
            d = _unit(P[f"{s}_toe"] - P[ankle])
            P[f"{s}_toe_tip"] = P[f"{s}_toe"] + rest_len(f"{s}_toe", f"{s}_toe_tip") * (
                d if d is not None else np.zeros(3))
    return {n: P[n] for n in mocap.canonical_joints()}


# =========================================================================== one-pose Motion (numpy)


def _rotations(P: np.ndarray, rest: np.ndarray, parents: Sequence[int]) -> np.ndarray:
    """World rotations (J, 3, 3) relative to rest that carry ``rest`` (J, 3) into ``P`` (J, 3); see step 3."""
    J = len(parents)
    children = [[c for c in range(J) if parents[c] == j] for j in range(J)]
    G = np.zeros((J, 3, 3))
    for j in range(J):
        Gp = G[parents[j]] if parents[j] >= 0 else np.eye(3)
        kids = children[j]
        R = None
        for group in (kids, kids + [g for c in kids for g in children[c]]):
            if len(group) >= 2:
                R = kabsch(rest[group] - rest[j], P[group] - P[j])
                if R is not None:
                    break
        if R is None:
            R = Gp
            for c in kids:  # a minimal swing from the parent's rotation along the first usable child
                r, v = Gp @ (rest[c] - rest[j]), P[c] - P[j]
                if np.linalg.norm(r) > _EPS and np.linalg.norm(v) > _EPS:
                    R = rotation_between(r, v) @ Gp
                    break
        G[j] = R
    return G


def pose_motion(names: Sequence[str], posed: np.ndarray, rest: np.ndarray, parents: Sequence[int],
                frames: int = 2, fps: float = 30.0, source: str = "estimate") -> mocap.Motion:
    """A Motion of ``frames`` identical frames over the skeleton (names, parents) at rest ``rest`` (J, 3)
    whose forward kinematics give exactly ``posed`` (J, 3) (world, metres); rotations as in step 3."""
    posed, rest = np.asarray(posed, float), np.asarray(rest, float)
    parents = [int(p) for p in parents]
    J = len(names)
    G = _rotations(posed, rest, parents)
    L = np.zeros((J, 3, 3))
    Tr = np.zeros((J, 3))
    offsets = np.zeros((J, 3))
    for j, p in enumerate(parents):
        if p < 0:
            L[j], Tr[j], offsets[j] = G[j], posed[j], rest[j]
        else:
            L[j] = G[p].T @ G[j]
            Tr[j] = G[p].T @ (posed[j] - posed[p])
            offsets[j] = rest[j] - rest[p]
    return mocap.Motion(joint_names=list(names), parents=np.array(parents), offsets=offsets,
                        local_rotations=np.repeat(L[None], frames, axis=0),
                        translations=np.repeat(Tr[None], frames, axis=0), fps=fps, source=source, scale=1.0,
                        format="estimate")


def identity_mapping(names: Sequence[str]) -> SourceMapping:
    """The source mapping that reads each canonical joint from the motion joint of the same name."""
    return SourceMapping(name="canonical_identity", path=Path("<canonical identity>"),
                         description="each canonical joint is the motion joint of the same name",
                         joints={n: [Term(1.0, "joint", n)] for n in names}, skeleton=tuple(names))


# =========================================================================== Blender


def rest_template(body: bpy.types.Object) -> dict[str, np.ndarray]:
    """Every canonical joint of ``body``'s rest skeleton (world, metres): its bone map's joints, plus
    ``neck`` (midway between ``spine_upper`` and ``head``) and toes (:data:`RIG_TOE_FRACTION` along ankle ->
    toe tip) where the rig has none."""
    from datagen.blender.retarget import read_rig

    rig = read_rig(body)
    bone_map = BoneMap.load(str(body.get("posesynth_bone_map") or body.get("posesynth_body")))
    names, C = bone_map.positions(rig, rig.world_heads, rig.world_tails)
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
    bone_map = BoneMap.load(str(body.get("posesynth_bone_map") or body.get("posesynth_body")))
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
    "REQUIRED_JOINTS",
    "SOURCE_PROP",
    "EstimateRetargetError",
    "body_canonical_joints",
    "canonical_names_of",
    "estimate_world_joints",
    "fill_canonical",
    "identity_mapping",
    "import_estimate_onto_body",
    "joint_errors",
    "kabsch",
    "pose_motion",
    "rest_template",
    "retarget_estimate",
    "segment_angles",
]
