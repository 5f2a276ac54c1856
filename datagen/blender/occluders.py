"""Occluders (Blender side): simple objects between the camera and the body, as planned.

:func:`datagen.dataset.scene_plan.plan_occluders` draws them; here each becomes a mesh (box, cylinder or
UV sphere) with its own Principled material, placed from the camera pose and the posed pelvis
(:func:`datagen.dataset.scene_plan.occluder_placement`, OpenCV camera frame), raised to stand on the floor
plane (z = 0) where they would reach below it. They are not the person:
``pass_index`` 0, so mask 0 and part 0 where they show, while the depth pass holds their surface and
the visibility of every joint they hide is 1 (:func:`datagen.dataset.labels.visibility`).
"""

from __future__ import annotations

from typing import Any

import bmesh
import bpy
import numpy as np

from datagen.blender import compat
from datagen.core.geometry import invert_rigid, transform_points
from datagen.dataset.scene_plan import occluder_placement


def _mesh(name: str, shape: str) -> bpy.types.Mesh:
    """A unit-sized mesh of ``shape`` centred on the origin (box edges 1, cylinder diameter and height 1,
    sphere diameter 1), scaled per occluder by its object."""
    bm = bmesh.new()
    if shape == "box":
        bmesh.ops.create_cube(bm, size=1.0)
    elif shape == "cylinder":
        bmesh.ops.create_cone(bm, cap_ends=True, segments=24, radius1=0.5, radius2=0.5, depth=1.0)
    else:
        bmesh.ops.create_uvsphere(bm, u_segments=24, v_segments=12, radius=0.5)
    mesh = bpy.data.meshes.new(name)
    bm.to_mesh(mesh)
    bm.free()
    for poly in mesh.polygons:
        poly.use_smooth = shape != "box"
    return mesh


def _material(name: str, colour: list[float], roughness: float) -> bpy.types.Material:
    mat = bpy.data.materials.new(name)
    compat.ensure_material_nodes(mat)
    bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Base Color"].default_value = (*colour, 1.0)
    bsdf.inputs["Roughness"].default_value = float(roughness)
    return mat


def place_occluders(scene: bpy.types.Scene, occluders: list[dict[str, Any]], world_to_camera: np.ndarray,
                    pelvis_world: np.ndarray) -> tuple[list[bpy.types.ID], list[dict[str, Any]]]:
    """Make the planned ``occluders`` for a camera at ``world_to_camera`` (OpenCV 4x4) and a pelvis at
    ``pelvis_world`` (metres). Returns the data blocks made (objects, meshes, materials: the caller removes
    them) and what the label records per occluder: ``shape``, ``size_m`` (after fitting), ``centre_world``
    and ``centre_cam`` (metres), ``yaw_deg``."""
    made: list[bpy.types.ID] = []
    info: list[dict[str, Any]] = []
    pelvis_cam = transform_points(world_to_camera, np.asarray(pelvis_world, dtype=np.float64)[None])[0]
    camera_to_world = invert_rigid(world_to_camera)
    for i, spec in enumerate(occluders):
        placed = occluder_placement(spec, pelvis_cam)
        if placed is None:
            continue
        centre_cam, size = placed
        centre = transform_points(camera_to_world, centre_cam[None])[0]
        if centre[2] < 0.5 * size[2]:  # never through the floor (z = 0): raised to stand on it
            centre[2] = 0.5 * size[2]
            centre_cam = transform_points(world_to_camera, centre[None])[0]
        mesh = _mesh(f"PoseSynthOccluder{i}", spec["shape"])
        mat = _material(f"PoseSynthOccluder{i}", spec["colour"], spec["roughness"])
        mesh.materials.append(mat)
        obj = bpy.data.objects.new(f"PoseSynthOccluder{i}", mesh)
        obj.location = tuple(float(x) for x in centre)
        obj.rotation_euler = (0.0, 0.0, float(spec["yaw"]))
        obj.scale = tuple(float(x) for x in size)
        obj.pass_index = 0
        scene.collection.objects.link(obj)
        made += [obj, mesh, mat]
        info.append({"shape": spec["shape"], "size_m": [float(x) for x in size],
                     "centre_world": [float(x) for x in centre], "centre_cam": [float(x) for x in centre_cam],
                     "yaw_deg": float(np.degrees(spec["yaw"]))})
    bpy.context.view_layer.update()
    return made, info
