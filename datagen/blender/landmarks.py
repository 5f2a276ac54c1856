"""Face landmarks of a body in Blender: which definition applies, and their posed world positions.

Definitions (:mod:`datagen.bodies.landmarks`), first found wins, and the label's ``keypoint_source``
says which:

1. ``"body"``: the armature's :data:`~datagen.bodies.landmarks.LANDMARKS_PROP` (JSON), written by a
   builder that makes the mesh itself (the mannequin: points of its head surface by construction);
2. ``"bone_map"``: the body's bone map's ``"landmarks"`` section (MakeHuman, Quaternius, user rigs);
3. ``"none"``: neither: the body has no face keypoints (the label lists none; the COCO export writes
   the face keypoints with v = 0, unlabelled).

Posed positions are read from the evaluated (deformed) mesh of the depsgraph — what Cycles renders,
whatever the modifier stack — and taken to world space with the mesh object's matrix (metres,
Blender world, Z up).
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence

import bpy
import numpy as np

from datagen.bodies.bone_map import BoneMap
from datagen.bodies.landmarks import (
    LANDMARKS_PROP,
    MESH_NAME_PROP,
    Landmark,
    check_vertex_ids,
    landmark_points,
    load_landmarks,
)

_BLENDER_SUFFIX = re.compile(r"\.\d{3}$")


def body_landmarks(arm: bpy.types.Object, bone_map: BoneMap) -> tuple[dict[str, Landmark], str]:
    """The landmark definitions of body ``arm`` and where they came from (``"body"``, ``"bone_map"``, ``"none"``).

    Raises :class:`~datagen.bodies.landmarks.LandmarkError` for a malformed armature property.
    """
    prop = arm.get(LANDMARKS_PROP)
    if prop:
        where = f"armature {arm.name!r} property {LANDMARKS_PROP!r}"
        try:
            raw = json.loads(str(prop))
        except json.JSONDecodeError as exc:
            raw = f"<not JSON: {exc}>"
        return load_landmarks(raw, where), "body"
    if bone_map.landmarks:
        return dict(bone_map.landmarks), "bone_map"
    return {}, "none"


def mesh_key(obj: bpy.types.Object, arm: bpy.types.Object | None = None) -> str:
    """The name landmarks use for mesh object ``obj``: its :data:`MESH_NAME_PROP`, else its object name
    without Blender's ``.NNN`` suffix and without the armature's ``NAME_`` prefix."""
    if obj.get(MESH_NAME_PROP):
        return str(obj[MESH_NAME_PROP])
    name = _BLENDER_SUFFIX.sub("", obj.name)
    if arm is not None:
        prefix = _BLENDER_SUFFIX.sub("", arm.name) + "_"
        if name.startswith(prefix):
            name = name[len(prefix):]
    return name


def landmark_meshes(arm: bpy.types.Object, meshes: Sequence[bpy.types.Object]) -> dict[str | None, bpy.types.Object]:
    """Mesh name -> mesh object of a body (``None`` -> the mesh, when the body has exactly one)."""
    out: dict[str | None, bpy.types.Object] = {mesh_key(m, arm): m for m in meshes}
    if len(meshes) == 1:
        out[None] = meshes[0]
    return out


def posed_landmarks(arm: bpy.types.Object, meshes: Sequence[bpy.types.Object], landmarks: dict[str, Landmark],
                    where: str = "") -> np.ndarray:
    """(K, 3) world positions (metres) of ``landmarks`` on the body's evaluated (posed, deformed) meshes.

    Raises :class:`~datagen.bodies.landmarks.LandmarkError` (naming ``where``, e.g. the bone map file) when a
    landmark's mesh is missing or its vertex ids are out of range.
    """
    if not landmarks:
        return np.zeros((0, 3))
    by_name = landmark_meshes(arm, meshes)
    check_vertex_ids(landmarks, {k: len(m.data.vertices) for k, m in by_name.items()}, where or f"body {arm.name!r}")
    depsgraph = bpy.context.evaluated_depsgraph_get()
    world: dict[str | None, np.ndarray] = {}
    for key in {lm.mesh for lm in landmarks.values()}:
        obj = by_name[key]
        ob_eval = obj.evaluated_get(depsgraph)
        me = ob_eval.to_mesh()
        try:
            if len(me.vertices) != len(obj.data.vertices):
                raise ValueError(f"mesh {obj.name!r}: its modifiers change the vertex count "
                                 f"({len(obj.data.vertices)} -> {len(me.vertices)}); landmark ids need the same")
            co = np.empty(len(me.vertices) * 3, dtype=np.float32)
            me.vertices.foreach_get("co", co)
        finally:
            ob_eval.to_mesh_clear()
        mw = np.array(ob_eval.matrix_world, dtype=np.float64)
        world[key] = co.reshape(-1, 3).astype(np.float64) @ mw[:3, :3].T + mw[:3, 3]
    return landmark_points(landmarks, world)


def face_keypoints(arm: bpy.types.Object, meshes: Sequence[bpy.types.Object],
                   bone_map: BoneMap) -> tuple[list[str], np.ndarray, str]:
    """The posed body's face keypoints: (names in COCO order, (K, 3) world metres, source; see the module)."""
    landmarks, source = body_landmarks(arm, bone_map)
    where = f"bone map {bone_map.name!r} ({bone_map.path})" if source == "bone_map" else f"body {arm.name!r}"
    return list(landmarks), posed_landmarks(arm, meshes, landmarks, where), source
