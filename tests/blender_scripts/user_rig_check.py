"""User-rig checks that run inside any Blender (bpy wheel or the binary): make rigs that are not built in,
import them through ``datagen.blender.user_rig`` and measure them against an independent oracle.

``make_rigs(DIR)`` builds the MakeHuman body, renames every bone ("bn_" + lower-case name), turns it
by 90 degrees about Z and moves it off the origin, and writes it as ``custom.glb``, ``custom.fbx`` and
``custom.blend`` with a bone map ``custom.posesynth.json`` next to each (the map leaves the upper neck
and the toes unrealised, so they are derived). It also writes ``hero_mixamo.fbx`` (the same body with
Mixamo bone names, no bone map: auto-detected) and the bad inputs of :data:`BAD_INPUTS`.
``check_rigs(DIR)`` builds each and returns measured values; ``assert_rig_checks`` holds every
Blender version to the same expectations. The oracle is the original MakeHuman body's canonical
joints (``makehuman_cmu_mb`` map) in its own frame::

    blender -b --python tests/blender_scripts/user_rig_check.py -- --dir DIR --out FILE.json
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
from pathlib import Path
from typing import Any

#: Joints at leaf bones' tails: glTF stores no tails, so for .glb they come from the mesh.
LEAF_TAIL_JOINTS = ("head_top", "l_hand_tip", "r_hand_tip", "l_toe_tip", "r_toe_tip")
#: Joints the custom map leaves unrealised (derived).
DERIVED = ["neck", "l_toe", "r_toe"]
#: Bad input file name -> the words its error must contain.
BAD_INPUTS = {
    "no_armature.blend": "has no armature",
    "two_armatures.blend": "has 2 armatures",
    "missing_bone.glb": "lacks bones",
    "corrupt.glb": "cannot read the file",
    "corrupt.fbx": "cannot read the file",
    "unknown_rig.glb": "no bone map found for this rig",
    "char.obj": "unsupported character file type",
}


def _rename(name: str) -> str:
    return "bn_" + name.lower()


def _mixamo(name: str) -> str:
    """CMU cgspeed (MakeHuman cmu_mb) bone name -> a Mixamo name with the FBX namespace."""
    special = {"LowerBack": "Spine", "Spine": "Spine1", "Spine1": "Spine2", "Neck1": "NeckUpper",
               "LeftFingerBase": "LeftHandIndex1", "LeftHandFinger1": "LeftHandIndex2", "LThumb": "LeftHandThumb1",
               "RightFingerBase": "RightHandIndex1", "RightHandFinger1": "RightHandIndex2",
               "RThumb": "RightHandThumb1"}
    return "mixamorig:" + special.get(name, name)


def _custom_map(path: Path) -> None:
    """The custom rig's bone map: makehuman_cmu_mb renamed, neck and toes left to the derivation rules."""
    from datagen.bodies.bone_map import BONE_MAP_DIR

    data = json.loads((BONE_MAP_DIR / "makehuman_cmu_mb.json").read_text())
    bones = {_rename(b): s for b, s in data["bones"].items()}
    bones[_rename("Neck")] = {"head": "spine_upper", "tail": "head"}
    bones[_rename("Neck1")] = "follow_parent"
    for side, s in (("Left", "l"), ("Right", "r")):
        bones[_rename(f"{side}Foot")] = {"head": f"{s}_ankle", "tail": f"{s}_toe_tip"}
        bones[_rename(f"{side}ToeBase")] = "follow_parent"
    joints = {j: {k: _rename(v) for k, v in spec.items()} if "mean" not in spec
              else {"mean": [{k: _rename(v) for k, v in t.items()} for t in spec["mean"]]}
              for j, spec in data["joints"].items()}
    joints["l_toe_tip"] = {"tail": _rename("LeftToeBase")}
    joints["r_toe_tip"] = {"tail": _rename("RightToeBase")}
    out = {"kind": "bone_map", "name": "custom_test_rig", "description": "test rig: MakeHuman with bn_ names",
           "root": _rename("Hips"), "rest_pose": None, "unrealised": DERIVED, "joints": joints, "bones": bones}
    path.write_text(json.dumps(out, indent=1))


def _export(kind: str, path: Path) -> None:
    import bpy

    if kind == "glb":
        op = bpy.ops.export_scene.gltf
        opts = {"export_format": "GLB", "export_animations": False, "export_skins": True, "export_yup": True}
    else:
        op = bpy.ops.export_scene.fbx
        opts = {"add_leaf_bones": True, "bake_anim": False, "object_types": {"ARMATURE", "MESH"}}
    available = {p.identifier for p in op.get_rna_type().properties}
    op(filepath=str(path), **{k: v for k, v in opts.items() if k in available})


