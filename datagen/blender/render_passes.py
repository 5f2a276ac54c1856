"""Render passes through the compositor: EXR file outputs, reading them back, the part-label material and settings."""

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
    "read_exr",
]
