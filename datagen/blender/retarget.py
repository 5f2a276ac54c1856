"""Blender side of retargeting: read a rig's rest pose, bake a retarget as keyframes, read poses back.

The maths is in :mod:`datagen.retarget` (bpy-free); this module only moves data
between it and Blender. Baked actions hold quaternion rotations for every bone and
the root bone's location, with linear interpolation; no constraints are created.
"""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from datagen import mocap
from datagen.blender import compat
from datagen.bodies.bone_map import BoneMap, bone_map_name, load_bone_map
from datagen.retarget.rig import TargetRig
from datagen.retarget.transfer import Retargeted, retarget


def _ordered_bones(arm: bpy.types.Armature) -> list[bpy.types.Bone]:
    """Bones with parents before children (depth-first from the roots, in name order)."""
    out: list[bpy.types.Bone] = []

    def visit(bone: bpy.types.Bone) -> None:
        out.append(bone)
        for child in sorted(bone.children, key=lambda b: b.name):
            visit(child)

    for root in sorted((b for b in arm.bones if b.parent is None), key=lambda b: b.name):
        visit(root)
    return out


def read_rig(arm_obj: bpy.types.Object) -> TargetRig:
    """The rest pose of an armature object as a :class:`~datagen.retarget.rig.TargetRig`."""
    if arm_obj is None or arm_obj.type != "ARMATURE":
        raise TypeError(f"{getattr(arm_obj, 'name', arm_obj)!r} is not an armature object")
    bones = _ordered_bones(arm_obj.data)
    index = {b.name: i for i, b in enumerate(bones)}
    mats = np.array([np.array(b.matrix_local) for b in bones])
    return TargetRig(
        name=arm_obj.name,
        bone_names=[b.name for b in bones],
        parents=[index[b.parent.name] if b.parent else -1 for b in bones],
        rest_rotations=mats[:, :3, :3],
        heads=np.array([np.array(b.head_local) for b in bones]),
        tails=np.array([np.array(b.tail_local) for b in bones]),
        object_matrix=np.array(arm_obj.matrix_world),
    )


def bake(arm_obj: bpy.types.Object, result: Retargeted, action_name: str | None = None,
         frame_start: int = 1, frames: np.ndarray | None = None) -> bpy.types.Action:
    """Write ``result`` as an action on ``arm_obj`` (frames ``frame_start ...``); return the action.

    Every bone gets ``rotation_quaternion`` keys (rotation mode set to QUATERNION), the root
    bone ``location`` keys; the scene's frame range and fps are set to the clip. ``frames``: the
    scene frame of each of the result's frames instead (increasing; e.g. a video's frames that
    have an estimate); the range is then its first to last.
    """
    if arm_obj.animation_data is not None and arm_obj.animation_data.action is not None:
        arm_obj.animation_data.action = None
    action = compat.ensure_action(arm_obj, action_name or f"{arm_obj.name}_retarget")
    F = result.num_frames
    if frames is None:
        frames = np.arange(frame_start, frame_start + F, dtype=np.float64)
    frames = np.asarray(frames, dtype=np.float64)
    if frames.shape != (F,):
        raise ValueError(f"bake: {len(frames)} frames given for a result of {F} frames")
    quats = result.quaternions()
    root = result.bone_map.root

    def add_curve(data_path: str, index: int, values: np.ndarray, group: str) -> None:
        fc = compat.new_fcurve(action, arm_obj, data_path, index, group=group)
        fc.keyframe_points.add(F)
        co = np.empty(2 * F)
        co[0::2], co[1::2] = frames, values
        fc.keyframe_points.foreach_set("co", co)
        fc.keyframe_points.foreach_set("interpolation", [_linear_enum()] * F)
        fc.update()

    for b, name in enumerate(result.rig.bone_names):
        pb = arm_obj.pose.bones[name]
        pb.rotation_mode = "QUATERNION"
        path = f'pose.bones["{name}"].rotation_quaternion'
        for i in range(4):
            add_curve(path, i, quats[:, b, i], name)
        if name == root:
            for i in range(3):
                add_curve(f'pose.bones["{name}"].location', i, result.root_location[:, i], name)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = int(frames[0]), int(frames[-1])
    fps = float(result.fps)
    scene.render.fps = max(1, round(fps))
    scene.render.fps_base = scene.render.fps / fps
    return action


def _linear_enum() -> int:
    items = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items
    return items["LINEAR"].value


def posed_bone_ends(arm_obj: bpy.types.Object, frames: np.ndarray,
                    bone_names: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """World heads and tails (len(frames), B, 3) of ``bone_names`` as Blender evaluates them."""
    scene = bpy.context.scene
    mw = np.array(arm_obj.matrix_world)
    heads = np.zeros((len(frames), len(bone_names), 3))
    tails = np.zeros_like(heads)
    for k, f in enumerate(frames):
        scene.frame_set(int(f))
        for b, name in enumerate(bone_names):
            pb = arm_obj.pose.bones[name]
            heads[k, b] = mw[:3, :3] @ np.array(pb.head) + mw[:3, 3]
            tails[k, b] = mw[:3, :3] @ np.array(pb.tail) + mw[:3, 3]
    return heads, tails


def retarget_onto(arm_obj: bpy.types.Object, motion: mocap.Motion | str | Path, bone_map: BoneMap | str | None = None,
                  mapping: str | None = None, frame_start: int = 1) -> Retargeted:
    """Load (if a path), retarget and bake ``motion`` onto ``arm_obj``; return the retarget result.

    ``bone_map`` defaults to the armature's ``posesynth_bone_map`` custom property, or its
    ``posesynth_body`` kind.
    """
    if not isinstance(motion, mocap.Motion):
        motion = mocap.load(motion)
    if bone_map is None:
        bone_map = bone_map_name(arm_obj)
        if not bone_map:
            raise ValueError(f"{arm_obj.name}: no bone map given and no posesynth_bone_map property")
    if not isinstance(bone_map, BoneMap):
        bone_map = load_bone_map(str(bone_map))
    result = retarget(motion, read_rig(arm_obj), bone_map, mapping)
    bake(arm_obj, result, frame_start=frame_start)
    return result
