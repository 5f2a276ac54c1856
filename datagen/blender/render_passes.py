"""Render passes through the compositor: EXR file outputs, reading them back, and the part labels.

Part labels come one of two ways. Bodies whose materials were split by part
(:func:`split_materials_by_part`: every material of a person mesh carries the part id as its
``pass_index``) get them from the beauty render's Material Index pass, at no extra cost;
any other scene from a second 1-sample render with an emission override of the ``part_id``
attribute (:func:`_label_render_settings`). Both read the surface that the pixel-centre
sample hits, so they give the same labels.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import bpy
import numpy as np

from datagen.blender import compat
from datagen.blender.render_setup import _SOCKETS, LABEL_MATERIAL

# =========================================================================== pass output and input


def read_exr(path: str | Path) -> np.ndarray:
    """(H, W, 4) float32 pixels of an EXR, top row first, exactly as stored (Blender's loader).

    Single-channel files come back with the value in R, G and B and alpha 1.
    """
    img = bpy.data.images.load(str(path), check_existing=False)
    try:
        img.colorspace_settings.is_data = True
        w, h = img.size
        buf = np.empty(w * h * img.channels, dtype=np.float32)
        img.pixels.foreach_get(buf)
        arr = buf.reshape(h, w, img.channels)[::-1]
        if img.channels < 4:
            arr = np.concatenate([arr, np.ones((h, w, 4 - img.channels), np.float32)], axis=-1)
        return np.ascontiguousarray(arr)
    finally:
        bpy.data.images.remove(img)


def _socket(node: bpy.types.Node, key: str) -> bpy.types.NodeSocket:
    for name in _SOCKETS[key]:
        sock = node.outputs.get(name)
        if sock is not None:
            return sock
    raise KeyError(f"Render Layers node has none of {_SOCKETS[key]} (pass {key!r} not enabled?)")


def _add_file_input(node: bpy.types.Node, name: str, is_colour: bool) -> bpy.types.NodeSocket:
    """Add an input to a File Output node (file_slots before 5.0, file_output_items from 5.0)."""
    if hasattr(node, "file_output_items"):
        node.file_output_items.new("RGBA" if is_colour else "FLOAT", name)
        return node.inputs[name]
    node.file_slots.new(name)
    return node.inputs[-1]


@contextmanager
def _compositor(scene: bpy.types.Scene) -> Iterator[Any]:
    """The scene's compositor tree, enabled for the duration; afterwards the previous state.

    Before 5.0 ``scene.use_nodes`` is restored (the tree Blender created with its default nodes
    stays, unused); from 5.0 a node group created here is unassigned and removed again.
    """
    group_api = hasattr(scene, "compositing_node_group")
    prev_group = scene.compositing_node_group if group_api else None
    prev_use_nodes = None if group_api else scene.use_nodes
    prev_use_compositing = scene.render.use_compositing
    tree = compat.compositor_tree(scene, create=True)
    scene.render.use_compositing = True
    try:
        yield tree
    finally:
        scene.render.use_compositing = prev_use_compositing
        if group_api:
            if prev_group is None and scene.compositing_node_group is not None:
                created = scene.compositing_node_group
                scene.compositing_node_group = None
                if created.users == 0:
                    bpy.data.node_groups.remove(created)
        elif prev_use_nodes is not None:
            scene.use_nodes = prev_use_nodes


@contextmanager
def _pass_files(scene: bpy.types.Scene, view_layer: bpy.types.ViewLayer, directory: str,
                keys: Sequence[str]) -> Iterator[None]:
    """While active, every render writes ``keys`` (see ``_SOCKETS``) as float32 single-layer EXRs.

    A Render Layers node feeds a File Output node (added to the scene's compositor and removed
    afterwards, with the view layer's pass flags restored); files are ``directory/ps_KEY_[frame].exr``
    (before 5.0 Blender appends the frame number), read by :func:`_collect`.
    """
    flags = {"depth": "use_pass_z", "object_index": "use_pass_object_index",
             "material_index": "use_pass_material_index"}
    prev = {f: getattr(view_layer, f) for f in flags.values()}
    for key, flag in flags.items():
        if key in keys:
            setattr(view_layer, flag, True)
    with _compositor(scene) as tree:
        rl = tree.nodes.new("CompositorNodeRLayers")
        fo = tree.nodes.new("CompositorNodeOutputFile")
        try:
            rl.scene = scene
            rl.layer = view_layer.name
            compat.set_image_format(fo.format, "OPEN_EXR", color_depth="32", color_mode="RGBA", exr_codec="NONE")
            if hasattr(fo, "file_output_items"):
                fo.directory = directory
                fo.file_name = ""
                fo.file_output_items.clear()
            else:
                fo.base_path = directory
                fo.file_slots.clear()
            for key in keys:
                sock = _add_file_input(fo, f"ps_{key}_", key == "rgb")
                tree.links.new(_socket(rl, key), sock)
            yield
        finally:
            tree.nodes.remove(fo)
            tree.nodes.remove(rl)
            for flag, value in prev.items():
                setattr(view_layer, flag, value)


def _collect(directory: str, keys: Sequence[str]) -> dict[str, np.ndarray]:
    """Read and delete the EXRs the File Output node wrote (``ps_KEY_[frame].exr``)."""
    out = {}
    for key in keys:
        files = sorted(Path(directory).glob(f"ps_{key}_*.exr"))
        if len(files) != 1:
            raise RuntimeError(f"render: expected one EXR for pass {key!r} in {directory}, found "
                               f"{[f.name for f in files]} (compositor File Output did not run?)")
        out[key] = read_exr(files[0])
        files[0].unlink()
    return out


def _render(scene: bpy.types.Scene) -> float:
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=False, scene=scene.name)
    return time.perf_counter() - t0


# =========================================================================== person indices and part labels

#: Custom property (on a mesh object) marking that its materials' ``pass_index`` is its part id.
PART_MATERIALS_PROP = "posesynth_part_materials"


def face_values(mesh: bpy.types.Mesh, attribute: str) -> np.ndarray:
    """(F,) int64 value of an integer attribute per face: a FACE attribute as stored, a POINT
    attribute as the majority over the face's corners (lowest value on a tie)."""
    attr = mesh.attributes.get(attribute)
    if attr is None:
        raise KeyError(f"mesh {mesh.name!r} has no attribute {attribute!r}")
    n = len(attr.data)
    values = np.zeros(n, dtype=np.int32)
    attr.data.foreach_get("value", values)
    if attr.domain == "FACE":
        return values.astype(np.int64)
    if attr.domain != "POINT":
        raise ValueError(f"mesh {mesh.name!r}: attribute {attribute!r} is on the {attr.domain} domain "
                         "(need FACE or POINT)")
    return face_majority(mesh, values)


def face_majority(mesh: bpy.types.Mesh, vertex_values: np.ndarray) -> np.ndarray:
    """(F,) int64: per face, the most frequent of its corners' vertex values (lowest on a tie)."""
    corners = np.zeros(len(mesh.loops), dtype=np.int64)
    mesh.loops.foreach_get("vertex_index", corners)
    starts = np.zeros(len(mesh.polygons), dtype=np.int64)
    mesh.polygons.foreach_get("loop_start", starts)
    face_of_corner = np.repeat(np.arange(len(mesh.polygons)), np.diff(np.append(starts, len(corners))))
    v = np.asarray(vertex_values)[corners].astype(np.int64)
    offset = v.min(initial=0)
    votes = np.zeros((len(mesh.polygons), int(v.max(initial=0) - offset) + 1), dtype=np.int64)
    np.add.at(votes, (face_of_corner, v - offset), 1)
    return votes.argmax(axis=1) + offset


def split_materials_by_part(mesh_obj: bpy.types.Object, attribute: str = "part_id") -> list[bpy.types.Material]:
    """Give every (material, part) pair among the mesh's faces its own material, ``pass_index`` = part.

    The copies keep the node trees of the originals (the image does not change); faces are
    reassigned to them, and the mesh object is marked (:data:`PART_MATERIALS_PROP`) so that
    the renderer reads its part labels from the Material Index pass. A face without a
    material gets a plain default one. Do this after the appearance is final (the copies
    do not follow later edits of the originals). Returns the new materials (the caller owns
    them; the originals are no longer used by this mesh).
    """
    mesh = mesh_obj.data
    part = face_values(mesh, attribute)
    if part.size and (part.min() < 0 or part.max() > 32767):
        raise ValueError(f"mesh {mesh.name!r}: attribute {attribute!r} must hold part ids in [0, 32767]")
    slot = np.zeros(len(mesh.polygons), dtype=np.int64)
    mesh.polygons.foreach_get("material_index", slot)
    old = [s.material for s in mesh_obj.material_slots]
    slot = np.clip(slot, 0, max(len(old) - 1, 0))
    keys, new_index = np.unique(slot * 65536 + part, return_inverse=True)
    new = []
    for s, p in zip(keys // 65536, keys % 65536, strict=True):
        src = old[int(s)] if old else None
        mat = src.copy() if src is not None else bpy.data.materials.new(f"{mesh_obj.name}_default")
        mat.name = f"{src.name if src is not None else mesh_obj.name}_part{int(p)}"
        mat.pass_index = int(p)
        new.append(mat)
    mesh.materials.clear()
    for mat in new:
        mesh.materials.append(mat)
    mesh.polygons.foreach_set("material_index", np.asarray(new_index, dtype=np.int32).reshape(-1))
    mesh.update()
    mesh_obj[PART_MATERIALS_PROP] = True
    return new


def parts_in_material_index(persons: Sequence[bpy.types.Object] | None) -> bool:
    """Whether every renderable object of ``persons`` has its part ids as material pass indices."""
    if not persons:
        return False
    objs = [o for p in persons for o in _mesh_objects(p)]
    return bool(objs) and all(bool(o.get(PART_MATERIALS_PROP, False)) for o in objs)



def _mesh_objects(obj: bpy.types.Object) -> list[bpy.types.Object]:
    """The renderable objects of a person: the object itself and all its descendants."""
    out = [obj] if obj.type in {"MESH", "CURVE", "SURFACE", "META", "FONT", "CURVES"} else []
    for child in obj.children:
        out += _mesh_objects(child)
    return out


@contextmanager
def _person_indices(scene: bpy.types.Scene, persons: Sequence[bpy.types.Object] | None) -> Iterator[None]:
    """With ``persons``: person k (1-based) and its descendants get pass_index k, every other object 0."""
    if persons is None:
        yield
        return
    prev = {o.name: o.pass_index for o in scene.objects}
    try:
        for o in scene.objects:
            o.pass_index = 0
        for k, person in enumerate(persons, start=1):
            for o in _mesh_objects(person):
                o.pass_index = k
        yield
    finally:
        for o in scene.objects:
            if o.name in prev:
                o.pass_index = prev[o.name]


def _label_material(part_attribute: str) -> bpy.types.Material:
    """Emission-only material: colour = (attribute ``part_attribute``, object pass index, 0), strength 1."""
    mat = bpy.data.materials.new(LABEL_MATERIAL)  # always a fresh one (removed after the render)
    compat.ensure_material_nodes(mat)
    nt = mat.node_tree
    nt.nodes.clear()
    attr = nt.nodes.new("ShaderNodeAttribute")
    attr.attribute_type = "GEOMETRY"
    attr.attribute_name = part_attribute
    info = nt.nodes.new("ShaderNodeObjectInfo")
    comb = nt.nodes.new("ShaderNodeCombineXYZ")
    emit = nt.nodes.new("ShaderNodeEmission")
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(attr.outputs["Fac"], comb.inputs[0])
    nt.links.new(info.outputs["Object Index"], comb.inputs[1])
    nt.links.new(comb.outputs[0], emit.inputs["Color"])
    emit.inputs["Strength"].default_value = 1.0
    nt.links.new(emit.outputs[0], out.inputs["Surface"])
    return mat


@contextmanager
def _label_render_settings(scene: bpy.types.Scene, view_layer: bpy.types.ViewLayer,
                           part_attribute: str) -> Iterator[None]:
    """1 sample, no denoising, transparent film, no bounces, every surface emitting its labels."""
    cyc, render = scene.cycles, scene.render
    saved = {"samples": cyc.samples, "use_denoising": cyc.use_denoising, "max_bounces": cyc.max_bounces,
             "use_adaptive_sampling": cyc.use_adaptive_sampling}
    prev_film, prev_override = render.film_transparent, view_layer.material_override
    mat = _label_material(part_attribute)
    try:
        cyc.samples, cyc.use_denoising, cyc.max_bounces, cyc.use_adaptive_sampling = 1, False, 0, False
        render.film_transparent = True
        view_layer.material_override = mat
        yield
    finally:
        for k, v in saved.items():
            setattr(cyc, k, v)
        render.film_transparent = prev_film
        view_layer.material_override = prev_override
        bpy.data.materials.remove(mat)

__all__ = [
    "PART_MATERIALS_PROP",
    "face_majority",
    "face_values",
    "parts_in_material_index",
    "read_exr",
    "split_materials_by_part",
]
