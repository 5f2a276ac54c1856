"""Asset bodies in Blender: MakeHuman and Quaternius, built reproducibly from the CC0 files in the data directory.

The asset files are read from the data directory (:func:`datagen.core.paths.data_dir`,
``$POSESYNTH_DATA_DIR``) and never copied into the project; bodies are built at
set-up time or when needed (``blend_templates/build_bodies.py`` saves them as
``.blend`` files). Parsing and every computation that needs no Blender live in
the bpy-free :mod:`datagen.bodies.makehuman`; this module hands the results to
Blender with the data API. The operators used are ``object.mode_set`` (edit bones
can only be made in edit mode; :func:`datagen.blender.context.edit_mode` makes it
work in background mode whatever the active object or selection) and, for
Quaternius, Blender's bundled glTF importer.

Frames and units of every body built here (as for the mannequin):

* the armature object sits at the world origin with an identity transform
  (armature space = world), metres, Z up, the body faces -Y, its left is +X;
* the lowest mesh vertex is at z = 0, the root bone's head (the pelvis bone)
  at x = y = 0;
* the mesh objects are children of the armature with identity transforms, an
  Armature modifier, one vertex group per deforming bone, the weights of each
  vertex summing to 1;
* no animation data; the pose is the rest pose. MakeHuman rests in its A-pose
  (:func:`apply_tpose` turns it into MPFB's T-pose); Quaternius rests in a T-pose.

Each armature object carries the custom properties ``posesynth_body`` (the kind:
``"makehuman"``, ``"quaternius"``), ``posesynth_bone_map`` (name of its bone map
in ``datagen/bodies/bone_maps``), ``posesynth_height`` (metres) and
``posesynth_assets`` (JSON list of the asset files used, relative to the data
directory).
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import addon_utils
import bpy
import numpy as np
from mathutils import Matrix, Vector

from datagen.blender import compat
from datagen.blender.context import edit_mode
from datagen.bodies import makehuman as ba
from datagen.bodies.assets import BodyAssetError, asset_path
from datagen.bodies.bone_map import BODY_PROP, BONE_MAP_DIR, BONE_MAP_PROP, BoneMap, load_bone_map
from datagen.bodies.gltf import QUATERNIUS_FILE, GltfSkeleton, read_gltf_skeleton
from datagen.bodies.landmarks import MESH_NAME_PROP
from datagen.bodies.mh_shape import MacroShape

#: Bone maps of the asset bodies.
MAKEHUMAN_BONE_MAP = ba.BONE_MAP
QUATERNIUS_BONE_MAP = "quaternius"

#: Options passed to Blender's glTF importer when it has them (feature detection, not versions).
GLTF_IMPORT_OPTIONS: dict[str, Any] = {
    "import_shading": "NORMALS",
    "bone_heuristic": "BLENDER",
    "guess_original_bind_pose": True,
    "disable_bone_shape": True,  # 4.2+: otherwise an "Icosphere" bone shape is added
    "import_scene_as_collection": False,
    "import_select_created_objects": False,
}

BodyBuilder = Callable[..., bpy.types.Object]


@dataclass(frozen=True)
class BodyKind:
    """A registered body kind: ``builder(data_dir=..., name=..., collection=..., **kwargs)`` -> armature object."""

    kind: str
    builder: BodyBuilder
    bone_map: str | None
    default_name: str


_REGISTRY: dict[str, BodyKind] = {}


def register_body(kind: str, builder: BodyBuilder, bone_map: str | None = None,
                  default_name: str | None = None) -> None:
    """Make ``build_body(kind)`` call ``builder``; it then sets ``posesynth_body``/``posesynth_bone_map``.

    ``bone_map`` is a bone-map name (``datagen/bodies/bone_maps/NAME.json``) or ``None``
    when the body has none yet. Registering a kind again replaces it.
    """
    _REGISTRY[kind] = BodyKind(kind, builder, bone_map, default_name or kind.capitalize())


def body_kinds() -> list[str]:
    """The kinds :func:`build_body` knows."""
    return list(_REGISTRY)


def build_body(kind: str, data_dir: str | Path | None = None, name: str | None = None,
               collection: bpy.types.Collection | None = None, **kwargs: Any) -> bpy.types.Object:
    """Build a body of ``kind`` (``"mannequin"``, ``"makehuman"``, ``"quaternius"``) in the current scene.

    ``data_dir`` is the data directory with the asset files (default
    :func:`datagen.core.paths.data_dir`; the mannequin needs none), ``name`` the
    armature object's name (default per kind), ``collection`` where the objects
    are linked (default: the scene's master collection). Extra keyword arguments
    go to the kind's builder. Returns the armature object.
    """
    if kind not in _REGISTRY:
        raise ValueError(f"unknown body kind {kind!r}; known: {body_kinds()}")
    entry = _REGISTRY[kind]
    arm_obj = entry.builder(data_dir=data_dir, name=name or entry.default_name, collection=collection, **kwargs)
    arm_obj[BODY_PROP] = kind
    if entry.bone_map is not None:
        arm_obj[BONE_MAP_PROP] = entry.bone_map
    return arm_obj


# --------------------------------------------------------------------------- helpers


def _target_collection(collection: bpy.types.Collection | None) -> bpy.types.Collection:
    return collection if collection is not None else bpy.context.scene.collection


def _relink(obj: bpy.types.Object, collection: bpy.types.Collection) -> None:
    for c in list(obj.users_collection):
        if c != collection:
            c.objects.unlink(obj)
    if obj.name not in collection.objects:
        collection.objects.link(obj)


def _shade_smooth(mesh: bpy.types.Mesh) -> None:
    if hasattr(mesh, "shade_smooth"):  # 4.1+
        mesh.shade_smooth()
    else:
        mesh.polygons.foreach_set("use_smooth", np.ones(len(mesh.polygons), dtype=bool))


def _add_armature_modifier(mesh_obj: bpy.types.Object, arm_obj: bpy.types.Object) -> None:
    mod = next((m for m in mesh_obj.modifiers if m.type == "ARMATURE"), None)
    if mod is None:
        mod = mesh_obj.modifiers.new("Armature", "ARMATURE")
    mod.object = arm_obj
    mod.use_vertex_groups = True
    mod.use_bone_envelopes = False


def _set_weights(mesh_obj: bpy.types.Object, weights: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> None:
    """One vertex group per bone (in ``weights`` order); vertices with equal weights are added in one call."""
    for bone, (idx, w) in weights.items():
        vg = mesh_obj.vertex_groups.new(name=bone)
        if len(idx) == 0:
            continue
        values, inverse = np.unique(w, return_inverse=True)
        order = np.argsort(inverse, kind="stable")
        bounds = np.searchsorted(inverse[order], np.arange(len(values) + 1))
        for k, value in enumerate(values):
            members = idx[order[bounds[k]:bounds[k + 1]]]
            vg.add(members.tolist(), float(value), "REPLACE")


def vertex_weights(mesh_obj: bpy.types.Object, bone_names: Sequence[str]) -> np.ndarray:
    """Dense (V, len(bone_names)) weights of the mesh's vertex groups named like bones (others ignored)."""
    col = {vg.index: bone_names.index(vg.name) for vg in mesh_obj.vertex_groups if vg.name in bone_names}
    W = np.zeros((len(mesh_obj.data.vertices), len(bone_names)))
    for v in mesh_obj.data.vertices:
        for g in v.groups:
            j = col.get(g.group)
            if j is not None:
                W[v.index, j] += g.weight
    return W


def _normalise_weights(mesh_obj: bpy.types.Object, bone_names: Sequence[str]) -> int:
    """Rescale each vertex's bone weights to sum to 1; returns how many vertices were changed."""
    W = vertex_weights(mesh_obj, bone_names)
    total = W.sum(axis=1)
    fix = np.flatnonzero((total > 0) & (np.abs(total - 1.0) > 1e-6))
    groups = {vg.name: vg for vg in mesh_obj.vertex_groups}
    for i in fix:
        for j in np.flatnonzero(W[i]):
            groups[bone_names[j]].add([int(i)], float(W[i, j] / total[i]), "REPLACE")
    return len(fix)


def _tag(arm_obj: bpy.types.Object, meshes: Sequence[bpy.types.Object], files: Sequence[str]) -> None:
    zs = [float(z) for m in meshes for z in (_coords(m)[:, 2].min(), _coords(m)[:, 2].max())]
    arm_obj["posesynth_height"] = max(zs) - min(zs)
    arm_obj["posesynth_assets"] = json.dumps(list(files))
    arm_obj.show_in_front = True


def _coords(mesh_obj: bpy.types.Object) -> np.ndarray:
    co = np.empty(len(mesh_obj.data.vertices) * 3, dtype=np.float32)
    mesh_obj.data.vertices.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def body_meshes(arm_obj: bpy.types.Object) -> list[bpy.types.Object]:
    """The mesh objects deformed by ``arm_obj`` (its children with an Armature modifier on it), by name."""
    return sorted((c for c in arm_obj.children if c.type == "MESH"
                   and any(m.type == "ARMATURE" and m.object == arm_obj for m in c.modifiers)),
                  key=lambda o: o.name)


def bone_map_of(arm_obj: bpy.types.Object) -> BoneMap:
    """The bone map named by the armature's ``posesynth_bone_map`` property."""
    name = arm_obj.get(BONE_MAP_PROP)
    if not name:
        raise ValueError(f"{arm_obj.name!r} has no {BONE_MAP_PROP!r} custom property")
    return load_bone_map(str(name))


# --------------------------------------------------------------------------- poses


def clear_pose(arm_obj: bpy.types.Object) -> None:
    """Put every pose bone back to its rest pose (identity ``matrix_basis``)."""
    for pb in arm_obj.pose.bones:
        pb.matrix_basis = Matrix.Identity(4)


def set_pose_rotations(arm_obj: bpy.types.Object, rotations: Mapping[str, Sequence[float]],
                       reset: bool = True) -> None:
    """Set pose bones to XYZ Euler rotations (radians, each bone's rest frame), e.g. an MPFB pose file.

    Bones not in ``rotations`` are put back to rest when ``reset``. Raises
    ``KeyError`` listing the bones the armature lacks.
    """
    missing = sorted(b for b in rotations if b not in arm_obj.pose.bones)
    if missing:
        raise KeyError(f"{arm_obj.name!r} has no pose bones {missing}")
    if reset:
        clear_pose(arm_obj)
    for bone, euler in rotations.items():
        pb = arm_obj.pose.bones[bone]
        pb.rotation_mode = "XYZ"
        pb.rotation_euler = tuple(float(a) for a in euler)


def apply_tpose(arm_obj: bpy.types.Object, data_dir: str | Path | None = None) -> dict[str, tuple[float, ...]]:
    """Pose the body in the T-pose its bone map's ``rest_pose`` gives (nothing when the rest is a T-pose).

    Returns the rotations applied (bone -> XYZ Euler, radians); ``{}`` for a body
    whose rest pose already is a T-pose (the pose is then cleared to rest).
    """
    bone_map = bone_map_of(arm_obj)
    path = bone_map.rest_pose_path(data_dir)
    rotations = ba.read_pose(path) if path is not None else {}
    set_pose_rotations(arm_obj, rotations)
    return dict(rotations)


# --------------------------------------------------------------------------- MakeHuman


def build_makehuman(data_dir: str | Path | None = None, name: str = "MakeHuman",
                    collection: bpy.types.Collection | None = None,
                    shape: MacroShape | None = None) -> bpy.types.Object:
    """Build the MakeHuman body (hm08 base mesh, MPFB cmu_mb rig and weights) in the current scene.

    Body vertices only (13380; helper geometry and joint cubes dropped), rest
    in the base mesh's A-pose, 31 bones named as in ``rig.cmu_mb.json`` placed at
    the joint-cube centroids with the rig's rolls. Frames as in the module
    docstring. Raises :class:`datagen.bodies.assets.MissingAssetError` naming a
    missing file and the data directory, and
    :class:`datagen.bodies.assets.BodyAssetError` when the rig and the weights
    disagree (the bones are listed). ``shape`` (:class:`datagen.bodies.mh_shape.MacroShape`)
    applies the macro targets, bones re-fitted (``posesynth_shape`` records it as JSON).
    """
    body = ba.load_makehuman(data_dir, shape)
    bone_map = load_bone_map(MAKEHUMAN_BONE_MAP)
    bone_map.check_bones([b.name for b in body.bones], where="MakeHuman rig vs ")
    coll = _target_collection(collection)

    arm = bpy.data.armatures.new(name)
    arm_obj = bpy.data.objects.new(name, arm)
    name = arm_obj.name
    coll.objects.link(arm_obj)
    with edit_mode(arm_obj):
        ebs: dict[str, bpy.types.EditBone] = {}
        for b in body.bones:
            eb = arm.edit_bones.new(b.name)
            eb.head = tuple(b.head)
            eb.tail = tuple(b.tail)
            eb.roll = b.roll
            eb.use_deform = True
            eb.use_inherit_rotation = b.use_inherit_rotation
            eb.use_local_location = b.use_local_location
            eb.inherit_scale = b.inherit_scale
            if b.parent is not None:
                eb.parent = ebs[b.parent]
                eb.use_connect = b.use_connect
            ebs[b.name] = eb

    mesh = bpy.data.meshes.new(f"{name}_Body")
    bounds = np.concatenate([[0], np.cumsum(body.face_sizes)])
    faces = [body.face_vertices[bounds[i]:bounds[i + 1]].tolist() for i in range(len(body.face_sizes))]
    mesh.from_pydata(body.vertices.tolist(), [], faces)
    uv = mesh.uv_layers.new(name="UVMap")
    uv.data.foreach_set("uv", body.corner_uvs.astype(np.float32).ravel())
    _shade_smooth(mesh)
    mesh.update()
    mesh_obj = bpy.data.objects.new(f"{name}_Body", mesh)
    coll.objects.link(mesh_obj)
    mesh_obj[MESH_NAME_PROP] = "Body"
    mesh_obj.parent = arm_obj
    _set_weights(mesh_obj, {b.name: body.weights[b.name] for b in body.bones})
    _add_armature_modifier(mesh_obj, arm_obj)
    _tag(arm_obj, [mesh_obj], body.files)
    arm_obj[BODY_PROP] = "makehuman"
    arm_obj[BONE_MAP_PROP] = MAKEHUMAN_BONE_MAP
    arm_obj["posesynth_shape"] = json.dumps(body.shape)
    return arm_obj


# --------------------------------------------------------------------------- Quaternius


@contextmanager
def _numpy_bool_alias() -> Iterator[None]:
    """Provide ``numpy.bool`` while importing: Blender 3.4's glTF importer uses it, numpy 1.24-1.26 lack it."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        missing = not hasattr(np, "bool")
    if missing:
        vars(np)["bool"] = np.bool_
    try:
        yield
    finally:
        if missing:
            vars(np).pop("bool", None)


def _ensure_gltf_importer() -> None:
    if not hasattr(bpy.types, "IMPORT_SCENE_OT_gltf"):
        _, loaded = addon_utils.check("io_scene_gltf2")
        if not loaded:
            addon_utils.enable("io_scene_gltf2", default_set=True)
    if not hasattr(bpy.types, "IMPORT_SCENE_OT_gltf"):
        raise RuntimeError("Blender's glTF importer (add-on io_scene_gltf2) is not available")


def _import_gltf(path: Path) -> list[bpy.types.Object]:
    """Run Blender's glTF importer on ``path``; returns the objects it created (nothing else is touched)."""
    _ensure_gltf_importer()
    try:
        result, new = compat.run_importer(bpy.ops.import_scene.gltf, path, GLTF_IMPORT_OPTIONS, _numpy_bool_alias)
    except RuntimeError as exc:
        raise BodyAssetError(f"{path}: Blender's glTF importer failed: {exc}") from exc
    if "FINISHED" not in result:
        raise BodyAssetError(f"{path}: Blender's glTF importer returned {result}")
    return new


def _facing_rotation(forward: np.ndarray) -> Matrix:
    """Rotation about Z, a multiple of 90 degrees, that turns horizontal ``forward`` closest to -Y."""
    angle = math.atan2(float(forward[1]), float(forward[0]))  # -Y is -90 degrees
    quarter = round((-math.pi / 2 - angle) / (math.pi / 2)) % 4
    return Matrix.Rotation(quarter * math.pi / 2, 4, "Z")


def _tail_targets(arm: bpy.types.Armature, bone_map: BoneMap, ends: Mapping[str, Vector]) -> dict[str, Vector]:
    """Where each (edit) bone's tail should go: its end site, its one child, or the child on its canonical chain.

    A bone with several children points to the child whose subtree holds the
    bone whose head is the canonical joint the bone map says it points to;
    failing that, to the mean of its children's heads.
    """
    ebs = arm.edit_bones
    head_bone = {s.head: b for b, s in reversed(list(bone_map.mapped.items()))}

    def subtree(eb: bpy.types.EditBone) -> set[str]:
        return {eb.name, *(c.name for c in eb.children_recursive)}

    out: dict[str, Vector] = {}
    for eb in ebs:
        if eb.name in ends:
            out[eb.name] = ends[eb.name].copy()
            continue
        kids = [c for c in eb.children if (c.head - eb.head).length > 1e-3]
        if not kids:
            continue
        if len(kids) == 1:
            out[eb.name] = kids[0].head.copy()
            continue
        seg = bone_map.bones.get(eb.name)
        target = head_bone.get(seg.tail) if seg is not None else None
        chosen = [c for c in kids if target is not None and target in subtree(c)]
        if chosen:
            out[eb.name] = chosen[0].head.copy()
        else:
            out[eb.name] = sum((c.head for c in kids), Vector()) / len(kids)
    return out


def build_quaternius(data_dir: str | Path | None = None, name: str = "Quaternius",
                     collection: bpy.types.Collection | None = None) -> bpy.types.Object:
    """Import and normalise the Quaternius body (``modular_men_Casual.glb``, 49 joints, 4 skinned meshes).

    Uses Blender's bundled glTF importer, then: keeps only the armature and
    the meshes it deforms (end-site empties, bone shapes, the scene root node
    are deleted), removes animation data and actions, resets the pose to the
    bind pose, bakes every object transform into the mesh and armature data so
    that the armature object is the identity (units: glTF metres), turns the
    body (by a multiple of 90 degrees about Z, none for this file) to face -Y,
    puts the lowest vertex on z = 0 and the pelvis bone's head on x = y = 0.
    The importer's tiny bones get real tails: the end-site nodes (``*_end``)
    for the leaves, otherwise the child that continues the bone's canonical
    chain (rolls kept). Weights are normalised.
    """
    path = asset_path(QUATERNIUS_FILE, data_dir)
    skeleton = read_gltf_skeleton(path)
    bone_map = load_bone_map(QUATERNIUS_BONE_MAP)
    bone_map.check_bones(skeleton.joint_names, where=f"{path.name} joints vs ")
    coll = _target_collection(collection)
    actions_before = set(bpy.data.actions)
    meshes_before = set(bpy.data.meshes)
    collections_before = set(bpy.data.collections)

    new, arm_obj, meshes = _import_quaternius(path, skeleton.joint_names)
    # No animation, bind pose = rest.
    _clear_animation(arm_obj, meshes)
    ends = _normalise_quaternius(arm_obj, meshes, skeleton, bone_map)
    _delete_importer_extras(new, {arm_obj, *meshes}, meshes, coll, actions_before, meshes_before,
                            collections_before)
    # Names, real bone tails, weights.
    arm_obj.name = name
    name = arm_obj.name
    arm_obj.data.name = name
    for m in meshes:
        base = m.name.rsplit(".", 1)[0] if m.name[-4:-3] == "." and m.name[-3:].isdigit() else m.name
        m.name = f"{name}_{base}"
        m.data.name = m.name
        m[MESH_NAME_PROP] = base  # the glTF mesh name, as the bone map's landmarks name it
    _set_bone_tails(arm_obj, bone_map, ends)
    for m in meshes:
        _normalise_weights(m, skeleton.joint_names)
    _tag(arm_obj, meshes, [QUATERNIUS_FILE])
    arm_obj[BODY_PROP] = "quaternius"
    arm_obj[BONE_MAP_PROP] = QUATERNIUS_BONE_MAP
    return arm_obj


def _import_quaternius(path: Path, joint_names: Sequence[str],
                       ) -> tuple[list[bpy.types.Object], bpy.types.Object, list[bpy.types.Object]]:
    """Import the glTF file: every new object, the one armature and the meshes it deforms (BodyAssetError
    unless there is one armature with all ``joint_names`` and at least one such mesh)."""
    new = _import_gltf(path)
    arms = [o for o in new if o.type == "ARMATURE"]
    if len(arms) != 1:
        raise BodyAssetError(f"{path}: expected one armature, the importer made {[o.name for o in arms]}")
    arm_obj = arms[0]
    meshes = [o for o in new if o.type == "MESH"
              and any(m.type == "ARMATURE" and m.object == arm_obj for m in o.modifiers)]
    if not meshes:
        raise BodyAssetError(f"{path}: no mesh is deformed by the armature {arm_obj.name!r}")
    missing = [b for b in joint_names if b not in arm_obj.data.bones]
    if missing:
        raise BodyAssetError(f"{path}: the imported armature lacks the joints {missing}")
    return new, arm_obj, meshes


def _clear_animation(arm_obj: bpy.types.Object, meshes: Sequence[bpy.types.Object]) -> None:
    """Remove the objects' (and shape keys') animation data and reset the pose to the rest pose."""
    for o in [arm_obj, *meshes]:
        o.animation_data_clear()
        if o.type == "MESH" and o.data.shape_keys is not None:
            o.data.shape_keys.animation_data_clear()
    clear_pose(arm_obj)
    bpy.context.view_layer.update()


def _normalise_quaternius(arm_obj: bpy.types.Object, meshes: Sequence[bpy.types.Object], skeleton: GltfSkeleton,
                          bone_map: BoneMap) -> dict[str, Vector]:
    """Bake the normalisation (face -Y, pelvis over the origin, feet on the floor) and every object transform
    into the mesh and armature data, parent the meshes to the armature; the end sites, armature space."""
    # The normalisation N (world -> PoseSynth world): face -Y, pelvis over the origin, feet on the floor.
    feet = [bone_map.bone_with_head(j) for j in ("l_ankle", "r_ankle")]
    toes = [skeleton.end_sites[f] - skeleton.positions[f] for f in feet if f in skeleton.end_sites]
    R = _facing_rotation(np.sum(toes, axis=0)) if toes else Matrix.Identity(4)
    M_arm = arm_obj.matrix_world.copy()
    root_head = R @ (M_arm @ arm_obj.data.bones[bone_map.root].head_local)
    low = min(float((_coords(m) @ np.array(R @ m.matrix_world)[:3, :3].T + np.array((R @ m.matrix_world).col[3][:3]))
                    [:, 2].min()) for m in meshes)
    N = Matrix.Translation((-root_head.x, -root_head.y, -low)) @ R

    for m in meshes:
        if m.data.users > 1:
            m.data = m.data.copy()
        m.data.transform(N @ m.matrix_world)
    arm_obj.data.transform(N @ M_arm)
    # The end sites, in the importer's world (= glTF through GLTF_TO_BLENDER) before N; offsets from the joints
    # are taken from the file and hung on the imported joints.
    ends: dict[str, Vector] = {}
    for bone, p in skeleton.end_sites.items():
        offset = Vector(p - skeleton.positions[bone])
        ends[bone] = arm_obj.data.bones[bone].head_local + N.to_3x3() @ offset

    arm_obj.parent = None
    arm_obj.matrix_basis = Matrix.Identity(4)
    for m in meshes:
        m.parent = arm_obj
        m.parent_type = "OBJECT"
        m.matrix_parent_inverse = Matrix.Identity(4)
        m.matrix_basis = Matrix.Identity(4)
    return ends


def _delete_importer_extras(new: Sequence[bpy.types.Object], keep: set[bpy.types.Object],
                            meshes: Sequence[bpy.types.Object], coll: bpy.types.Collection,
                            actions_before: set[Any], meshes_before: set[Any], collections_before: set[Any]) -> None:
    """Delete what else the importer made (scene root, end-site empties, bone shapes), its actions and
    collections; link the kept objects into ``coll``."""
    for o in new:
        if o not in keep:
            bpy.data.objects.remove(o, do_unlink=True)
    for a in set(bpy.data.actions) - actions_before:
        bpy.data.actions.remove(a)
    used = {m.data for m in meshes}
    for me in set(bpy.data.meshes) - meshes_before - used:
        if me.users == 0:
            bpy.data.meshes.remove(me)
    for o in keep:
        _relink(o, coll)
    for c in set(bpy.data.collections) - collections_before:
        if not c.objects and not c.children:
            bpy.data.collections.remove(c)


def _set_bone_tails(arm_obj: bpy.types.Object, bone_map: BoneMap, ends: Mapping[str, Vector]) -> None:
    """Give the importer's tiny bones real tails (:func:`_tail_targets`, else along the bone), rolls kept."""
    with edit_mode(arm_obj):
        ebs = arm_obj.data.edit_bones
        targets = _tail_targets(arm_obj.data, bone_map, ends)
        for eb in ebs:
            z_axis = eb.z_axis.copy()
            target = targets.get(eb.name)
            if target is None or (target - eb.head).length < 1e-3:
                direction = (eb.tail - eb.head).normalized()
                parent_len = eb.parent.length if eb.parent is not None else 0.1
                target = eb.head + direction * max(0.5 * parent_len, 0.02)
            eb.tail = target
            eb.align_roll(z_axis)
            eb.use_connect = False


# --------------------------------------------------------------------------- registry


def _build_makehuman_kind(data_dir: str | Path | None = None, name: str = "MakeHuman",
                          collection: bpy.types.Collection | None = None, **kwargs: Any) -> bpy.types.Object:
    return build_makehuman(data_dir=data_dir, name=name, collection=collection, **kwargs)


def _build_quaternius_kind(data_dir: str | Path | None = None, name: str = "Quaternius",
                           collection: bpy.types.Collection | None = None) -> bpy.types.Object:
    return build_quaternius(data_dir=data_dir, name=name, collection=collection)


def _build_mannequin_kind(data_dir: str | Path | None = None, name: str = "Mannequin",
                          collection: bpy.types.Collection | None = None, **kwargs: Any) -> bpy.types.Object:
    """Hook for the procedural mannequin (``datagen.blender.mannequin``; needs no asset files)."""
    from datagen.blender.mannequin import build_mannequin

    return build_mannequin(name, collection=collection, **kwargs)


register_body("makehuman", _build_makehuman_kind, MAKEHUMAN_BONE_MAP, "MakeHuman")
register_body("quaternius", _build_quaternius_kind, QUATERNIUS_BONE_MAP, "Quaternius")
register_body("mannequin", _build_mannequin_kind,
              "mannequin" if (BONE_MAP_DIR / "mannequin.json").is_file() else None, "Mannequin")
