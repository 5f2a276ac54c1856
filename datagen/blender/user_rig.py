"""The user's own rigged character as a PoseSynth body: import a .glb/.gltf, .fbx or .blend and normalise it.

:func:`build_user_rig` imports the file (Blender's bundled glTF and FBX importers, or
``bpy.data.libraries.load`` for a .blend), keeps its one armature and the meshes that armature
deforms (Armature modifier), finds the bone map (:mod:`datagen.bodies.user_rigs`: next to the file,
on the search path, or detected from the bone names), renames the bones to the map's names, and
normalises the result like the built-in asset bodies (docs/bodies.md "Frames and units"):

* animation data, actions, bone constraints and drivers removed; the pose is the rest pose;
* object transforms (including unit scale) baked into the mesh and armature data; the armature
  object has an identity transform, the meshes are its children with identity transforms;
* turned by a rotation that is a signed axis permutation (the one closest to the rig's own frame:
  left = ``l_hip - r_hip``, up = ``head - pelvis`` from the bone map) so that the body faces -Y with its
  left at +X and Z up; the lowest vertex on z = 0, the root bone's head over x = y = 0;
* glTF only (it stores no bone tails; the importer guesses leaf bones' lengths): each leaf bone ends at
  its farthest dominant vertex along the bone (toe, finger and head tips come from the mesh);
* every vertex weighted (a vertex without weight goes to the nearest deforming bone head) and its
  weights normalised to 1;
* canonical joints the map leaves unrealised derived (:mod:`datagen.bodies.derived_joints`), stored on
  the armature as ``posesynth_derived_joints``.

Every refusal (unsupported extension, unreadable file, no armature or several, no deformed mesh, bones
the bone map needs that the rig lacks, joints nothing realises) raises
:class:`datagen.bodies.user_rigs.UserRigError` naming the file, before anything is rendered.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix

from datagen.blender import compat
from datagen.blender.bodies import (
    _clear_animation,
    _coords,
    _delete_importer_extras,
    _import_gltf,
    _normalise_weights,
    _relink,
    _tag,
    _target_collection,
    body_meshes,
)
from datagen.bodies.assets import BodyAssetError
from datagen.bodies.bone_map import (
    BODY_PROP,
    BONE_MAP_DIR,
    BONE_MAP_PROP,
    DERIVED_PROP,
    BoneMap,
)
from datagen.bodies.derived_joints import derive_joints
from datagen.bodies.user_rigs import USER_RIG_SUFFIXES, DirsArg, UserRigError, choose_bone_map

#: Body kind of a user's character file (``posesynth_body``; ``body.kinds = ["file"]`` in a dataset config).
FILE_KIND = "file"
#: Custom property with the absolute path of the character file.
FILE_PROP = "posesynth_file"


def _import(path: Path) -> list[bpy.types.Object]:
    """Run the importer for ``path``'s extension; the new objects. UserRigError naming the file on failure."""
    suffix = path.suffix.lower()
    if suffix not in USER_RIG_SUFFIXES:
        raise UserRigError(f"{path}: unsupported character file type {path.suffix!r} "
                           f"(supported: {', '.join(USER_RIG_SUFFIXES)})")
    if not path.is_file():
        raise UserRigError(f"{path}: character file not found")
    try:
        if suffix in (".glb", ".gltf"):
            return _import_gltf(path)
        if suffix == ".fbx":
            return compat.import_fbx(path)
        return _load_blend(path)
    except (BodyAssetError, RuntimeError, OSError, ValueError) as exc:
        raise UserRigError(f"{path}: cannot read the file ({type(exc).__name__}: {exc})") from None


def _load_blend(path: Path) -> list[bpy.types.Object]:
    """Append every object of a .blend file (linked to the scene's master collection); the new objects."""
    before = set(bpy.data.objects)
    with bpy.data.libraries.load(str(path), link=False) as (src, dst):
        dst.objects = list(src.objects)
    new = [o for o in bpy.data.objects if o not in before]
    for o in new:
        bpy.context.scene.collection.objects.link(o)
    return new


