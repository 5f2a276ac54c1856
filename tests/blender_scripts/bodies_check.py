"""Checks of the asset bodies (MakeHuman, Quaternius) that run inside any Blender (bpy wheel or the binary).

``run_body_checks()`` builds the bodies and returns measured values;
``assert_body_checks()`` holds every Blender version to the same expectations.
The pytest bpy tests call both in-process; the Blender-binary tests run this
file::

    blender -b --python tests/blender_scripts/bodies_check.py -- --out FILE.json [--kinds makehuman quaternius]
    blender -b --python tests/blender_scripts/bodies_check.py -- --out FILE.json --blend FILE.blend [...]

The second form opens ``.blend`` files written by ``blend_templates/build_bodies.py``
and measures the bodies they hold (``check_blend``), without building anything.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

#: Body kinds built from asset files.
KINDS = ("makehuman", "quaternius")

#: Height range of an adult body, metres.
HEIGHT_RANGE = (1.5, 2.0)


def _coords(mesh: Any) -> Any:
    import numpy as np

    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def _matrix_dev(m: Any) -> float:
    return max(abs(m[i][j] - (1.0 if i == j else 0.0)) for i in range(4) for j in range(4))


def _subtree(arm: Any, bone: str | None) -> set[str]:
    if bone is None:
        return set()
    b = arm.bones[bone]
    return {b.name, *(c.name for c in b.children_recursive)}


def _evaluated_coords(mesh_obj: Any) -> Any:
    import bpy

    bpy.context.view_layer.update()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    ev = mesh_obj.evaluated_get(depsgraph)
    me = ev.to_mesh()
    try:
        return _coords(me)
    finally:
        ev.to_mesh_clear()


def measure_body(arm_obj: Any, data_dir: str | None = None) -> dict[str, Any]:
    """Measure a built body (armature object): frames, size, bones, weights, facing, posing, T-pose."""
    import bpy
    import numpy as np
    from mathutils import Quaternion

    from datagen.blender import bodies, compat
    from datagen.bodies import makehuman as ba
    from datagen.bodies.assets import asset_path
    from datagen.bodies.gltf import QUATERNIUS_FILE, read_gltf_skeleton

    arm = arm_obj.data
    out: dict[str, Any] = {"name": arm_obj.name, "version": list(compat.BLENDER_VERSION)}
    out["props"] = {k: arm_obj.get(k) for k in (bodies.BODY_PROP, bodies.BONE_MAP_PROP, "posesynth_height")}
    bone_map = bodies.bone_map_of(arm_obj)
    bone_names = [b.name for b in arm.bones]
    out["num_bones"] = len(bone_names)
    out["bone_map_missing"] = [b for b in bone_names if b not in bone_map.bones]
    out["bone_map_extra"] = [b for b in bone_map.bones if b not in bone_names]
    out["arm_matrix_dev"] = _matrix_dev(arm_obj.matrix_world)
    out["arm_parent"] = arm_obj.parent.name if arm_obj.parent else None
    out["animation"] = bool(arm_obj.animation_data and arm_obj.animation_data.action)
    out["num_actions"] = len(bpy.data.actions)

    meshes = bodies.body_meshes(arm_obj)
    out["meshes"] = [m.name for m in meshes]
    out["mesh_matrix_dev"] = max((_matrix_dev(m.matrix_world) for m in meshes), default=1.0)
    out["mesh_parent_ok"] = all(m.parent == arm_obj for m in meshes)
    out["other_objects"] = sorted(o.name for o in bpy.data.objects if o not in {arm_obj, *meshes})
    coords = [_coords(m.data) for m in meshes]
    allco = np.concatenate(coords)
    out["num_vertices"] = len(allco)
    lo, hi = allco.min(axis=0), allco.max(axis=0)
    out["bbox"] = [lo.tolist(), hi.tolist()]
    out["min_z"], out["height"] = float(lo[2]), float(hi[2] - lo[2])
    root_head = arm.bones[bone_map.root].head_local
    out["root_xy"] = [float(root_head.x), float(root_head.y)]

    tol = 0.01
    outside = []
    for b in arm.bones:
        for p in (b.head_local, b.tail_local):
            if np.any(np.asarray(p) < lo - tol) or np.any(np.asarray(p) > hi + tol):
                outside.append(b.name)
                break
    out["bones_outside_bbox"] = outside
    out["min_bone_length"] = min(b.length for b in arm.bones)

    # Weights: per vertex over bone groups; stray groups (no such bone) are reported.
    deform = [b.name for b in arm.bones if b.use_deform]
    sums, dominant, stray = [], [], set()
    for m in meshes:
        stray |= {vg.name for vg in m.vertex_groups if vg.name not in bone_names}
        W = bodies.vertex_weights(m, deform)
        sums.append(W.sum(axis=1))
        dominant.append(np.array(deform)[W.argmax(axis=1)])
    s = np.concatenate(sums)
    out["unweighted_vertices"] = int((s <= 0).sum())
    out["weight_sum_dev"] = float(np.abs(s[s > 0] - 1.0).max()) if np.any(s > 0) else 1.0
    out["stray_groups"] = sorted(stray)

    # Facing and sides, from the canonical joints the bone map puts on the rig (armature space = world).
    heads = {b.name: np.asarray(b.head_local) for b in arm.bones}
    tails = {b.name: np.asarray(b.tail_local) for b in arm.bones}
    joints = bone_map.canonical_positions(heads, tails)
    out["joints"] = {j: p.tolist() for j, p in joints.items()}
    out["canonical_joints"] = list(joints)

    # Posed: bend the left forearm; the left hand follows, the feet and the right hand do not move.
    forearm = bone_map.bone_with_head("l_elbow")
    hand_bones = _subtree(arm, bone_map.bone_with_head("l_wrist"))
    foot_bones = _subtree(arm, bone_map.bone_with_head("l_ankle")) | _subtree(arm, bone_map.bone_with_head("r_ankle"))
    rhand_bones = _subtree(arm, bone_map.bone_with_head("r_wrist"))
    bodies.clear_pose(arm_obj)
    pb = arm_obj.pose.bones[forearm]
    pb.rotation_mode = "QUATERNION"
    pb.rotation_quaternion = Quaternion((1.0, 0.0, 0.0), math.radians(60.0))
    moved = [np.linalg.norm(_evaluated_coords(m) - c, axis=1) for m, c in zip(meshes, coords, strict=True)]
    d = np.concatenate(moved)
    dom = np.concatenate(dominant)
    hand = np.isin(dom, list(hand_bones))
    foot = np.isin(dom, list(foot_bones))
    rhand = np.isin(dom, list(rhand_bones))
    out["posed_counts"] = [int(hand.sum()), int(foot.sum()), int(rhand.sum())]
    out["hand_moved_min"] = float(d[hand].min()) if hand.any() else 0.0
    out["foot_moved_max"] = float(d[foot].max()) if foot.any() else 1.0
    out["right_hand_moved_max"] = float(d[rhand].max()) if rhand.any() else 1.0
    bodies.clear_pose(arm_obj)
    out["rest_moved_max"] = float(max(np.abs(_evaluated_coords(m) - c).max() for m, c in zip(meshes, coords,
                                                                                                 strict=True)))

    # T-pose: the bone map's rest_pose (MakeHuman) or the rest (Quaternius) has horizontal upper arms.
    def arm_dirs() -> dict[str, list[float]]:
        bpy.context.view_layer.update()
        dirs = {}
        for side in ("l", "r"):
            p = arm_obj.pose.bones[bone_map.bone_with_head(f"{side}_shoulder")]
            v = np.asarray(p.tail) - np.asarray(p.head)
            dirs[side] = (v / np.linalg.norm(v)).tolist()
        return dirs

    out["rest_upper_arm_dir"] = arm_dirs()
    out["tpose_bones"] = sorted(bodies.apply_tpose(arm_obj, data_dir))
    out["tpose_upper_arm_dir"] = arm_dirs()
    bodies.clear_pose(arm_obj)

    if out["props"][bodies.BODY_PROP] == "quaternius":
        skel = read_gltf_skeleton(asset_path(QUATERNIUS_FILE, data_dir))
        r0 = np.asarray(arm.bones[bone_map.root].head_local)
        g0 = skel.positions[bone_map.root]
        out["gltf_joint_error_m"] = float(max(np.linalg.norm((np.asarray(arm.bones[j].head_local) - r0)
                                                             - (skel.positions[j] - g0)) for j in skel.joint_names))
    if out["props"][bodies.BODY_PROP] == "makehuman":
        body = ba.load_makehuman(data_dir)
        out["asset_bone_error_m"] = float(max(max(np.linalg.norm(np.asarray(arm.bones[b.name].head_local) - b.head),
                                                  np.linalg.norm(np.asarray(arm.bones[b.name].tail_local) - b.tail))
                                              for b in body.bones))
        roll_err = 0.0
        for b in body.bones:
            m = np.asarray(arm.bones[b.name].matrix_local)[:3, :3]
            expected = _roll_matrix(b.head, b.tail, b.roll)
            roll_err = max(roll_err, float(np.abs(m - expected).max()))
        out["asset_roll_matrix_error"] = roll_err
    return out


def _roll_matrix(head: Any, tail: Any, roll: float) -> Any:
    """Blender's bone rest matrix (3x3) from head, tail and roll (``vec_roll_to_mat3``)."""
    from mathutils import Matrix, Vector

    y = (Vector(tail) - Vector(head)).normalized()
    # Minimal rotation from +Y onto the bone axis, then the roll about it.
    base = Vector((0.0, 1.0, 0.0)).rotation_difference(y).to_matrix()
    return Matrix(base @ Matrix.Rotation(roll, 3, "Y"))