def _makehuman(renamer: Any = None) -> Any:
    """A fresh scene with the MakeHuman body (bones renamed by ``renamer``), turned and moved."""
    import bpy

    from datagen.blender import bodies

    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm = bodies.build_makehuman(name="Character")
    if renamer is not None:
        for b in list(arm.data.bones):
            b.name = renamer(b.name)
    arm.rotation_euler = (0.0, 0.0, math.pi / 2)  # faces +X: the import must turn it back to -Y
    arm.location = (2.0, 3.0, 0.5)
    for key in list(arm.keys()):
        del arm[key]
    bpy.context.view_layer.update()
    return arm


def make_rigs(out: Path) -> dict[str, Path]:
    """Write the test characters and bad inputs into ``out``; name -> path."""
    import bpy

    from datagen.blender.context import edit_mode

    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    _makehuman(_rename)
    for ext in ("glb", "fbx"):
        files[f"custom.{ext}"] = out / f"custom.{ext}"
        _export(ext, files[f"custom.{ext}"])
    files["custom.blend"] = out / "custom.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(files["custom.blend"]), copy=True)
    _custom_map(out / "custom.posesynth.json")  # found next to custom.glb, custom.fbx and custom.blend
    (out / "unknown_rig.glb").write_bytes(files["custom.glb"].read_bytes())  # no bone map: detection fails
    shutil.copy(files["custom.glb"], out / "missing_bone.glb")
    data = json.loads((out / "custom.posesynth.json").read_text())
    data["bones"]["bn_not_in_the_rig"] = data["bones"].pop(_rename("LeftForeArm"))
    (out / "missing_bone.posesynth.json").write_text(json.dumps(data))
    # Mixamo names with end bones, no bone map: auto-detected
    arm = _makehuman(_mixamo)
    with edit_mode(arm):
        ebs = arm.data.edit_bones
        for parent, end in (("mixamorig:Head", "mixamorig:HeadTop_End"), ("mixamorig:LeftToeBase",
                            "mixamorig:LeftToe_End"), ("mixamorig:RightToeBase", "mixamorig:RightToe_End")):
            eb = ebs.new(end)
            eb.head = ebs[parent].tail
            eb.tail = eb.head + (ebs[parent].tail - ebs[parent].head) * 0.3
            eb.parent = ebs[parent]
            eb.use_deform = False
    files["hero_mixamo.fbx"] = out / "hero_mixamo.fbx"
    _export("fbx", files["hero_mixamo.fbx"])
    # bad inputs
    bpy.ops.wm.read_factory_settings(use_empty=True)
    mesh = bpy.data.meshes.new("Cube")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    bpy.context.scene.collection.objects.link(bpy.data.objects.new("Cube", mesh))
    bpy.ops.wm.save_as_mainfile(filepath=str(out / "no_armature.blend"), copy=True)
    for i in range(2):
        a = bpy.data.objects.new(f"Rig{i}", bpy.data.armatures.new(f"Rig{i}"))
        bpy.context.scene.collection.objects.link(a)
    bpy.ops.wm.save_as_mainfile(filepath=str(out / "two_armatures.blend"), copy=True)
    (out / "corrupt.glb").write_bytes(b"glTF\x02\x00\x00\x00garbage")
    (out / "corrupt.fbx").write_bytes(b"Kaydara FBX Binary  \x00garbage" * 3)
    (out / "char.obj").write_text("v 0 0 0\n")
    return files


def _oracle() -> dict[str, list[float]]:
    """The original MakeHuman body's canonical joints (rest, world metres) through its built-in map."""
    import bpy

    from datagen.blender import bodies
    from datagen.blender.retarget import read_rig

    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm = bodies.build_makehuman()
    rig = read_rig(arm)
    names, P = bodies.bone_map_of(arm).positions(rig.bone_names, rig.world_heads, rig.world_tails)
    return {n: p.tolist() for n, p in zip(names, P, strict=True)}