def _armature_and_meshes(path: Path, new: Sequence[bpy.types.Object]) -> tuple[bpy.types.Object,
                                                                              list[bpy.types.Object]]:
    """The file's one armature and the meshes it deforms (UserRigError naming the file otherwise)."""
    arms = [o for o in new if o.type == "ARMATURE"]
    if not arms:
        raise UserRigError(f"{path}: the file has no armature (objects: {sorted(o.name for o in new)[:10]})")
    if len(arms) > 1:
        raise UserRigError(f"{path}: the file has {len(arms)} armatures ({sorted(o.name for o in arms)}); "
                           "a character file must hold one")
    arm = arms[0]
    meshes = [o for o in new if o.type == "MESH"
              and any(m.type == "ARMATURE" and m.object == arm for m in o.modifiers)]
    if not meshes:
        raise UserRigError(f"{path}: no mesh is deformed by the armature {arm.name!r} (Armature modifier)")
    return arm, meshes


def _remove_constraints(arm: bpy.types.Object) -> None:
    """Bone constraints and drivers would override the retargeted pose: remove them."""
    for pb in arm.pose.bones:
        for c in list(pb.constraints):
            pb.constraints.remove(c)
    if arm.animation_data is not None:
        for d in list(arm.animation_data.drivers):
            arm.animation_data.drivers.remove(d)


def _rest_ends(arm: bpy.types.Object, world: Matrix) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Rest heads and tails of every bone through ``world`` (metres)."""
    heads = {b.name: np.array(world @ b.head_local) for b in arm.data.bones}
    tails = {b.name: np.array(world @ b.tail_local) for b in arm.data.bones}
    return heads, tails


def _facing_rotation(bone_map: BoneMap, arm: bpy.types.Object) -> Matrix:
    """The signed axis permutation (det +1) closest to turning the rig's (left, back, up) into (+X, +Y, +Z)."""
    P = bone_map.canonical_positions(*_rest_ends(arm, arm.matrix_world))
    up = P["head"] - P["pelvis"]
    left = P["l_hip"] - P["r_hip"]
    left = left - up * (left @ up) / max(float(up @ up), 1e-12)
    if np.linalg.norm(up) < 1e-6 or np.linalg.norm(left) < 1e-6:
        raise UserRigError(f"{arm.name}: cannot tell the rig's up and left from its hips and head")
    up, left = up / np.linalg.norm(up), left / np.linalg.norm(left)
    frame = np.stack([left, np.cross(up, left), up])  # rows: rig left, back (+Y when facing -Y), up
    best, best_score = np.eye(3), -np.inf
    for perm in ([0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]):
        for signs in np.ndindex(2, 2, 2):
            R = np.zeros((3, 3))
            for i, (p, s) in enumerate(zip(perm, signs, strict=True)):
                R[i, p] = -1.0 if s else 1.0
            score = float(np.trace(R @ frame.T))
            if np.linalg.det(R) > 0 and score > best_score:
                best, best_score = R, score
    return Matrix(best.tolist()).to_4x4()


