"""The embedded default body in Blender: a procedural, rigged, skinned mannequin.

Built with the data API only (``bpy.data``, ``Mesh.from_pydata``); the one
operator used is the unavoidable ``object.mode_set`` to create edit bones,
wrapped so that it works in background mode whatever the active object,
selection or target collection. Geometry, proportions and skin weights come
from the bpy-free :mod:`datagen.bodies.body_model`; this module only hands them to
Blender.

Frames: the armature object sits at the world origin with an identity
transform, so armature space = world = the body model's frame (metres, Z up,
facing -Y, left = +X, feet on z = 0, T-pose).

What :func:`build_mannequin` makes:

* an armature object (returned) with the 31 CMU cgspeed bones: head = joint,
  tail = child joint or end point, ``use_connect`` where a child starts at its
  parent's tail, rolls from ``BodyModel.roll_axes`` (local Z to the front,
  ``-Y``; feet, toes and thumbs local Z up);
* its child mesh object (Armature modifier, parented, identity transform):
  one vertex group per bone (weights of a vertex sum to 1), an ``INT`` point
  attribute ``part_id`` (:data:`datagen.bodies.body_model.PART_IDS`, 1-based, 0 is
  free for the background of segmentation masks) and four material slots
  (:data:`datagen.bodies.body_model.MATERIAL_GROUPS`: skin, upper clothing, lower
  clothing, shoes);
* custom properties on the armature object: ``posesynth_body = "mannequin"``,
  ``posesynth_height`` (m), ``posesynth_seed`` (int; -1 when the proportions
  were not drawn from an int seed), ``posesynth_proportions`` (JSON of the
  proportion factors, enough to rebuild the same body), ``posesynth_landmarks``
  (JSON: the face landmarks of :func:`datagen.bodies.body_mesh.face_landmarks`, in the
  bone-map ``"landmarks"`` grammar) and on the mesh object
  ``posesynth_parts`` / ``posesynth_material_groups`` (JSON lists).
"""

from __future__ import annotations

import json
from collections.abc import Sequence

import bpy
import numpy as np

from datagen.blender import compat
from datagen.blender.context import edit_mode
from datagen.bodies.appearance import sample_appearance
from datagen.bodies.body_mesh import BodyMesh, build_body_mesh
from datagen.bodies.body_model import DEFAULT_HEIGHT, MATERIAL_GROUPS, PART_NAMES, BodyModel, make_body_model
from datagen.bodies.landmarks import LANDMARKS_PROP, landmarks_to_json

#: Value of the ``posesynth_body`` custom property of a mannequin armature.
BODY_KIND = "mannequin"

#: Base colours (linear RGB) of a freshly built mannequin, before :func:`apply_appearance`.
DEFAULT_COLOURS: dict[str, tuple[float, float, float]] = {
    "skin": (0.60, 0.42, 0.32),
    "upper_clothing": (0.20, 0.28, 0.45),
    "lower_clothing": (0.10, 0.10, 0.12),
    "shoes": (0.03, 0.03, 0.03),
}


def _create_bones(arm_obj: bpy.types.Object, body: BodyModel) -> None:
    arm = arm_obj.data
    with edit_mode(arm_obj):
        ebs = []
        for i, name in enumerate(body.joint_names):
            eb = arm.edit_bones.new(name)
            eb.head = tuple(body.joints[i])
            eb.tail = tuple(body.tails[i])
            eb.align_roll(tuple(body.roll_axes[i]))
            eb.use_deform = True
            ebs.append(eb)
        for i, p in enumerate(body.parents):
            if p >= 0:
                ebs[i].parent = ebs[p]
                ebs[i].use_connect = body.connected[i]


def _new_material(name: str, group: str) -> bpy.types.Material:
    mat = bpy.data.materials.new(name)
    compat.ensure_material_nodes(mat)
    mat["posesynth_material_group"] = group
    _set_colour(mat, DEFAULT_COLOURS[group], 0.5)
    return mat


def _principled(mat: bpy.types.Material) -> bpy.types.Node | None:
    if mat.node_tree is None:
        return None
    for node in mat.node_tree.nodes:
        if node.type == "BSDF_PRINCIPLED":
            return node
    return None


def _set_colour(mat: bpy.types.Material, rgb: Sequence[float], roughness: float) -> None:
    """Set a material's base colour (linear RGB) and roughness, in its Principled BSDF and viewport colour."""
    rgba = (float(rgb[0]), float(rgb[1]), float(rgb[2]), 1.0)
    node = _principled(mat)
    if node is not None:
        node.inputs["Base Color"].default_value = rgba
        node.inputs["Roughness"].default_value = float(roughness)
    mat.diffuse_color = rgba
    mat.roughness = float(roughness)


