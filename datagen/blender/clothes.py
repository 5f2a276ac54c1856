"""MakeHuman clothes in Blender: fitted garments skinned to the MakeHuman armature, the skin they cover hidden.

The fitting and the weights are computed without Blender (:mod:`datagen.bodies.clothes`); this
module makes the mesh objects. Each garment is, like the body (docs/bodies.md), a child of the
armature with an identity transform, an Armature modifier, one vertex group per bone of the rig
(weights summing to 1 per vertex), smooth shading, the ``.obj``'s UVs (``UVMap``) and a material
whose base colour is the item's ``.mhmat`` diffuse texture (decoded once per process and kept in
memory, :mod:`datagen.blender.images`). So :func:`datagen.blender.bodies.body_meshes` lists the
garments with the body, and the renderer gives them the person's pass index (mask), part ids and depth.

Frames: the fit is made in ``base.obj``'s frame (decimetres, Y up, front +Z) and mapped like the
body: ``p @ OBJ_TO_BLENDER.T + MakeHumanBody.translation`` (metres, Z up, front -Y, feet on z = 0).

Covered skin (:func:`hide_covered_skin`): the items' ``delete_verts`` (base-mesh indices, mapped
to the body's vertices through ``MakeHumanBody.source_index``) go into the body mesh's vertex group
:data:`HIDDEN_GROUP`, and an inverted Mask modifier removes them, and every face that uses one of
them, from what is rendered (MakeHuman's rule), so skin never pokes through; the mesh data keeps
its vertices. The modifier acts in renders only (``show_viewport`` off): the viewport depsgraph,
which Python's ``evaluated_get`` reads (the face landmarks index the posed body's vertices), keeps
every vertex.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path

import bpy
import numpy as np

from datagen.blender import compat
from datagen.blender.bodies import _add_armature_modifier, _set_weights, _shade_smooth
from datagen.blender.images import resident_image
from datagen.bodies import makehuman as ba
from datagen.bodies.assets import asset_path
from datagen.bodies.clothes import Clothes, clothes_weights, fit_clothes, hidden_body_vertices, load_clothes
from datagen.bodies.mh_shape import base_vertices
from datagen.bodies.obj import read_obj
from datagen.bodies.skins import read_mhmat

#: Vertex group of the body mesh holding the vertices the clothes hide.
HIDDEN_GROUP = "posesynth_hidden"
#: Name of the Mask modifier that hides them.
MASK_MODIFIER = "PoseSynthClothesMask"
#: Custom property of a garment object: its item name.
CLOTHES_PROP = "posesynth_clothes"


@lru_cache(maxsize=2)
def _makehuman(data_dir: str | None) -> tuple[ba.MakeHumanBody, np.ndarray, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """The MakeHuman body, ``base.obj``'s vertices (dm) and the rig's weights on base-mesh indices (cached)."""
    body = ba.load_makehuman(data_dir)
    base = base_vertices(data_dir)
    raw = ba.read_weights(asset_path(ba.MAKEHUMAN_FILES["weights"], data_dir))
    return body, base, {b.name: raw[b.name] for b in body.bones}


def texture_material(name: str, texture: Path, colour: Sequence[float], roughness: float = 0.5) -> bpy.types.Material:
    """A Principled material whose base colour is ``texture`` (through the mesh's UVs) times ``colour``
    (linear RGB). The image is decoded once per process and kept in memory
    (:func:`datagen.blender.images.resident_image`)."""
    mat = bpy.data.materials.new(name)
    compat.ensure_material_nodes(mat)
    nt = mat.node_tree
    bsdf = next(n for n in nt.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Roughness"].default_value = roughness
    image = resident_image(texture)
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = image
    tint = nt.nodes.new("ShaderNodeVectorMath")  # texture x colour, per channel
    tint.operation = "MULTIPLY"
    tint.inputs[1].default_value = tuple(float(c) for c in colour)
    nt.links.new(tex.outputs["Color"], tint.inputs[0])
    nt.links.new(tint.outputs["Vector"], bsdf.inputs["Base Color"])
    return mat


def _garment_mesh(name: str, item: Clothes, world: np.ndarray) -> bpy.types.Mesh:
    """Mesh data of a garment at ``world`` (metres) with the .obj's faces and UVs, smooth shaded."""
    obj = read_obj(item.obj_file)
    mesh = bpy.data.meshes.new(name)
    bounds = np.concatenate([[0], np.cumsum(obj.face_sizes)])
    faces = [obj.face_vertices[bounds[i]:bounds[i + 1]].tolist() for i in range(len(obj.face_sizes))]
    mesh.from_pydata(world.tolist(), [], faces)
    uvs = np.zeros((len(obj.face_vertices), 2))
    has = obj.face_uvs >= 0
    uvs[has] = obj.uvs[obj.face_uvs[has]]
    mesh.uv_layers.new(name="UVMap").data.foreach_set("uv", uvs.astype(np.float32).ravel())
    _shade_smooth(mesh)
    mesh.update()
    return mesh


def build_clothes(arm_obj: bpy.types.Object, names: Sequence[str], data_dir: str | Path | None = None,
                  base_vertices: np.ndarray | None = None, body: ba.MakeHumanBody | None = None,
                  collection: bpy.types.Collection | None = None, hide_skin: bool = True) -> list[bpy.types.Object]:
    """Fit the clothing items ``names`` to a MakeHuman body and make them the armature's children.

    ``arm_obj`` is a MakeHuman armature (:func:`datagen.blender.bodies.build_makehuman`, at its
    built size: the garments are placed in the body's build frame). ``base_vertices`` is the
    (19158, 3) base mesh the body was built from (``base.obj``'s frame, decimetres; default the
    raw ``base.obj``) and ``body`` its :class:`MakeHumanBody` (translation and weights; default
    the raw body): a shaped body passes both. With ``hide_skin`` the body's skin under the items is
    hidden (:func:`hide_covered_skin`). Returns the garment objects, in ``names`` order.
    """
    root = str(data_dir) if data_dir is not None else None
    default_body, default_base, weights = _makehuman(root)
    body = body or default_body
    base = default_base if base_vertices is None else np.asarray(base_vertices, dtype=np.float64)
    coll = collection if collection is not None else bpy.context.scene.collection
    items = [load_clothes(n, root) for n in names]
    out = []
    for item in items:
        world = fit_clothes(item, base) @ ba.OBJ_TO_BLENDER.T + body.translation
        name = f"{arm_obj.name}_{item.name}"
        mesh_obj = bpy.data.objects.new(name, _garment_mesh(name, item, world))
        coll.objects.link(mesh_obj)
        mesh_obj.parent = arm_obj
        _set_weights(mesh_obj, clothes_weights(item, weights))
        _add_armature_modifier(mesh_obj, arm_obj)
        mesh_obj.data.materials.append(clothes_material(item))
        mesh_obj[CLOTHES_PROP] = item.name
        out.append(mesh_obj)
    skin = [m for m in arm_obj.children if m.type == "MESH" and CLOTHES_PROP not in m] if hide_skin else []
    for mesh_obj in skin:
        hide_covered_skin(mesh_obj, items, body.source_index)
    return out


def clothes_material(item: Clothes) -> bpy.types.Material:
    """The item's material: its ``.mhmat`` diffuse texture times its diffuse colour (a grey one without a file)."""
    if item.material_file is None:
        mat = bpy.data.materials.new(f"{item.name}_clothes")
        compat.ensure_material_nodes(mat)
    else:
        spec = read_mhmat(item.material_file)
        mat = texture_material(f"{item.name}_clothes", spec.diffuse_texture, spec.diffuse_color, roughness=0.7)
    mat[CLOTHES_PROP] = item.name
    return mat


def hide_covered_skin(body_obj: bpy.types.Object, items: Sequence[Clothes], source_index: np.ndarray) -> int:
    """Hide the body vertices the ``items`` cover (and the faces using them) from renders; returns how many.

    ``source_index`` maps the body mesh's vertices to ``base.obj`` (``MakeHumanBody.source_index``).
    Replaces an earlier hiding on the same mesh; with no items the Mask modifier is removed.
    """
    group = body_obj.vertex_groups.get(HIDDEN_GROUP)
    if group is not None:
        body_obj.vertex_groups.remove(group)
    mod = body_obj.modifiers.get(MASK_MODIFIER)
    hidden = hidden_body_vertices(list(items), source_index)
    if len(hidden) == 0:
        if mod is not None:
            body_obj.modifiers.remove(mod)
        return 0
    group = body_obj.vertex_groups.new(name=HIDDEN_GROUP)
    group.add(hidden.tolist(), 1.0, "REPLACE")
    if mod is None:
        mod = body_obj.modifiers.new(MASK_MODIFIER, "MASK")
    mod.mode = "VERTEX_GROUP"
    mod.vertex_group = HIDDEN_GROUP
    mod.invert_vertex_group = True
    mod.show_viewport = False  # renders only: evaluated meshes keep their vertex ids (module docstring)
    mod.show_render = True
    return len(hidden)


def detach(garment: bpy.types.Object) -> None:
    """Unparent a garment and unhook its Armature modifier (a template that no body lists)."""
    garment.parent = None
    for mod in garment.modifiers:
        if mod.type == "ARMATURE":
            mod.object = None


def attach_copy(template: bpy.types.Object, arm_obj: bpy.types.Object,
                collection: bpy.types.Collection) -> bpy.types.Object:
    """A copy of a garment ``template`` (object, mesh and materials) worn by ``arm_obj``."""
    obj = template.copy()
    obj.data = template.data.copy()
    for slot in obj.material_slots:  # per-sample edits (the part split) never touch the template's
        if slot.material is not None:
            slot.material = slot.material.copy()
    collection.objects.link(obj)
    obj.parent = arm_obj
    _add_armature_modifier(obj, arm_obj)
    return obj


def refit(garment: bpy.types.Object, base_vertices: np.ndarray, translation: np.ndarray,
          data_dir: str | Path | None = None) -> None:
    """Move a garment's (rest) vertices onto another body shape: ``base_vertices`` is that body's (19158, 3)
    base mesh (``base.obj``'s frame, decimetres) and ``translation`` its ``MakeHumanBody.translation``
    (metres); a per-sample shape refits the copy of a template this way (weights and UVs stay)."""
    item = load_clothes(str(garment[CLOTHES_PROP]), str(data_dir) if data_dir is not None else None)
    world = fit_clothes(item, base_vertices) @ ba.OBJ_TO_BLENDER.T + np.asarray(translation, dtype=np.float64)
    garment.data.vertices.foreach_set("co", world.astype(np.float32).ravel())
    garment.data.update()


def source_index(data_dir: str | Path | None = None) -> np.ndarray:
    """``MakeHumanBody.source_index`` of the raw MakeHuman body (cached with the body)."""
    return _makehuman(str(data_dir) if data_dir is not None else None)[0].source_index


def items(names: Sequence[str], data_dir: str | Path | None = None) -> list[Clothes]:
    """The parsed items ``names`` (cached per process)."""
    return [load_clothes(n, str(data_dir) if data_dir is not None else None) for n in names]


def skin_meshes(meshes: list[bpy.types.Object]) -> list[bpy.types.Object]:
    """The body's own meshes among a body's meshes (the garments left out)."""
    return [m for m in meshes if CLOTHES_PROP not in m]


__all__ = [
    "CLOTHES_PROP",
    "HIDDEN_GROUP",
    "MASK_MODIFIER",
    "attach_copy",
    "build_clothes",
    "clothes_material",
    "detach",
    "hide_covered_skin",
    "items",
    "refit",
    "skin_meshes",
    "source_index",
    "texture_material",
]
