"""Checks of the procedural mannequin that run inside any Blender (bpy wheel or the binary).

``run_mannequin_checks()`` builds mannequins and returns measured values;
``assert_mannequin_checks()`` holds every Blender version to the same
expectations. The pytest bpy tests call both in-process; the Blender-binary
test runs this file::

    blender -b --python tests/blender_scripts/mannequin_check.py -- --out FILE.json [--height H] [--seed S]
    blender -b --python tests/blender_scripts/mannequin_check.py -- --out FILE.json --blend FILE.blend

The second form opens a .blend written by ``blend_templates/build_mannequin.py``
and reports what it holds (``check_blend`` / ``assert_blend_checks``).
"""

from __future__ import annotations

import math
import time
from typing import Any

#: Vertex count range the mesh must fall in.
VERTEX_RANGE = (5000, 20000)


def _coords(mesh: Any) -> Any:
    import numpy as np

    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def _weights(obj: Any, bone_names: list[str]) -> tuple[Any, list[str]]:
    """Dense (V, bones) weights read back from the vertex groups, and group names that are not bones."""
    import numpy as np

    groups = {vg.index: vg.name for vg in obj.vertex_groups}
    col = {name: i for i, name in enumerate(bone_names)}
    stray = sorted({name for name in groups.values() if name not in col})
    W = np.zeros((len(obj.data.vertices), len(bone_names)))
    for v in obj.data.vertices:
        for g in v.groups:
            name = groups[g.group]
            if name in col:
                W[v.index, col[name]] += g.weight
    return W, stray


def _posed_check(arm_obj: Any, mesh_obj: Any, W: Any, bone_names: list[str], rest: Any) -> dict[str, float]:
    """Bend LeftForeArm 90 degrees; hand vertices must follow it rigidly, feet must not move."""
    import bpy
    import numpy as np
    from mathutils import Quaternion

    pb = arm_obj.pose.bones["LeftForeArm"]
    pb.rotation_mode = "QUATERNION"
    pb.rotation_quaternion = Quaternion((1.0, 0.0, 0.0), math.radians(90.0))
    bpy.context.view_layer.update()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    ev = mesh_obj.evaluated_get(depsgraph)
    me = ev.to_mesh()
    try:
        posed = _coords(me)
    finally:
        ev.to_mesh_clear()

    hand = W[:, bone_names.index("LeftHand")] > 0.0
    feet = (W[:, bone_names.index("LeftFoot")] > 0.0) | (W[:, bone_names.index("RightFoot")] > 0.0)
    ph = arm_obj.pose.bones["LeftHand"]
    rest_head = np.array(arm_obj.data.bones["LeftHand"].head_local)
    posed_head = np.array(ph.head)
    skin = np.array(ph.matrix) @ np.linalg.inv(np.array(arm_obj.data.bones["LeftHand"].matrix_local))
    expected = rest[hand] @ skin[:3, :3].T + skin[:3, 3]
    d_rest = np.linalg.norm(rest[hand] - rest_head, axis=1)
    d_posed = np.linalg.norm(posed[hand] - posed_head, axis=1)
    out = {
        "posed_hand_vertices": int(hand.sum()),
        "posed_hand_distance_err": float(np.abs(d_posed - d_rest).max()),
        "posed_hand_rigid_err": float(np.linalg.norm(posed[hand] - expected, axis=1).max()),
        "posed_hand_min_move": float(np.linalg.norm(posed[hand] - rest[hand], axis=1).min()),
        "posed_wrist_move": float(np.linalg.norm(posed_head - rest_head)),
        "posed_foot_vertices": int(feet.sum()),
        "posed_foot_max_move": float(np.linalg.norm(posed[feet] - rest[feet], axis=1).max()),
    }
    pb.rotation_quaternion = Quaternion()
    bpy.context.view_layer.update()
    return out