def _normalise(arm: bpy.types.Object, meshes: Sequence[bpy.types.Object], bone_map: BoneMap) -> None:
    """Bake every object transform and the normalisation N (facing, feet on the floor, root over the origin)
    into the armature and mesh data; identity object transforms, meshes parented to the armature."""
    R = _facing_rotation(bone_map, arm)
    M_arm = arm.matrix_world.copy()
    root_head = R @ (M_arm @ arm.data.bones[bone_map.root].head_local)
    low = min(float((_coords(m) @ np.array(R @ m.matrix_world)[:3, :3].T
                     + np.array((R @ m.matrix_world).col[3][:3]))[:, 2].min()) for m in meshes)
    N = Matrix.Translation((-root_head.x, -root_head.y, -low)) @ R
    for m in meshes:
        if m.data.users > 1:
            m.data = m.data.copy()
        m.data.transform(N @ m.matrix_world, shape_keys=True)
        for mod in m.modifiers:
            if mod.type == "ARMATURE":
                mod.use_vertex_groups, mod.use_bone_envelopes = True, False
    arm.data.transform(N @ M_arm)
    arm.parent = None
    arm.matrix_basis = Matrix.Identity(4)
    arm.matrix_world = Matrix.Identity(4)  # also for objects outside the view layer (templates), never re-evaluated
    for m in meshes:
        m.parent = arm
        m.parent_type = "OBJECT"
        m.matrix_parent_inverse = Matrix.Identity(4)
        m.matrix_basis = Matrix.Identity(4)
        m.matrix_world = Matrix.Identity(4)


def _dominant_bones(mesh: bpy.types.Object, bones: set[str]) -> list[str | None]:
    """Per vertex, the bone of ``bones`` with the largest weight (``None`` when unweighted)."""
    groups = {g.index: g.name for g in mesh.vertex_groups if g.name in bones}
    out: list[str | None] = []
    for v in mesh.data.vertices:
        best, best_w = None, 0.0
        for g in v.groups:
            name = groups.get(g.group)
            if name is not None and g.weight > best_w:
                best, best_w = name, g.weight
        out.append(best)
    return out


def _weight_every_vertex(mesh: bpy.types.Object, deform: Sequence[str], heads: dict[str, np.ndarray]) -> int:
    """Give each vertex without any deforming-bone weight to the nearest deforming bone head; how many."""
    dominant = _dominant_bones(mesh, set(deform))
    loose = [i for i, b in enumerate(dominant) if b is None]
    if loose:
        co = _coords(mesh)[loose]
        H = np.array([heads[b] for b in deform])
        nearest = np.argmin(((co[:, None, :] - H[None]) ** 2).sum(-1), axis=1)
        groups = {g.name: g for g in mesh.vertex_groups}
        for i, k in zip(loose, nearest, strict=True):
            name = deform[int(k)]
            vg = groups.get(name) or mesh.vertex_groups.new(name=name)
            groups[name] = vg
            vg.add([int(i)], 1.0, "REPLACE")
    return len(loose)


def _mesh_leaf_tails(arm: bpy.types.Object, meshes: Sequence[bpy.types.Object]) -> list[str]:
    """glTF has no bone tails and the importer guesses the leaf bones' lengths: end each leaf bone (no children)
    at its farthest dominant vertex along the bone (direction kept, roll kept); the bones changed."""
    from datagen.blender.context import edit_mode

    leaves = {b.name for b in arm.data.bones if not b.children}
    reach: dict[str, float] = {}
    heads, tails = _rest_ends(arm, Matrix.Identity(4))
    for m in meshes:
        co = _coords(m)
        for i, bone in enumerate(_dominant_bones(m, leaves)):
            if bone is not None:
                u = tails[bone] - heads[bone]
                s = float((co[i] - heads[bone]) @ u) / max(float(np.linalg.norm(u)), 1e-9)
                reach[bone] = max(reach.get(bone, 0.0), s)
    changed = [b for b, s in reach.items() if s > 1e-3]
    with edit_mode(arm):
        for name in changed:
            eb = arm.data.edit_bones[name]
            z_axis = eb.z_axis.copy()
            eb.tail = eb.head + (eb.tail - eb.head).normalized() * reach[name]
            eb.align_roll(z_axis)
    return changed