def _create_mesh_object(name: str, mesh: BodyMesh) -> bpy.types.Object:
    me = bpy.data.meshes.new(name)
    me.from_pydata(mesh.vertices.tolist(), [], mesh.faces)
    me.polygons.foreach_set("use_smooth", [True] * len(me.polygons))
    me.polygons.foreach_set("material_index", mesh.face_materials.tolist())
    attr = me.attributes.new("part_id", "INT", "POINT")
    attr.data.foreach_set("value", mesh.part_ids.tolist())
    me.update()
    obj = bpy.data.objects.new(name, me)
    for b, bone in enumerate(mesh.bone_names):
        vg = obj.vertex_groups.new(name=bone)
        col = mesh.weights[:, b]
        idx = np.flatnonzero(col > 0.0)
        if len(idx) == 0:
            continue
        values = col[idx].astype(np.float32)
        for w in np.unique(values):
            vg.add(idx[values == w].tolist(), float(w), "REPLACE")
    obj["posesynth_parts"] = json.dumps(list(PART_NAMES))
    obj["posesynth_material_groups"] = json.dumps(list(MATERIAL_GROUPS))
    return obj


def build_mannequin(name: str = "Mannequin", height: float = DEFAULT_HEIGHT,
                    rng: np.random.Generator | int | None = None,
                    collection: bpy.types.Collection | None = None, detail: float = 1.0) -> bpy.types.Object:
    """Create the rigged, skinned mannequin and return its armature object.

    Args:
        name: name of the armature object and data; the mesh object is ``name + "_mesh"``, the materials
            ``name + "_" + group``.
        height: standing height in metres (1.4 to 2.1, ``ValueError`` otherwise).
        rng: ``None`` for the average body; a ``numpy.random.Generator`` or int seed to vary the proportions
            (see :func:`datagen.bodies.body_model.make_body_model`).
        collection: where to link both objects (default: the context scene's master collection).
        detail: mesh resolution multiplier (1.0: about 9k vertices).

    Returns:
        The armature object, at the world origin; the mesh is its child with an Armature modifier.
    """
    body = make_body_model(height, rng)
    mesh = build_body_mesh(body, detail=detail)
    if collection is None:
        collection = bpy.context.scene.collection

    arm_data = bpy.data.armatures.new(name)
    arm_obj = bpy.data.objects.new(name, arm_data)
    name = arm_obj.name  # Blender adds ".001" when the name is taken; derived names follow it
    collection.objects.link(arm_obj)
    _create_bones(arm_obj, body)
    arm_obj.show_in_front = True

    mesh_obj = _create_mesh_object(f"{name}_mesh", mesh)
    collection.objects.link(mesh_obj)
    for group in MATERIAL_GROUPS:
        mesh_obj.data.materials.append(_new_material(f"{name}_{group}", group))
    mesh_obj.parent = arm_obj
    mod = mesh_obj.modifiers.new("Armature", "ARMATURE")
    mod.object = arm_obj
    mod.use_vertex_groups = True
    mod.use_bone_envelopes = False

    arm_obj["posesynth_body"] = BODY_KIND
    arm_obj["posesynth_height"] = float(body.height)
    arm_obj["posesynth_seed"] = -1 if body.seed is None else int(body.seed)
    arm_obj["posesynth_proportions"] = json.dumps(body.factors, sort_keys=True)
    arm_obj[LANDMARKS_PROP] = json.dumps(landmarks_to_json(mesh.landmarks))
    return arm_obj


def mannequin_mesh(obj: bpy.types.Object) -> bpy.types.Object:
    """The mesh object of a mannequin, given its armature object (or the mesh object itself)."""
    if obj.type == "MESH":
        return obj
    for child in obj.children:
        if child.type == "MESH" and any(m.type == "ARMATURE" and m.object == obj for m in child.modifiers):
            return child
    raise ValueError(f"{obj.name!r} has no skinned mesh child")


def apply_appearance(obj: bpy.types.Object, rng: np.random.Generator | int) -> dict[str, list[float]]:
    """Set the mannequin's material colours from ``rng``: skin tone and random clothing and shoes.

    Args:
        obj: the mannequin's armature object (or its mesh object).
        rng: a ``numpy.random.Generator``, or an int seed (stored as ``posesynth_appearance_seed``; the
            stream is independent of the one the same seed gives the body's proportions). See
            :func:`datagen.bodies.appearance.sample_appearance` for the distributions.

    Returns:
        ``{group: [r, g, b]}`` linear-RGB base colours per material group, also stored (JSON) as the
        armature's ``posesynth_appearance`` custom property, with ``skin_tone_t`` (Monk scale position)
        and ``roughness``.
    """
    seed = int(rng) if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool) else None
    look = sample_appearance(rng)
    mesh_obj = mannequin_mesh(obj)
    arm_obj = mesh_obj.parent if mesh_obj.parent is not None else mesh_obj
    for mat in mesh_obj.data.materials:
        if mat is None:
            continue
        group = mat.get("posesynth_material_group")
        if group in look.colours:
            _set_colour(mat, look.colours[group], look.roughness[group])
    out = {g: [float(c) for c in rgb] for g, rgb in look.colours.items()}
    record: dict[str, object] = dict(out)
    record["skin_tone_t"] = look.skin_tone_t
    record["roughness"] = dict(look.roughness)
    arm_obj["posesynth_appearance"] = json.dumps(record, sort_keys=True)
    if seed is not None:
        arm_obj["posesynth_appearance_seed"] = seed
    return out