def run_mannequin_checks(height: float = 1.68, seed: int | None = 7) -> dict[str, Any]:
    """Build mannequins on a fresh empty scene and report what Blender holds."""
    import bpy
    import numpy as np

    from datagen.blender import compat
    from datagen.blender.mannequin import apply_appearance, build_mannequin, mannequin_mesh
    from datagen.bodies import body_model as bm
    from datagen.bodies.body_mesh import build_body_mesh

    bpy.ops.wm.read_factory_settings(use_empty=True)
    out: dict[str, Any] = {"version": list(compat.BLENDER_VERSION), "height": height, "seed": seed}

    t0 = time.perf_counter()
    arm_obj = build_mannequin("Mannequin", height=height, rng=seed)
    out["build_s"] = time.perf_counter() - t0
    body = bm.make_body_model(height, seed)
    mesh_obj = mannequin_mesh(arm_obj)
    bones = arm_obj.data.bones
    names = [b.name for b in bones]
    out["bone_names"] = names
    out["bone_parents"] = {b.name: (b.parent.name if b.parent else None) for b in bones}
    heads = np.array([bones[n].head_local for n in bm.JOINT_NAMES])
    tails = np.array([bones[n].tail_local for n in bm.JOINT_NAMES])
    out["bone_head_err"] = float(np.abs(heads - body.joints).max())
    out["bone_tail_err"] = float(np.abs(tails - body.tails).max())
    out["connected_ok"] = all(bones[n].use_connect == body.connected[i] for i, n in enumerate(bm.JOINT_NAMES))
    # rolls: the bone's local Z axis leans towards its roll axis
    out["roll_ok"] = all(float(np.dot(np.array(bones[n].matrix_local)[:3, 2], body.roll_axes[i])) > 0.7
                         for i, n in enumerate(bm.JOINT_NAMES))
    out["armature_matrix_identity"] = bool(np.allclose(np.array(arm_obj.matrix_world), np.eye(4)))
    out["mesh_parent"] = mesh_obj.parent.name if mesh_obj.parent else None
    out["modifiers"] = [[m.type, m.object.name if m.object else None] for m in mesh_obj.modifiers]

    me = mesh_obj.data
    rest = _coords(me)
    out["n_vertices"] = len(me.vertices)
    out["n_faces"] = len(me.polygons)
    out["bbox_min_z"] = float(rest[:, 2].min())
    out["bbox_max_z"] = float(rest[:, 2].max())
    out["mirror_err"] = float(np.abs(np.sort(rest[:, 0]) + np.sort(rest[:, 0])[::-1]).max())
    W, stray = _weights(mesh_obj, list(bm.JOINT_NAMES))
    sums = W.sum(axis=1)
    out["vertex_group_names"] = [vg.name for vg in mesh_obj.vertex_groups]
    out["stray_groups"] = stray
    out["weight_sum_min"] = float(sums.min())
    out["weight_sum_max"] = float(sums.max())
    mesh_ref = build_body_mesh(body)
    out["weights_match_model"] = float(np.abs(W - mesh_ref.weights).max())
    out["bones_with_weights"] = sorted(n for i, n in enumerate(bm.JOINT_NAMES) if W[:, i].max() > 0)
    out["materials"] = [m.name for m in me.materials]
    out["material_groups"] = [m.get("posesynth_material_group") for m in me.materials]
    mat_idx = np.empty(len(me.polygons), dtype=np.int32)
    me.polygons.foreach_get("material_index", mat_idx)
    out["material_indices_used"] = sorted({int(i) for i in mat_idx})
    attr = me.attributes.get("part_id")
    out["part_id_attr"] = [attr.data_type, attr.domain] if attr is not None else None
    if attr is not None:
        ids = np.empty(len(me.vertices), dtype=np.int32)
        attr.data.foreach_get("value", ids)
        out["part_ids_used"] = sorted({int(i) for i in ids})
    out["smooth"] = all(p.use_smooth for p in me.polygons)
    out["props"] = {k: arm_obj[k] for k in ("posesynth_body", "posesynth_height", "posesynth_seed")}

    # appearance: deterministic for a seed, skin colour inside the Monk range
    cols = apply_appearance(arm_obj, 11)
    cols_again = apply_appearance(arm_obj, 11)
    node_colours = {}
    for m in me.materials:
        node = next(n for n in m.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
        node_colours[m.get("posesynth_material_group")] = list(node.inputs["Base Color"].default_value)[:3]
    out["appearance"] = cols
    out["appearance_repeatable"] = cols == cols_again
    out["appearance_in_nodes"] = max(abs(node_colours[g][c] - cols[g][c]) for g in cols for c in range(3))

    out.update(_posed_check(arm_obj, mesh_obj, W, list(bm.JOINT_NAMES), rest))

    # robustness of the edit-mode switch: another object active in edit mode, target collection not in the scene
    other = bpy.data.objects.new("other", bpy.data.meshes.new("other"))
    other.data.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    bpy.context.scene.collection.objects.link(other)
    bpy.context.view_layer.objects.active = other
    bpy.ops.object.mode_set(mode="EDIT")
    loose = bpy.data.collections.new("not_in_scene")
    arm2 = build_mannequin("Loose", height=1.9, rng=None, collection=loose)
    out["loose_bones"] = len(arm2.data.bones)
    out["loose_in_scene"] = arm2.name in bpy.context.scene.collection.objects
    out["loose_users_collection"] = [c.name for c in arm2.users_collection]
    out["active_after"] = bpy.context.view_layer.objects.active.name if bpy.context.view_layer.objects.active else None
    out["mode_after"] = bpy.context.mode
    return out


def assert_mannequin_checks(out: dict[str, Any]) -> None:
    """The expectations every Blender version must meet."""
    from datagen.bodies import body_model as bm

    h = out["height"]
    assert out["bone_names"] == list(bm.JOINT_NAMES), out["bone_names"]
    assert out["bone_parents"] == bm.PARENT_NAMES, out["bone_parents"]
    assert out["bone_head_err"] < 1e-5, out["bone_head_err"]
    assert out["bone_tail_err"] < 1e-5, out["bone_tail_err"]
    assert out["connected_ok"] and out["roll_ok"] and out["armature_matrix_identity"], out
    assert out["mesh_parent"] == "Mannequin", out["mesh_parent"]
    assert out["modifiers"] == [["ARMATURE", "Mannequin"]], out["modifiers"]
    assert VERTEX_RANGE[0] <= out["n_vertices"] <= VERTEX_RANGE[1], out["n_vertices"]
    assert abs(out["bbox_min_z"]) < 0.02, out["bbox_min_z"]
    assert abs(out["bbox_max_z"] - out["bbox_min_z"] - h) < 0.01 * h, (out["bbox_min_z"], out["bbox_max_z"])
    assert out["mirror_err"] < 1e-5, out["mirror_err"]
    assert out["vertex_group_names"] == list(bm.JOINT_NAMES), out["vertex_group_names"]
    assert out["stray_groups"] == [], out["stray_groups"]
    assert abs(out["weight_sum_min"] - 1.0) < 1e-4 and abs(out["weight_sum_max"] - 1.0) < 1e-4, out
    assert out["weights_match_model"] < 1e-5, out["weights_match_model"]
    assert set(out["bones_with_weights"]) >= {"Head", "Hips", "LeftHand", "LeftFoot", "RightHandIndex1"}, out
    assert out["material_groups"] == list(bm.MATERIAL_GROUPS), out["material_groups"]
    assert out["material_indices_used"] == list(range(len(bm.MATERIAL_GROUPS))), out["material_indices_used"]
    assert out["part_id_attr"] == ["INT", "POINT"], out["part_id_attr"]
    assert out["part_ids_used"] == sorted(bm.PART_IDS.values()), out["part_ids_used"]
    assert out["smooth"], out
    assert out["props"]["posesynth_body"] == "mannequin", out["props"]
    assert abs(out["props"]["posesynth_height"] - h) < 1e-9, out["props"]
    assert out["props"]["posesynth_seed"] == (-1 if out["seed"] is None else out["seed"]), out["props"]
    assert out["appearance_repeatable"] and out["appearance_in_nodes"] < 1e-6, out
    assert out["posed_hand_vertices"] > 100, out
    assert out["posed_hand_distance_err"] < 1e-3, out
    assert out["posed_hand_rigid_err"] < 1e-3, out
    assert out["posed_wrist_move"] > 0.2 and out["posed_hand_min_move"] > 0.05, out
    assert out["posed_foot_vertices"] > 100 and out["posed_foot_max_move"] < 1e-6, out
    assert out["loose_bones"] == 31 and not out["loose_in_scene"], out
    assert out["loose_users_collection"] == ["not_in_scene"], out
    assert out["mode_after"] == "OBJECT", out["mode_after"]


def check_blend(path: str) -> dict[str, Any]:
    """Open a .blend written by build_mannequin.py and report its mannequin."""
    import bpy

    from datagen.blender import compat
    from datagen.blender.mannequin import mannequin_mesh

    bpy.ops.wm.open_mainfile(filepath=str(path))
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE" and o.get("posesynth_body") == "mannequin"]
    out: dict[str, Any] = {"version": list(compat.BLENDER_VERSION), "armatures": [o.name for o in arms],
                           "objects": sorted(o.name for o in bpy.data.objects)}
    if arms:
        arm = arms[0]
        mesh = mannequin_mesh(arm)
        out.update(n_bones=len(arm.data.bones), mesh=mesh.name, n_vertices=len(mesh.data.vertices),
                   n_groups=len(mesh.vertex_groups), height=arm["posesynth_height"], seed=arm["posesynth_seed"],
                   has_appearance="posesynth_appearance" in arm, in_scene=arm.name in bpy.context.scene.objects,
                   bone_map=arm.get("posesynth_bone_map"))
    return out


def assert_blend_checks(out: dict[str, Any], height: float, seed: int | None) -> None:
    """What a template built with ``--height height --seed seed`` must hold."""
    assert out["armatures"] == ["Mannequin"], out
    assert out["objects"] == ["Mannequin", "Mannequin_mesh"], out
    assert out["n_bones"] == 31 and out["n_groups"] == 31, out
    assert VERTEX_RANGE[0] <= out["n_vertices"] <= VERTEX_RANGE[1], out
    assert abs(out["height"] - height) < 1e-9 and out["seed"] == (-1 if seed is None else seed), out
    assert out["has_appearance"] == (seed is not None) and out["in_scene"], out
    assert out["bone_map"] == "mannequin", out  # the add-on's "Onto active body" needs it


if __name__ == "__main__":
    import argparse
    import json
    import sys

    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", required=True)
    parser.add_argument("--height", type=float, default=1.68)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--blend", help="check this .blend instead of building")
    args = parser.parse_args(argv)
    result = check_blend(args.blend) if args.blend else run_mannequin_checks(args.height, args.seed)
    with open(args.out, "w", encoding="utf-8") as fh:
        json.dump(result, fh)
    if not args.blend:
        assert_mannequin_checks(result)