def _measure(arm: Any) -> dict[str, Any]:
    import numpy as np

    from datagen.blender.bodies import body_meshes, vertex_weights
    from datagen.blender.retarget import read_rig
    from datagen.bodies.bone_map import BONE_MAP_PROP, body_bone_map, derived_joint_names

    rig = read_rig(arm)
    names, P = body_bone_map(arm).positions(rig.bone_names, rig.world_heads, rig.world_tails)
    meshes = body_meshes(arm)
    co = np.concatenate([np.array([v.co[:] for v in m.data.vertices]) for m in meshes])
    sums = np.concatenate([vertex_weights(m, rig.bone_names).sum(1) for m in meshes])
    return {"joints": {n: p.tolist() for n, p in zip(names, P, strict=True)}, "bone_map": str(arm[BONE_MAP_PROP]),
            "derived": derived_joint_names(arm), "min_z": float(co[:, 2].min()),
            "height": float(arm["posesynth_height"]),
            "root_xy": list(rig.world_heads[rig.bone_names.index(body_bone_map(arm).root)][:2]),
            "matrix_dev": float(np.abs(np.array(arm.matrix_world) - np.eye(4)).max()),
            "mesh_matrix_dev": max(float(np.abs(np.array(m.matrix_world) - np.eye(4)).max()) for m in meshes),
            "weight_sum_dev": float(np.abs(sums - 1).max()), "num_meshes": len(meshes),
            "objects": sorted(o.name for o in bpy_objects())}


def bpy_objects() -> list[Any]:
    import bpy

    return list(bpy.data.objects)


def check_rigs(folder: Path) -> dict[str, Any]:
    """Build every test character of ``folder`` (made by :func:`make_rigs`), measure; and every bad input."""
    import bpy

    from datagen.blender import compat
    from datagen.blender.user_rig import build_user_rig
    from datagen.bodies.user_rigs import UserRigError

    out: dict[str, Any] = {"version": list(compat.BLENDER_VERSION), "oracle": _oracle(), "built": {}, "errors": {}}
    for name in ("custom.glb", "custom.fbx", "custom.blend", "hero_mixamo.fbx"):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        out["built"][name] = _measure(build_user_rig(folder / name))
    for name in BAD_INPUTS:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        try:
            build_user_rig(folder / name)
            out["errors"][name] = None
        except UserRigError as exc:
            out["errors"][name] = {"message": str(exc), "objects_left": len(bpy.data.objects)}
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return out


def assert_rig_checks(r: dict[str, Any], folder: Path) -> None:
    """What every Blender must measure (tolerances in metres)."""
    import numpy as np

    oracle = r["oracle"]
    for name in ("custom.glb", "custom.fbx", "custom.blend"):
        b = r["built"][name]
        where = f"{name} on {r['version']}"
        assert b["derived"] == DERIVED, (where, b["derived"])
        assert b["bone_map"] == str((folder / "custom.posesynth.json").resolve()), (where, b["bone_map"])
        assert set(b["joints"]) == set(oracle), where
        for j, p in b["joints"].items():
            err = float(np.linalg.norm(np.subtract(p, oracle[j])))
            # derived: the rules vs MakeHuman's own joints; glTF leaf tips: from the mesh (glTF has no tails)
            tol = 0.03 if j in DERIVED else 0.06 if j in LEAF_TAIL_JOINTS and name.endswith(".glb") else 0.002
            assert err < tol, (where, j, err)
        assert abs(b["min_z"]) < 1e-4 and max(abs(v) for v in b["root_xy"]) < 1e-4, (where, b)
        assert b["matrix_dev"] < 1e-6 and b["mesh_matrix_dev"] < 1e-6, where
        assert b["weight_sum_dev"] < 1e-4, where
        assert 1.6 < b["height"] < 1.7, (where, b["height"])
    mix = r["built"]["hero_mixamo.fbx"]
    assert mix["bone_map"] == "mixamo" and mix["derived"] == ["neck"], mix["bone_map"]
    for name, words in BAD_INPUTS.items():
        e = r["errors"][name]
        assert e is not None, f"{name} was accepted"
        assert name in e["message"] and words in e["message"], (name, e["message"])
        assert e["objects_left"] == 0, (name, e)
    assert "bn_not_in_the_rig" in r["errors"]["missing_bone.glb"]["message"]
    assert "mixamo lacks" in r["errors"]["unknown_rig.glb"]["message"]


def main(argv: list[str] | None = None) -> None:
    """Command line (after Blender's ``--``): make the rigs in DIR, check them, write JSON, assert."""
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    parser = argparse.ArgumentParser(prog="user_rig_check.py")
    parser.add_argument("--dir", required=True, type=Path)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--make-only", action="store_true")
    args = parser.parse_args(argv)
    make_rigs(args.dir)
    if args.make_only:
        return
    result = check_rigs(args.dir)
    if args.out is not None:
        args.out.write_text(json.dumps(result), encoding="utf-8")
    assert_rig_checks(result, args.dir)


if __name__ == "__main__":
    main()
