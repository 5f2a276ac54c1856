"""MakeHuman shapes in Blender: give a built MakeHuman body (or a copy of one) new macro values.

The bpy-free side (:mod:`datagen.bodies.mh_shape`, :func:`datagen.bodies.makehuman.load_makehuman`)
computes the shaped body vertices and the bones re-fitted at the shaped joint cubes; this module
writes them into the existing mesh (``foreach_set("co")``) and armature (edit-bone heads, tails and
the rig's rolls), which is what a body built from nothing with the same shape holds, without
rebuilding faces, UVs, weights or part ids (they do not depend on the shape).
"""

from __future__ import annotations

import json
from pathlib import Path

import bpy
import numpy as np

from datagen.blender.context import edit_mode
from datagen.bodies import makehuman as ba
from datagen.bodies.assets import BodyAssetError
from datagen.bodies.mh_shape import MacroShape

#: Armature custom property holding the JSON macro values of a shaped MakeHuman ("null": the base mesh).
SHAPE_PROP = "posesynth_shape"


def _body_mesh(arm_obj: bpy.types.Object) -> bpy.types.Object:
    meshes = [o for o in bpy.data.objects if o.type == "MESH" and o.parent == arm_obj]
    if len(meshes) != 1:
        raise BodyAssetError(f"{arm_obj.name}: a MakeHuman body has one mesh, found {len(meshes)}")
    return meshes[0]


def reshape_makehuman(arm_obj: bpy.types.Object, shape: MacroShape | None,
                      data_dir: str | Path | None = None) -> ba.MakeHumanBody:
    """Give the MakeHuman body ``arm_obj`` (built by :func:`datagen.blender.bodies.build_makehuman`,
    not scaled since) the macro values ``shape`` (``None``: the raw base mesh).

    Sets the body mesh's vertex coordinates and every bone's head, tail and roll from
    :func:`datagen.bodies.makehuman.load_makehuman` (metres, world frame, feet at z = 0, ``Hips``
    head over the origin), and ``posesynth_height`` (metres) and ``posesynth_shape`` (JSON) on
    the armature. The armature must have no pose applied that matters (the rest changes).
    Returns the bpy-free body used.
    """
    body = ba.load_makehuman(data_dir, shape)
    mesh_obj = _body_mesh(arm_obj)
    mesh = mesh_obj.data
    if len(mesh.vertices) != len(body.vertices):
        raise BodyAssetError(f"{mesh_obj.name}: {len(mesh.vertices)} vertices, the MakeHuman body has "
                             f"{len(body.vertices)}")
    mesh.vertices.foreach_set("co", body.vertices.astype(np.float32).ravel())
    mesh.update()
    with edit_mode(arm_obj):
        ebs = arm_obj.data.edit_bones
        for b in body.bones:
            eb = ebs[b.name]
            eb.head = tuple(b.head)
            eb.tail = tuple(b.tail)
            eb.roll = b.roll
    arm_obj["posesynth_height"] = body.height
    arm_obj[SHAPE_PROP] = json.dumps(body.shape)
    return body