def run_body_checks(kinds: tuple[str, ...] | list[str] = KINDS, data_dir: str | None = None) -> dict[str, Any]:
    """Build each body kind in a fresh empty scene and measure it; ``{kind: measurements}``."""
    import bpy

    from datagen.blender import bodies

    out: dict[str, Any] = {}
    for kind in kinds:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        t0 = time.perf_counter()
        arm_obj = bodies.build_body(kind, data_dir=data_dir)
        build_s = time.perf_counter() - t0
        result = measure_body(arm_obj, data_dir)
        result["build_s"] = build_s
        out[kind] = result
    return out


def check_blend(path: str, data_dir: str | None = None) -> dict[str, Any]:
    """Open a .blend written by ``build_bodies.py`` and measure each body it holds; ``{kind: measurements}``."""
    import bpy

    from datagen.blender import bodies

    bpy.ops.wm.open_mainfile(filepath=str(path))
    out = {}
    for obj in bpy.data.objects:
        if obj.type == "ARMATURE" and obj.get(bodies.BODY_PROP):
            out[str(obj[bodies.BODY_PROP])] = measure_body(obj, data_dir)
    return out


def assert_body_checks(out: dict[str, Any]) -> None:
    """The expectations every Blender version must meet, for each measured body."""
    import numpy as np

    from datagen import mocap

    assert out, "no body measured"
    for kind, r in out.items():
        where = f"{kind}: {json.dumps({k: v for k, v in r.items() if k != 'joints'})[:3000]}"
        assert r["props"]["posesynth_body"] == kind, where
        assert r["props"]["posesynth_bone_map"] in ("makehuman_cmu_mb", "quaternius"), where
        assert r["bone_map_missing"] == [] and r["bone_map_extra"] == [], where
        assert r["arm_matrix_dev"] < 1e-6 and r["arm_parent"] is None, where
        assert r["mesh_matrix_dev"] < 1e-6 and r["mesh_parent_ok"], where
        assert r["other_objects"] == [], where
        assert not r["animation"] and r["num_actions"] == 0, where
        assert HEIGHT_RANGE[0] <= r["height"] <= HEIGHT_RANGE[1], where
        assert abs(r["props"]["posesynth_height"] - r["height"]) < 1e-4, where
        assert abs(r["min_z"]) < 0.01, where
        assert max(abs(v) for v in r["root_xy"]) < 1e-4, where
        assert r["bones_outside_bbox"] == [], where
        assert r["min_bone_length"] > 0.005, where
        assert r["unweighted_vertices"] == 0, where
        assert r["weight_sum_dev"] < 1e-4, where
        assert r["stray_groups"] == [], where
        J = {k: np.asarray(v) for k, v in r["joints"].items()}
        # Facing -Y, the character's left is +X: left joints at x > 0, toe tips in front of (below in y) the ankles.
        for side, sign in (("l", 1.0), ("r", -1.0)):
            for joint in ("hip", "shoulder", "wrist", "ankle"):
                assert sign * J[f"{side}_{joint}"][0] > 0.03, (side, joint, where)
            assert J[f"{side}_toe_tip"][1] < J[f"{side}_ankle"][1] - 0.05, where
            assert J[f"{side}_toe_tip"][2] < 0.1, where
        assert J["head_top"][2] > J["head"][2] > J["spine_upper"][2] > J["pelvis"][2] > J["l_knee"][2], where
        assert abs(J["pelvis"][0]) < 1e-3, where
        # The pelvis is the midpoint of the hips (canonical definition).
        assert np.allclose(J["pelvis"], (J["l_hip"] + J["r_hip"]) / 2, atol=1e-6), where
        unrealised = {"makehuman": set(), "quaternius": {"neck", "l_toe", "r_toe"}}[kind]
        assert set(r["canonical_joints"]) == set(mocap.canonical_joints()) - unrealised, where
        # Posed: the left hand follows the forearm, feet and right hand stay put; rest pose = mesh data.
        assert min(r["posed_counts"]) > 20, where
        assert r["hand_moved_min"] > 0.01, where
        assert r["foot_moved_max"] < 1e-5, where
        # MakeHuman's weights give one right-hand vertex a stray 0.0006 on LeftHandFinger1: 0.3 mm here.
        assert r["right_hand_moved_max"] < 1e-3, where
        assert r["rest_moved_max"] < 1e-5, where
        # T-pose: upper arms roughly horizontal after the bone map's rest_pose.
        for side in ("l", "r"):
            assert abs(r["tpose_upper_arm_dir"][side][2]) < 0.2, where
        if kind == "makehuman":
            assert r["num_bones"] == 31 and r["num_vertices"] == 13380, where
            assert len(r["tpose_bones"]) == 10, where
            assert r["rest_upper_arm_dir"]["l"][2] < -0.5, where  # the base mesh rests in an A-pose
            assert r["asset_bone_error_m"] < 1e-5, where
            assert r["asset_roll_matrix_error"] < 1e-4, where
        if kind == "quaternius":
            assert r["num_bones"] == 49 and len(r["meshes"]) == 4, where
            assert r["num_vertices"] == 12516, where
            assert r["tpose_bones"] == [], where
            assert r["gltf_joint_error_m"] < 1e-4, where


def main(argv: list[str] | None = None) -> None:
    """Command line (after Blender's ``--``): measure freshly built bodies or .blend files, write JSON, assert."""
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    parser = argparse.ArgumentParser(prog="bodies_check.py")
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("--kinds", nargs="*", default=list(KINDS))
    parser.add_argument("--blend", nargs="*", default=None, help="measure these .blend files instead of building")
    parser.add_argument("--data-dir", default=None)
    args = parser.parse_args(argv)
    if args.blend:
        result: dict[str, Any] = {}
        for path in args.blend:
            result.update(check_blend(path, args.data_dir))
    else:
        result = run_body_checks(args.kinds, args.data_dir)
    args.out.write_text(json.dumps(result), encoding="utf-8")
    assert_body_checks(result)


if __name__ == "__main__":
    main()