def store_derived_joints(arm: bpy.types.Object, bone_map: BoneMap, where: str = "") -> list[str]:
    """Derive the canonical joints ``bone_map`` leaves unrealised from the rest rig and its meshes
    (:func:`datagen.bodies.derived_joints.derive_joints`), store them as ``posesynth_derived_joints`` and
    return their names; UserRigError listing the joints no rule derives. Armature space = world (metres)."""
    if not bone_map.unrealised:
        arm[DERIVED_PROP] = "{}"
        return []
    heads, tails = _rest_ends(arm, Matrix.Identity(4))
    parents = {b.name: (b.parent.name if b.parent is not None else None) for b in arm.data.bones}
    meshes = body_meshes(arm)
    vertices = np.concatenate([_coords(m) for m in meshes]) if meshes else np.zeros((0, 3))
    dominant = [b for m in meshes for b in _dominant_bones(m, set(heads))]
    derived, missing = derive_joints(bone_map, heads, tails, parents, vertices, dominant)
    if missing:
        raise UserRigError(f"{where}bone map {bone_map.name!r}: canonical joints that no bone realises and no rule "
                           f"derives: {missing} (docs/bodies.md, 'Derived joints')")
    arm[DERIVED_PROP] = json.dumps({j: [list(t) for t in terms] for j, terms in derived.items()})
    return list(derived)


def build_user_rig(path: str | Path, name: str | None = None, collection: bpy.types.Collection | None = None,
                   bone_map_dirs: DirsArg = None) -> bpy.types.Object:
    """Import character file ``path`` (.glb/.gltf/.fbx/.blend) as a normalised body (module docstring).

    ``name`` is the armature object's name (default: the file's stem), ``collection`` where the objects
    are linked (default: the scene's master collection), ``bone_map_dirs`` go first on the bone-map
    search path. Returns the armature object, tagged ``posesynth_body = "file"``, ``posesynth_file``,
    ``posesynth_bone_map`` (a built-in map's name or the map file's path), ``posesynth_height`` (metres,
    as imported), ``posesynth_derived_joints``. Raises UserRigError naming the file.
    """
    path = Path(path).expanduser().resolve()
    coll = _target_collection(collection)
    actions_before = set(bpy.data.actions)
    meshes_before = set(bpy.data.meshes)
    collections_before = set(bpy.data.collections)
    new = _import(path)
    try:
        arm, meshes = _armature_and_meshes(path, new)
        fitted = choose_bone_map(path, [b.name for b in arm.data.bones], bone_map_dirs)
    except UserRigError:
        for o in new:
            bpy.data.objects.remove(o, do_unlink=True)
        raise
    for old, new_name in fitted.rename.items():  # Blender renames the meshes' vertex groups with the bones
        arm.data.bones[old].name = new_name
    bone_map = fitted.bone_map
    _remove_constraints(arm)
    _clear_animation(arm, meshes)
    _normalise(arm, meshes, bone_map)
    _delete_importer_extras(new, {arm, *meshes}, meshes, coll, actions_before, meshes_before, collections_before)
    for o in (arm, *meshes):
        _relink(o, coll)
    arm.name = name or path.stem
    arm.data.name = arm.name
    for m in meshes:
        m.name = f"{arm.name}_{m.name}"
    if path.suffix.lower() in (".glb", ".gltf"):
        _mesh_leaf_tails(arm, meshes)
    heads, _ = _rest_ends(arm, Matrix.Identity(4))
    deform = [b.name for b in arm.data.bones if b.use_deform]
    for m in meshes:
        _weight_every_vertex(m, deform, heads)
        _normalise_weights(m, deform)
    _tag(arm, meshes, [str(path)])
    arm[BODY_PROP] = FILE_KIND
    arm[FILE_PROP] = str(path)
    builtin = bone_map.path.resolve().parent == BONE_MAP_DIR.resolve()
    arm[BONE_MAP_PROP] = bone_map.name if builtin else str(bone_map.path.resolve())
    try:
        store_derived_joints(arm, bone_map, f"{path}: ")
    except UserRigError:
        for o in (*meshes, arm):
            bpy.data.objects.remove(o, do_unlink=True)
        raise
    return arm
