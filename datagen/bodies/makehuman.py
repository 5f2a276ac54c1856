"""Body asset files and bone maps, read without Blender (numpy only).

PoseSynth builds two asset bodies from CC0 files in the data directory
(:func:`datagen.core.paths.data_dir`); the files are never copied into the project.
This module parses them and does every computation that needs no Blender;
:mod:`datagen.blender.bodies` hands the results to Blender.

MakeHuman (``bodies/makehuman/``, hm08 base mesh + MPFB "cmu_mb" rig):

* ``base.obj``: 19158 vertices in **decimetres, Y up, front +Z** (the origin
  is near the crotch). Converted to PoseSynth's world (metres, Z up, front -Y,
  the character's left +X) by :data:`OBJ_TO_BLENDER` = ``0.1 * (x, -z, y)``:
  the same import MPFB does.
* ``basemesh_vertex_groups.json``: ``{group: [[first, last], ...]}`` inclusive
  vertex-index ranges; ``body`` is 0-13379, the rest is helper geometry
  (``helper-*``: tights, skirt, hair, eyes, teeth, ...) and joint cubes
  (``joint-*``, 8 vertices each).
* ``rigs/rig.cmu_mb.json``: ``{bone: {head, tail, roll, parent, use_connect,
  ...}}`` (or the same under ``"bones"`` in the newer MPFB format); ``head`` and
  ``tail`` are placement strategies: ``CUBE`` (centroid of the joint-cube vertex
  group ``cube_name``), ``MEAN`` (mean of ``vertex_indices``), ``VERTEX``
  (``vertex_index``), ``XYZ`` (x, y, z from three vertices), each with an
  optional ``offset`` (metres) and a ``default_position`` (metres, MPFB's
  world frame). ``roll`` is Blender's edit-bone roll in radians.
* ``rigs/weights.cmu_mb.json``: ``{"weights": {bone: [[vertex, weight], ...]}}``
  over all 19158 vertices.
* ``rigs/cmu_mb_t-pose.json``: MPFB pose, ``bone_rotations[bone] = [x, y, z]``,
  XYZ Euler angles in radians of the pose bone in its own rest frame
  (Blender ``PoseBone.rotation_euler`` with ``rotation_mode = "XYZ"``).

Measured here: the joint-cube centroids of ``base.obj`` mapped through
:data:`OBJ_TO_BLENDER` agree with the rig's ``default_position`` to 3.6 cm on
average and 5.9 cm at worst (the fingers); the best similarity transform
between the two is the identity (scale 0.998, 0.3 degrees, 1.5 cm shift) and
no other axis order or scale comes close. The residual is a shape difference:
``default_position`` was recorded on MPFB's default (macro-modified) human,
not on the raw base mesh, so PoseSynth places the bones from the cubes, as
MPFB does, never from ``default_position``.

Quaternius (``bodies/quaternius/modular_men_Casual.glb``): glTF 2.0 binary,
metres, Y up, front +Z; :data:`GLTF_TO_BLENDER` = ``(x, -z, y)`` is the axis
change Blender's importer applies. :func:`read_gltf_skeleton` reads its joints
and end-site nodes (``*_end``) so that leaf bones get their real tips.

Bone maps (``datagen/bodies/bone_maps/*.json``, grammar in ``docs/bodies.md``): for
each rig, which bone realises which canonical segment (:func:`load_bone_map`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from datagen.bodies.assets import BodyAssetError, asset_path
from datagen.bodies.mh_shape import MacroShape, shaped_vertices
from datagen.bodies.obj import ObjMesh as ObjMesh  # re-exported: makehuman.ObjMesh / read_obj stay valid
from datagen.bodies.obj import read_obj
from datagen.core.files import read_json

# --------------------------------------------------------------------------- constants

#: OBJ (MakeHuman: decimetres, Y up, front +Z) -> world (metres, Z up, front -Y): ``0.1 * (x, -z, y)``.
OBJ_TO_BLENDER: np.ndarray = 0.1 * np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

#: MakeHuman asset files, relative to the data directory.
MAKEHUMAN_FILES: dict[str, str] = {
    "mesh": "bodies/makehuman/base.obj",
    "vertex_groups": "bodies/makehuman/basemesh_vertex_groups.json",
    "rig": "bodies/makehuman/rigs/rig.cmu_mb.json",
    "weights": "bodies/makehuman/rigs/weights.cmu_mb.json",
    "tpose": "bodies/makehuman/rigs/cmu_mb_t-pose.json",
}

#: Vertex group of ``basemesh_vertex_groups.json`` that holds the body (everything else is helpers/cubes).
BODY_GROUP = "body"
#: The bone map of the MakeHuman body's rig (``datagen/bodies/bone_maps``).
BONE_MAP = "makehuman_cmu_mb"


# --------------------------------------------------------------------------- OBJ (datagen.bodies.obj)


def read_vertex_groups(path: str | Path) -> dict[str, np.ndarray]:
    """``basemesh_vertex_groups.json``: group name -> sorted vertex indices (the inclusive ranges expanded)."""
    path = Path(path)
    data = read_json(path, BodyAssetError)
    if not isinstance(data, dict):
        raise BodyAssetError(f"{path}: expected an object of vertex groups")
    out: dict[str, np.ndarray] = {}
    for name, ranges in data.items():
        try:
            parts = [np.arange(int(a), int(b) + 1) for a, b in ranges]
        except (TypeError, ValueError) as exc:
            raise BodyAssetError(f"{path}: group {name!r} is not a list of [first, last] ranges") from exc
        out[name] = np.concatenate(parts).astype(np.int64) if parts else np.zeros(0, dtype=np.int64)
    return out


# --------------------------------------------------------------------------- MPFB rig, weights, pose


@dataclass(frozen=True)
class JointPlacement:
    """Where an MPFB rig puts a bone end (see the module docstring for the strategies).

    ``offset`` and ``default_position`` are metres in the world frame (Z up).
    """

    strategy: str
    cube_name: str | None = None
    vertex_indices: tuple[int, ...] = ()
    offset: tuple[float, float, float] | None = None
    default_position: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class RigBone:
    """One bone of an MPFB JSON rig. ``parent`` is ``None`` for a root; ``roll`` in radians."""

    name: str
    parent: str | None
    head: JointPlacement
    tail: JointPlacement
    roll: float
    use_connect: bool = False
    use_inherit_rotation: bool = True
    use_local_location: bool = True
    inherit_scale: str = "FULL"


_STRATEGIES = ("CUBE", "MEAN", "VERTEX", "XYZ")


def _placement(path: Path, bone: str, end: str, spec: Any) -> JointPlacement:
    where = f"{path}: bone {bone!r} {end}"
    if not isinstance(spec, dict) or "strategy" not in spec:
        raise BodyAssetError(f"{where}: expected an object with a 'strategy'")
    strategy = spec["strategy"]
    if strategy not in _STRATEGIES:
        raise BodyAssetError(f"{where}: unknown strategy {strategy!r} (known: {', '.join(_STRATEGIES)})")
    offset = tuple(float(x) for x in spec["offset"]) if spec.get("offset") is not None else None
    default = tuple(float(x) for x in spec["default_position"]) if spec.get("default_position") is not None else None
    if strategy == "CUBE":
        if not isinstance(spec.get("cube_name"), str):
            raise BodyAssetError(f"{where}: CUBE strategy without a 'cube_name'")
        return JointPlacement("CUBE", cube_name=spec["cube_name"], offset=offset, default_position=default)
    if strategy == "VERTEX":
        if "vertex_index" not in spec:
            raise BodyAssetError(f"{where}: VERTEX strategy without a 'vertex_index'")
        return JointPlacement("VERTEX", vertex_indices=(int(spec["vertex_index"]),), offset=offset,
                              default_position=default)
    indices = tuple(int(i) for i in spec.get("vertex_indices", ()))
    if not indices or (strategy == "XYZ" and len(indices) != 3):
        needed = "3" if strategy == "XYZ" else "1 or more"
        raise BodyAssetError(f"{where}: {strategy} strategy needs 'vertex_indices' ({needed})")
    return JointPlacement(strategy, vertex_indices=indices, offset=offset, default_position=default)


def read_rig(path: str | Path) -> list[RigBone]:
    """Read an MPFB JSON rig; bones come parents first (file order among siblings)."""
    path = Path(path)
    data = read_json(path, BodyAssetError)
    bones_data = data.get("bones", data) if isinstance(data, dict) else None
    if not isinstance(bones_data, dict) or not bones_data:
        raise BodyAssetError(f"{path}: expected an object of bones")
    bones: dict[str, RigBone] = {}
    for name, b in bones_data.items():
        if not isinstance(b, dict) or "head" not in b or "tail" not in b:
            continue  # e.g. "version", "is_subrig" next to the bones in a newer file
        parent = b.get("parent") or None
        bones[name] = RigBone(
            name=name, parent=parent,
            head=_placement(path, name, "head", b["head"]), tail=_placement(path, name, "tail", b["tail"]),
            roll=float(b.get("roll", 0.0)), use_connect=bool(b.get("use_connect", False)),
            use_inherit_rotation=bool(b.get("use_inherit_rotation", True)),
            use_local_location=bool(b.get("use_local_location", True)),
            inherit_scale=str(b.get("inherit_scale", "FULL")),
        )
    unknown = sorted(f"{b.name} -> {b.parent}" for b in bones.values()
                     if b.parent is not None and b.parent not in bones)
    if unknown:
        raise BodyAssetError(f"{path}: bones whose parent is not in the rig: {unknown}")
    ordered: list[RigBone] = []
    children: dict[str | None, list[str]] = {}
    for b in bones.values():
        children.setdefault(b.parent, []).append(b.name)
    stack = list(reversed(children.get(None, [])))
    while stack:
        name = stack.pop()
        ordered.append(bones[name])
        stack.extend(reversed(children.get(name, [])))
    if len(ordered) != len(bones):
        cyclic = sorted(set(bones) - {b.name for b in ordered})
        raise BodyAssetError(f"{path}: bones in a parent cycle: {cyclic}")
    return ordered


def read_weights(path: str | Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """MPFB weights file: bone -> (vertex indices (int64), weights (float64)), as stored (not normalised)."""
    path = Path(path)
    data = read_json(path, BodyAssetError)
    weights = data.get("weights") if isinstance(data, dict) else None
    if not isinstance(weights, dict):
        raise BodyAssetError(f"{path}: expected {{'weights': {{bone: [[vertex, weight], ...]}}}}")
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for bone, pairs in weights.items():
        arr = np.asarray(pairs, dtype=np.float64).reshape(-1, 2)
        out[bone] = (arr[:, 0].astype(np.int64), arr[:, 1])
    return out


def read_pose(path: str | Path) -> dict[str, tuple[float, float, float]]:
    """MPFB pose file: bone -> XYZ Euler angles (radians) in the bone's rest frame.

    Only 3-value (Euler ``XYZ``) rotations are accepted: quaternion or axis-angle
    entries (4 values, newer MPFB files with ``bone_rotation_modes``) raise
    :class:`BodyAssetError`, as do translations (the cmu_mb T-pose has none).
    """
    path = Path(path)
    data = read_json(path, BodyAssetError)
    rot = data.get("bone_rotations") if isinstance(data, dict) else None
    if not isinstance(rot, dict):
        raise BodyAssetError(f"{path}: expected a 'bone_rotations' object")
    modes = data.get("bone_rotation_modes") or {}
    bad = sorted(b for b, v in rot.items() if len(v) != 3 or modes.get(b, "XYZ") != "XYZ")
    if bad:
        raise BodyAssetError(f"{path}: only XYZ Euler rotations are supported; not: {bad}")
    if data.get("bone_translations"):
        raise BodyAssetError(f"{path}: bone translations are not supported ({sorted(data['bone_translations'])})")
    return {b: (float(v[0]), float(v[1]), float(v[2])) for b, v in rot.items()}


def tpose_rotations(data_dir: str | Path | None = None) -> dict[str, tuple[float, float, float]]:
    """The MPFB T-pose of the MakeHuman cmu_mb rig: bone -> XYZ Euler (radians) of ``PoseBone.rotation_euler``.

    Applied to a body built by :func:`datagen.blender.bodies.build_makehuman`
    (rolls as in the rig file), it turns the A-pose rest into a T-pose.
    """
    return read_pose(asset_path(MAKEHUMAN_FILES["tpose"], data_dir))


def placement_position(spec: JointPlacement, vertices: np.ndarray, groups: Mapping[str, np.ndarray]) -> np.ndarray:
    """Position of a bone end from its placement strategy, in the frame and units of ``vertices``.

    ``offset`` (if any) is added as is, so ``vertices`` must already be in metres, world axes.
    """
    if spec.strategy == "CUBE":
        if spec.cube_name not in groups:
            raise BodyAssetError(f"joint cube {spec.cube_name!r} is not a vertex group of the base mesh")
        p = vertices[groups[spec.cube_name]].mean(axis=0)
    elif spec.strategy in ("MEAN", "VERTEX"):
        p = vertices[list(spec.vertex_indices)].mean(axis=0)
    else:  # XYZ
        i, j, k = spec.vertex_indices
        p = np.array([vertices[i, 0], vertices[j, 1], vertices[k, 2]])
    if spec.offset is not None:
        p = p + np.asarray(spec.offset)
    return np.asarray(p, dtype=np.float64)


def check_rig_weights(rig_bones: Iterable[str], weight_bones: Iterable[str], where: str = "") -> None:
    """Raise :class:`BodyAssetError` listing rig bones without weights and weights naming no rig bone."""
    rig, weights = list(rig_bones), set(weight_bones)
    no_weights = [b for b in rig if b not in weights]
    unknown = sorted(weights - set(rig))
    if no_weights or unknown:
        parts = []
        if no_weights:
            parts.append(f"rig bones missing from the weights: {no_weights}")
        if unknown:
            parts.append(f"weights naming bones not in the rig: {unknown}")
        raise BodyAssetError(f"{where}{'; '.join(parts)}")


# --------------------------------------------------------------------------- MakeHuman body


@dataclass(frozen=True)
class BoneSpec:
    """A bone ready for Blender: head/tail in metres, world frame; ``roll`` radians (``EditBone.roll``)."""

    name: str
    parent: str | None
    head: np.ndarray
    tail: np.ndarray
    roll: float
    use_connect: bool = False
    use_inherit_rotation: bool = True
    use_local_location: bool = True
    inherit_scale: str = "FULL"


@dataclass(frozen=True)
class MakeHumanBody:
    """The MakeHuman body, body vertices only, in PoseSynth's world frame.

    Frame: metres, Z up, front -Y, the character's left +X; lowest body vertex
    at z = 0; the root bone's head (``Hips``, the ``joint-pelvis`` cube) at
    x = y = 0. Rest pose = the base mesh's A-pose.

    Attributes:
        vertices: (V, 3) body vertices (V = 13380 for hm08).
        face_sizes, face_vertices: faces as in :class:`ObjMesh`, remapped to ``vertices``.
        corner_uvs: (len(face_vertices), 2) uv of every face corner.
        bones: the rig's bones, parents first.
        weights: bone -> (vertex indices into ``vertices``, weights); per vertex the weights sum to 1.
        source_index: (V,) index of each vertex in ``base.obj``.
        translation: (3,) metres added after :data:`OBJ_TO_BLENDER` (floor and centring).
        files: the asset files read (relative to the data directory).
        shape: the macro values applied (:meth:`MacroShape.to_dict`), ``None`` for the raw base mesh.
    """

    vertices: np.ndarray
    face_sizes: np.ndarray
    face_vertices: np.ndarray
    corner_uvs: np.ndarray
    bones: list[BoneSpec]
    weights: dict[str, tuple[np.ndarray, np.ndarray]]
    source_index: np.ndarray
    translation: np.ndarray
    files: list[str] = field(default_factory=list)
    shape: dict[str, float] | None = None

    @property
    def height(self) -> float:
        """Standing height in metres (vertex z extent)."""
        return float(self.vertices[:, 2].max() - self.vertices[:, 2].min())

    def bone(self, name: str) -> BoneSpec:
        """The bone called ``name``."""
        for b in self.bones:
            if b.name == name:
                return b
        raise KeyError(name)


@lru_cache(maxsize=4)
def _read_assets(mesh: str, vertex_groups: str, rig: str, weights: str) -> tuple[Any, ...]:
    """The MakeHuman asset files, parsed once per process (shaped bodies are assembled per sample)."""
    return read_obj(mesh), read_vertex_groups(vertex_groups), read_rig(rig), read_weights(weights)


def load_makehuman(data_dir: str | Path | None = None, shape: MacroShape | None = None) -> MakeHumanBody:
    """Read and assemble the MakeHuman body from the asset files (see :class:`MakeHumanBody` for the frame).

    Helper geometry and joint cubes are dropped (faces that use them too),
    vertices and weights renumbered, weights normalised per vertex. ``shape``
    (:class:`datagen.bodies.mh_shape.MacroShape`) applies the macro targets to the
    whole base mesh first, so the bones, placed at the joint cubes as for the base
    mesh, are re-fitted to the shaped body; ``None`` is the raw base mesh. The files
    are parsed once per process. Raises :class:`MissingAssetError` for a missing
    file and :class:`BodyAssetError` when the rig and the weights disagree
    (listing the bones) or a body vertex has no weight.
    """
    paths = {k: asset_path(v, data_dir) for k, v in MAKEHUMAN_FILES.items() if k != "tpose"}
    obj, groups, rig, weights = _read_assets(*(str(paths[k]) for k in ("mesh", "vertex_groups", "rig", "weights")))
    check_rig_weights([b.name for b in rig], weights, where=f"{paths['rig'].name} vs {paths['weights'].name}: ")
    if BODY_GROUP not in groups:
        raise BodyAssetError(f"{paths['vertex_groups']}: no {BODY_GROUP!r} group")

    body = np.unique(groups[BODY_GROUP])
    n_src = len(obj.vertices)
    if body.max() >= n_src:
        raise BodyAssetError(f"{paths['vertex_groups']}: body vertices beyond the {n_src} vertices of {paths['mesh']}")
    remap = np.full(n_src, -1, dtype=np.int64)
    remap[body] = np.arange(len(body))

    source = obj.vertices if shape is None else shaped_vertices(shape, data_dir)
    world = source @ OBJ_TO_BLENDER.T  # metres, Z up, front -Y (not yet floored/centred)
    heads = {b.name: placement_position(b.head, world, groups) for b in rig}
    tails = {b.name: placement_position(b.tail, world, groups) for b in rig}
    root = rig[0].name
    translation = np.array([-heads[root][0], -heads[root][1], -world[body, 2].min()])

    # Faces whose every corner is a body vertex.
    corner_face = np.repeat(np.arange(len(obj.face_sizes)), obj.face_sizes)
    corner_ok = remap[obj.face_vertices] >= 0
    face_ok = np.bincount(corner_face, weights=~corner_ok, minlength=len(obj.face_sizes)) == 0
    keep_corner = face_ok[corner_face]
    face_vertices = remap[obj.face_vertices[keep_corner]]
    uv_index = obj.face_uvs[keep_corner]
    corner_uvs = np.zeros((len(face_vertices), 2))
    if len(obj.uvs):
        has_uv = uv_index >= 0
        corner_uvs[has_uv] = obj.uvs[uv_index[has_uv]]

    # Weights on body vertices, normalised per vertex.
    total = np.zeros(len(body))
    kept: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for b in rig:
        idx, w = weights[b.name]
        if len(idx) and (idx.min() < 0 or idx.max() >= n_src):
            raise BodyAssetError(f"{paths['weights']}: bone {b.name!r} weights a vertex outside 0..{n_src - 1}")
        sel = (remap[idx] >= 0) & (w > 0.0)
        kept[b.name] = (remap[idx[sel]], w[sel])
        np.add.at(total, kept[b.name][0], kept[b.name][1])
    unweighted = np.flatnonzero(total <= 0.0)
    if len(unweighted):
        raise BodyAssetError(f"{paths['weights']}: {len(unweighted)} body vertices have no weight "
                             f"(base.obj indices {body[unweighted[:10]].tolist()}...)")
    kept = {name: (idx, w / total[idx]) for name, (idx, w) in kept.items()}

    bones = [BoneSpec(b.name, b.parent, heads[b.name] + translation, tails[b.name] + translation, b.roll,
                      b.use_connect, b.use_inherit_rotation, b.use_local_location, b.inherit_scale) for b in rig]
    return MakeHumanBody(
        vertices=world[body] + translation, face_sizes=obj.face_sizes[face_ok], face_vertices=face_vertices,
        corner_uvs=corner_uvs, bones=bones, weights=kept, source_index=body, translation=translation,
        files=[MAKEHUMAN_FILES[k] for k in ("mesh", "vertex_groups", "rig", "weights")],
        shape=None if shape is None else shape.to_dict(),
    )


def cube_centroids_vs_default_positions(data_dir: str | Path | None = None,
                                        transform: np.ndarray = OBJ_TO_BLENDER,
                                        shape: MacroShape | None = None) -> dict[str, np.ndarray]:
    """Each rig bone end placed from ``base.obj`` (shaped by ``shape``, if given) through ``transform``
    vs its ``default_position`` (metres).

    Returns ``{"names": [...], "computed": (N, 3), "default": (N, 3)}`` with names ``"Bone.head"``/``"Bone.tail"``.
    Used to establish (and test) the OBJ axis/unit convention and the macro shape (MPFB's default human).
    """
    groups = read_vertex_groups(asset_path(MAKEHUMAN_FILES["vertex_groups"], data_dir))
    rig = read_rig(asset_path(MAKEHUMAN_FILES["rig"], data_dir))
    source = (read_obj(asset_path(MAKEHUMAN_FILES["mesh"], data_dir)).vertices if shape is None
              else shaped_vertices(shape, data_dir))
    world = source @ np.asarray(transform).T
    names, computed, default = [], [], []
    for b in rig:
        for end, spec in (("head", b.head), ("tail", b.tail)):
            if spec.default_position is None:
                continue
            names.append(f"{b.name}.{end}")
            computed.append(placement_position(spec, world, groups))
            default.append(spec.default_position)
    return {"names": names, "computed": np.array(computed), "default": np.array(default)}
