"""Body asset files and bone maps, read without Blender (numpy only).

PoseSynth builds two asset bodies from CC0 files in the data directory
(:func:`datagen.paths.data_dir`); the files are never copied into the project.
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

Bone maps (``datagen/bone_maps/*.json``, grammar in ``docs/bodies.md``): for
each rig, which bone realises which canonical segment (:func:`load_bone_map`).
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from datagen import mocap
from datagen.core.files import read_json
from datagen.core.paths import DATA_DIR_ENV
from datagen.core.paths import data_dir as default_data_dir

# --------------------------------------------------------------------------- constants

#: OBJ (MakeHuman: decimetres, Y up, front +Z) -> world (metres, Z up, front -Y): ``0.1 * (x, -z, y)``.
OBJ_TO_BLENDER: np.ndarray = 0.1 * np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

#: glTF (metres, Y up, front +Z) -> Blender world (metres, Z up, front -Y): ``(x, -z, y)``.
GLTF_TO_BLENDER: np.ndarray = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

#: MakeHuman asset files, relative to the data directory.
MAKEHUMAN_FILES: dict[str, str] = {
    "mesh": "bodies/makehuman/base.obj",
    "vertex_groups": "bodies/makehuman/basemesh_vertex_groups.json",
    "rig": "bodies/makehuman/rigs/rig.cmu_mb.json",
    "weights": "bodies/makehuman/rigs/weights.cmu_mb.json",
    "tpose": "bodies/makehuman/rigs/cmu_mb_t-pose.json",
}

#: The Quaternius body, relative to the data directory.
QUATERNIUS_FILE = "bodies/quaternius/modular_men_Casual.glb"

#: Vertex group of ``basemesh_vertex_groups.json`` that holds the body (everything else is helpers/cubes).
BODY_GROUP = "body"

#: Folder of the built-in bone maps.
BONE_MAP_DIR = Path(__file__).resolve().parent / "bone_maps"

#: Bone-map value of a bone that realises no canonical segment and keeps its rest pose relative to its parent.
FOLLOW_PARENT = "follow_parent"

_BONE_MAP_KEYS = {"kind", "name", "description", "body", "rig", "root", "rest_pose", "unrealised", "bones", "joints"}


# --------------------------------------------------------------------------- errors


class BodyAssetError(ValueError):
    """A body asset file is malformed or inconsistent (names the file and what is wrong)."""


class MissingAssetError(FileNotFoundError):
    """A body asset file is not in the data directory (names the file and the directory)."""


class BoneMapError(ValueError):
    """A bone-map file is invalid; the message lists every problem found."""


def asset_path(relative: str, data_dir: str | Path | None = None) -> Path:
    """Absolute path of an asset file inside the data directory; :class:`MissingAssetError` if absent.

    ``data_dir`` defaults to :func:`datagen.paths.data_dir` (``$POSESYNTH_DATA_DIR`` or ``../shared/data``).
    """
    root = Path(data_dir).expanduser().resolve() if data_dir is not None else default_data_dir()
    path = root / relative
    if not path.is_file():
        raise MissingAssetError(
            f"body asset file {relative!r} not found: {path} is missing from the PoseSynth data directory {root} "
            f"(pass data_dir= or set {DATA_DIR_ENV}; the files are listed in the data directory's SOURCES.md)"
        )
    return path


# --------------------------------------------------------------------------- OBJ


@dataclass(frozen=True)
class ObjMesh:
    """A Wavefront OBJ mesh as stored (file units and axes).

    Attributes:
        vertices: (V, 3) positions, file units/axes.
        uvs: (T, 2) texture coordinates.
        face_sizes: (F,) corner count of each face.
        face_vertices: (sum(face_sizes),) 0-based vertex index of every face corner, face after face.
        face_uvs: same length, 0-based uv index of every corner (-1 where the corner has none).
        face_groups: (F,) index into ``groups`` of the ``g`` group each face belongs to.
        groups: group names in order of first appearance.
    """

    vertices: np.ndarray
    uvs: np.ndarray
    face_sizes: np.ndarray
    face_vertices: np.ndarray
    face_uvs: np.ndarray
    face_groups: np.ndarray
    groups: list[str]

    @property
    def face_starts(self) -> np.ndarray:
        """(F,) offset of each face's first corner in ``face_vertices``."""
        return np.concatenate([[0], np.cumsum(self.face_sizes)[:-1]]).astype(np.int64)


def read_obj(path: str | Path) -> ObjMesh:
    """Read the vertices, uvs, faces and face groups of an OBJ file (normals and materials ignored)."""
    path = Path(path)
    verts: list[str] = []
    uvs: list[str] = []
    sizes: list[int] = []
    fv: list[int] = []
    fuv: list[int] = []
    fgroups: list[int] = []
    groups: list[str] = []
    group_index: dict[str, int] = {}
    current = -1
    with open(path, encoding="utf-8") as fh:
        for lineno, line in enumerate(fh, 1):
            if line.startswith("v "):
                verts.append(line[2:])
            elif line.startswith("vt "):
                uvs.append(line[3:])
            elif line.startswith("f "):
                corners = line.split()[1:]
                if len(corners) < 3:
                    raise BodyAssetError(f"{path}, line {lineno}: face with {len(corners)} corners")
                for c in corners:
                    parts = c.split("/")
                    fv.append(int(parts[0]))
                    fuv.append(int(parts[1]) if len(parts) > 1 and parts[1] else 0)
                sizes.append(len(corners))
                if current < 0:
                    current = group_index.setdefault("default", len(groups))
                    if current == len(groups):
                        groups.append("default")
                fgroups.append(current)
            elif line.startswith("g "):
                name = line[2:].strip() or "default"
                if name not in group_index:
                    group_index[name] = len(groups)
                    groups.append(name)
                current = group_index[name]
    V = np.array([s.split()[:3] for s in verts], dtype=np.float64).reshape(-1, 3)
    T = np.array([s.split()[:2] for s in uvs], dtype=np.float64).reshape(-1, 2)
    face_vertices = np.asarray(fv, dtype=np.int64)
    face_uvs = np.asarray(fuv, dtype=np.int64)
    # OBJ indices are 1-based; negative ones count from the end (relative indices).
    face_vertices = np.where(face_vertices > 0, face_vertices - 1, len(V) + face_vertices)
    face_uvs = np.where(face_uvs > 0, face_uvs - 1, np.where(face_uvs < 0, len(T) + face_uvs, -1))
    if len(face_vertices) and (face_vertices.min() < 0 or face_vertices.max() >= len(V)):
        raise BodyAssetError(f"{path}: a face refers to a vertex outside 1..{len(V)}")
    if len(face_uvs) and face_uvs.max() >= len(T):
        raise BodyAssetError(f"{path}: a face refers to a texture coordinate outside 1..{len(T)}")
    return ObjMesh(V, T, np.asarray(sizes, dtype=np.int64), face_vertices, face_uvs,
                   np.asarray(fgroups, dtype=np.int64), groups)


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


def load_makehuman(data_dir: str | Path | None = None) -> MakeHumanBody:
    """Read and assemble the MakeHuman body from the asset files (see :class:`MakeHumanBody` for the frame).

    Helper geometry and joint cubes are dropped (faces that use them too),
    vertices and weights renumbered, weights normalised per vertex. Raises
    :class:`MissingAssetError` for a missing file and :class:`BodyAssetError`
    when the rig and the weights disagree (listing the bones) or a body vertex
    has no weight.
    """
    paths = {k: asset_path(v, data_dir) for k, v in MAKEHUMAN_FILES.items() if k != "tpose"}
    obj = read_obj(paths["mesh"])
    groups = read_vertex_groups(paths["vertex_groups"])
    rig = read_rig(paths["rig"])
    weights = read_weights(paths["weights"])
    check_rig_weights([b.name for b in rig], weights, where=f"{paths['rig'].name} vs {paths['weights'].name}: ")
    if BODY_GROUP not in groups:
        raise BodyAssetError(f"{paths['vertex_groups']}: no {BODY_GROUP!r} group")

    body = np.unique(groups[BODY_GROUP])
    n_src = len(obj.vertices)
    if body.max() >= n_src:
        raise BodyAssetError(f"{paths['vertex_groups']}: body vertices beyond the {n_src} vertices of {paths['mesh']}")
    remap = np.full(n_src, -1, dtype=np.int64)
    remap[body] = np.arange(len(body))

    world = obj.vertices @ OBJ_TO_BLENDER.T  # metres, Z up, front -Y (not yet floored/centred)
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
    )


def cube_centroids_vs_default_positions(data_dir: str | Path | None = None,
                                        transform: np.ndarray = OBJ_TO_BLENDER) -> dict[str, np.ndarray]:
    """Each rig bone end placed from ``base.obj`` through ``transform`` vs its ``default_position`` (metres).

    Returns ``{"names": [...], "computed": (N, 3), "default": (N, 3)}`` with names ``"Bone.head"``/``"Bone.tail"``.
    Used to establish (and test) the OBJ axis/unit convention.
    """
    obj = read_obj(asset_path(MAKEHUMAN_FILES["mesh"], data_dir))
    groups = read_vertex_groups(asset_path(MAKEHUMAN_FILES["vertex_groups"], data_dir))
    rig = read_rig(asset_path(MAKEHUMAN_FILES["rig"], data_dir))
    world = obj.vertices @ np.asarray(transform).T
    names, computed, default = [], [], []
    for b in rig:
        for end, spec in (("head", b.head), ("tail", b.tail)):
            if spec.default_position is None:
                continue
            names.append(f"{b.name}.{end}")
            computed.append(placement_position(spec, world, groups))
            default.append(spec.default_position)
    return {"names": names, "computed": np.array(computed), "default": np.array(default)}


# --------------------------------------------------------------------------- glTF (Quaternius)


def read_glb(path: str | Path) -> tuple[dict[str, Any], bytes]:
    """The JSON document and the BIN chunk (``b""`` if none) of a binary glTF 2.0 file."""
    path = Path(path)
    data = path.read_bytes()
    if len(data) < 20 or data[:4] != b"glTF":
        raise BodyAssetError(f"{path}: not a binary glTF file (magic {data[:4]!r})")
    _, version, length = struct.unpack_from("<4sII", data, 0)
    if version != 2:
        raise BodyAssetError(f"{path}: glTF version {version}, expected 2")
    offset, doc, binary = 12, None, b""
    while offset + 8 <= min(length, len(data)):
        chunk_len, chunk_type = struct.unpack_from("<I4s", data, offset)
        chunk = data[offset + 8: offset + 8 + chunk_len]
        if chunk_type == b"JSON":
            doc = json.loads(chunk.decode("utf-8"))
        elif chunk_type == b"BIN\x00":
            binary = bytes(chunk)
        offset += 8 + chunk_len
    if doc is None:
        raise BodyAssetError(f"{path}: no JSON chunk")
    return doc, binary


def _quat_xyzw_to_matrix(q: Sequence[float]) -> np.ndarray:
    x, y, z, w = (float(v) for v in q)
    n = x * x + y * y + z * z + w * w
    s = 2.0 / n if n > 0 else 0.0
    return np.array([
        [1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
        [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
        [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)],
    ])


def gltf_node_local_matrix(node: Mapping[str, Any]) -> np.ndarray:
    """4x4 local transform of a glTF node (``matrix`` column-major, or T * R * S)."""
    if "matrix" in node:
        return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T
    M = np.eye(4)
    M[:3, :3] = _quat_xyzw_to_matrix(node.get("rotation", (0, 0, 0, 1))) * np.asarray(node.get("scale", (1, 1, 1)))
    M[:3, 3] = node.get("translation", (0, 0, 0))
    return M


def gltf_world_matrices(doc: Mapping[str, Any]) -> dict[int, np.ndarray]:
    """World 4x4 (glTF frame) of every node reachable from the default scene."""
    nodes = doc.get("nodes", [])
    scene = doc.get("scenes", [{}])[doc.get("scene", 0)] if doc.get("scenes") else {"nodes": list(range(len(nodes)))}
    out: dict[int, np.ndarray] = {}
    stack = [(i, np.eye(4)) for i in scene.get("nodes", [])]
    while stack:
        i, parent = stack.pop()
        M = parent @ gltf_node_local_matrix(nodes[i])
        out[i] = M
        stack.extend((c, M) for c in nodes[i].get("children", []))
    return out


@dataclass(frozen=True)
class GltfSkeleton:
    """Joints of a glTF skin in Blender's world axes (metres, Z up; the importer's axis change applied).

    Attributes:
        joint_names: names of the skin's joints (skin order).
        parents: parent joint name per joint (``None`` for the top joint).
        positions: joint name -> (3,) world position.
        end_sites: joint name -> (3,) position of its non-joint leaf child (e.g. ``Head`` -> ``Head_end``).
    """

    joint_names: list[str]
    parents: dict[str, str | None]
    positions: dict[str, np.ndarray]
    end_sites: dict[str, np.ndarray]


def read_gltf_skeleton(path: str | Path, skin: int = 0) -> GltfSkeleton:
    """The joints and end sites of ``skin`` in a .glb, in Blender world axes (see :data:`GLTF_TO_BLENDER`)."""
    path = Path(path)
    doc, _ = read_glb(path)
    skins = doc.get("skins") or []
    if skin >= len(skins):
        raise BodyAssetError(f"{path}: no skin {skin} (the file has {len(skins)})")
    nodes = doc["nodes"]
    world = gltf_world_matrices(doc)
    joints = list(skins[skin]["joints"])
    joint_set = set(joints)
    parent_of = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}
    names = [nodes[j].get("name", f"joint{j}") for j in joints]
    if len(set(names)) != len(names):
        raise BodyAssetError(f"{path}: duplicate joint names in skin {skin}")

    def to_blender(i: int) -> np.ndarray:
        return GLTF_TO_BLENDER @ world[i][:3, 3]

    parents = {}
    for j, name in zip(joints, names, strict=True):
        p = parent_of.get(j)
        parents[name] = nodes[p].get("name") if p in joint_set else None
    positions = {name: to_blender(j) for j, name in zip(joints, names, strict=True)}
    end_sites = {}
    for j, name in zip(joints, names, strict=True):
        extra = [c for c in nodes[j].get("children", []) if c not in joint_set and "mesh" not in nodes[c]
                 and not nodes[c].get("children")]
        if extra and not any(c in joint_set for c in nodes[j].get("children", [])):
            end_sites[name] = to_blender(extra[0])
    return GltfSkeleton(names, parents, positions, end_sites)


# --------------------------------------------------------------------------- bone maps


@dataclass(frozen=True)
class Segment:
    """A canonical segment realised by a bone: the bone's head sits at ``head``, it points towards ``tail``."""

    head: str
    tail: str


#: A weighted bone end: (weight, ``"head"`` | ``"tail"``, bone name).
JointTerm = tuple[float, str, str]


@dataclass(frozen=True)
class BoneMap:
    """Which bone of a body rig realises which canonical segment (grammar: ``docs/bodies.md``).

    Attributes:
        name: the map's name (file name without ``.json`` unless the file says otherwise).
        path: the file it was read from.
        bones: every bone of the rig, in file order -> :class:`Segment`, or ``None`` for ``"follow_parent"``.
        root: the bone that receives the root (pelvis) translation.
        rest_pose: pose file (relative to the data directory) that brings the rest pose to a T-pose, or ``None``.
        unrealised: canonical joints that no bone end realises.
        joints: explicit canonical joint positions on the rig (``"joints"`` in the file): joint -> terms
            (weights sum to 1); see :meth:`joint_terms` for the derived ones.
        body, rig, description: free-form metadata.
    """

    name: str
    path: Path
    bones: dict[str, Segment | None]
    root: str
    rest_pose: str | None = None
    unrealised: tuple[str, ...] = ()
    joints: dict[str, tuple[JointTerm, ...]] = field(default_factory=dict)
    body: str | None = None
    rig: str | None = None
    description: str = ""

    @property
    def mapped(self) -> dict[str, Segment]:
        """Bones that realise a segment (file order)."""
        return {b: s for b, s in self.bones.items() if s is not None}

    @property
    def follow_parent(self) -> list[str]:
        """Bones that keep their rest pose relative to their parent."""
        return [b for b, s in self.bones.items() if s is None]

    def bone_with_head(self, joint: str) -> str | None:
        """The first mapped bone whose head is canonical ``joint`` (``None`` if none)."""
        return next((b for b, s in self.mapped.items() if s.head == joint), None)

    def bone_with_tail(self, joint: str) -> str | None:
        """The mapped bone that points to canonical ``joint`` (at most one; ``None`` if none)."""
        return next((b for b, s in self.mapped.items() if s.tail == joint), None)

    def joint_terms(self) -> dict[str, tuple[JointTerm, ...]]:
        """Where each realised canonical joint is on the rig, canonical order.

        An explicit ``"joints"`` entry wins; otherwise the head of the first
        mapped bone whose head is the joint, else the tail of the bone that
        points to it.
        """
        out: dict[str, tuple[JointTerm, ...]] = {}
        for joint in mocap.canonical_joints():
            if joint in self.joints:
                out[joint] = self.joints[joint]
            elif (b := self.bone_with_head(joint)) is not None:
                out[joint] = ((1.0, "head", b),)
            elif (b := self.bone_with_tail(joint)) is not None:
                out[joint] = ((1.0, "tail", b),)
        return out

    def canonical_positions(self, heads: Mapping[str, Sequence[float]],
                            tails: Mapping[str, Sequence[float]]) -> dict[str, np.ndarray]:
        """Canonical joint positions from bone heads/tails (any frame, e.g. armature space, metres)."""
        return {j: sum(w * np.asarray(heads[b] if end == "head" else tails[b], dtype=np.float64)
                       for w, end, b in terms)
                for j, terms in self.joint_terms().items()}

    def check_bones(self, bone_names: Iterable[str], where: str = "") -> None:
        """Raise :class:`BoneMapError` unless the map lists exactly the bones ``bone_names`` (lists both ways).

        Bones named in ``joints`` must be rig bones too.
        """
        rig = list(bone_names)
        missing = [b for b in rig if b not in self.bones]
        extra = [b for b in self.bones if b not in set(rig)]
        extra += sorted({b for terms in self.joints.values() for _, _, b in terms} - set(rig) - set(extra))
        if missing or extra:
            parts = []
            if missing:
                parts.append(f"rig bones not in the bone map: {missing}")
            if extra:
                parts.append(f"bone-map bones not in the rig: {extra}")
            raise BoneMapError(f"{where}bone map {self.name!r} ({self.path}): {'; '.join(parts)}")

    def rest_pose_path(self, data_dir: str | Path | None = None) -> Path | None:
        """Absolute path of ``rest_pose`` in the data directory (``None`` when the rest pose is already a T-pose)."""
        return None if self.rest_pose is None else asset_path(self.rest_pose, data_dir)


def list_bone_maps() -> list[str]:
    """Names of the built-in bone maps."""
    return sorted(p.stem for p in BONE_MAP_DIR.glob("*.json"))


def _pairs_no_duplicates(dups: list[str]) -> Any:
    def hook(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k, v in pairs:
            if k in out:
                dups.append(k)
            out[k] = v
        return out
    return hook


def _canonical_ancestors() -> dict[str, set[str]]:
    names = mocap.canonical_joints()
    parents = mocap.canonical_parents()
    out: dict[str, set[str]] = {}
    for i, n in enumerate(names):
        anc, p = set(), parents[i]
        while p >= 0:
            anc.add(names[p])
            p = parents[p]
        out[n] = anc
    return out


def load_bone_map(name_or_path: str | Path) -> BoneMap:
    """Load and validate a bone map: a built-in name (``"makehuman_cmu_mb"``, ``"quaternius"``) or a JSON path.

    Raises :class:`BoneMapError` listing every problem: unknown canonical
    joint names, duplicate bones, two bones realising the same segment or
    pointing to the same joint, a segment whose tail is not below its head in
    the canonical tree, a bad root, canonical joints neither realised nor listed
    in ``"unrealised"``, and malformed entries.
    """
    p = Path(name_or_path)
    if p.suffix == ".json" or p.is_file() or len(p.parts) > 1:
        path = p.expanduser()
    else:
        path = BONE_MAP_DIR / f"{name_or_path}.json"
        if not path.is_file():
            raise BoneMapError(f"unknown bone map {str(name_or_path)!r}: built-in ones are {list_bone_maps()}")
    if not path.is_file():
        raise BoneMapError(f"bone map file {path} not found")
    dups: list[str] = []
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh, object_pairs_hook=_pairs_no_duplicates(dups))
    except json.JSONDecodeError as exc:
        raise BoneMapError(f"{path}: not valid JSON ({exc})") from exc
    errors: list[str] = []
    if dups:
        errors.append(f"duplicate keys (bones listed twice?): {sorted(set(dups))}")
    if not isinstance(data, dict):
        raise BoneMapError(f"{path}: expected a JSON object")
    if data.get("kind") != "bone_map":
        errors.append(f"'kind' must be \"bone_map\", got {data.get('kind')!r}")
    unknown_keys = sorted(set(data) - _BONE_MAP_KEYS)
    if unknown_keys:
        errors.append(f"unknown keys {unknown_keys} (allowed: {sorted(_BONE_MAP_KEYS)})")

    canonical = mocap.canonical_joints()
    canon_set = set(canonical)
    ancestors = _canonical_ancestors()
    bones_raw = data.get("bones")
    bones: dict[str, Segment | None] = {}
    unknown_joints: list[str] = []
    if not isinstance(bones_raw, dict) or not bones_raw:
        errors.append("'bones' must be a non-empty object "
                      "{bone: {\"head\": joint, \"tail\": joint} | \"follow_parent\"}")
        bones_raw = {}
    for bone, spec in bones_raw.items():
        if spec == FOLLOW_PARENT:
            bones[bone] = None
            continue
        if not isinstance(spec, dict) or set(spec) != {"head", "tail"} or not all(
                isinstance(spec[k], str) for k in ("head", "tail")):
            errors.append(f"bone {bone!r}: expected {{\"head\": joint, \"tail\": joint}} or \"{FOLLOW_PARENT}\", "
                          f"got {spec!r}")
            continue
        seg = Segment(spec["head"], spec["tail"])
        bad = [j for j in (seg.head, seg.tail) if j not in canon_set]
        if bad:
            unknown_joints.extend(f"{bone}: {j}" for j in bad)
            continue
        if seg.head not in ancestors[seg.tail]:
            errors.append(f"bone {bone!r}: {seg.tail!r} is not below {seg.head!r} in the canonical tree")
        bones[bone] = seg
    if unknown_joints:
        errors.append(f"unknown canonical joint names: {unknown_joints} (canonical: {canonical})")

    mapped = {b: s for b, s in bones.items() if s is not None}
    by_segment: dict[tuple[str, str], list[str]] = {}
    by_tail: dict[str, list[str]] = {}
    for b, s in mapped.items():
        by_segment.setdefault((s.head, s.tail), []).append(b)
        by_tail.setdefault(s.tail, []).append(b)
    dup_seg = {f"{h}->{t}": bs for (h, t), bs in by_segment.items() if len(bs) > 1}
    if dup_seg:
        errors.append(f"segments realised by more than one bone: {dup_seg}")
    dup_tail = {t: bs for t, bs in by_tail.items() if len(bs) > 1 and f"{mapped[bs[0]].head}->{t}" not in dup_seg}
    if dup_tail:
        errors.append(f"canonical joints pointed to by more than one bone: {dup_tail}")

    joints: dict[str, tuple[JointTerm, ...]] = {}
    joints_raw = data.get("joints", {})
    if not isinstance(joints_raw, dict):
        errors.append("'joints' must be an object {canonical joint: {\"head\" | \"tail\": bone} | {\"mean\": [...]}}")
        joints_raw = {}
    for joint, spec in joints_raw.items():
        if joint not in canon_set:
            errors.append(f"'joints': unknown canonical joint name {joint!r}")
            continue
        terms_raw = spec.get("mean") if isinstance(spec, dict) and set(spec) == {"mean"} else [spec]
        terms: list[JointTerm] = []
        if not isinstance(terms_raw, list) or not terms_raw:
            terms_raw = [None]
        for t in terms_raw:
            if not (isinstance(t, dict) and len(t) == 1 and next(iter(t)) in ("head", "tail")
                    and isinstance(next(iter(t.values())), str)):
                errors.append(f"'joints' {joint!r}: expected {{\"head\": bone}}, {{\"tail\": bone}} or "
                              f"{{\"mean\": [those]}}, got {spec!r}")
                break
            end, bone = next(iter(t.items()))
            terms.append((0.0, end, bone))
        else:
            joints[joint] = tuple((1.0 / len(terms), end, bone) for _, end, bone in terms)

    root = data.get("root")
    if not isinstance(root, str):
        errors.append("'root' must name the bone that receives the root translation")
    elif root not in bones_raw:
        errors.append(f"root bone {root!r} is not in 'bones'")
    elif root in bones and bones[root] is None:
        errors.append(f"root bone {root!r} must realise a segment, not follow its parent")

    rest_pose = data.get("rest_pose")
    if rest_pose is not None and (not isinstance(rest_pose, str) or Path(rest_pose).is_absolute()
                                  or ".." in Path(rest_pose).parts):
        errors.append(f"'rest_pose' must be null or a path relative to the data directory, got {rest_pose!r}")

    unrealised_raw = data.get("unrealised", [])
    if not isinstance(unrealised_raw, list) or not all(isinstance(j, str) for j in unrealised_raw):
        errors.append("'unrealised' must be a list of canonical joint names")
        unrealised_raw = []
    bad_unrealised = [j for j in unrealised_raw if j not in canon_set]
    if bad_unrealised:
        errors.append(f"unknown canonical joint names in 'unrealised': {bad_unrealised}")
    realised = {j for s in mapped.values() for j in (s.head, s.tail)} | set(joints)
    not_listed = [j for j in canonical if j not in realised and j not in unrealised_raw]
    wrongly_listed = [j for j in unrealised_raw if j in realised]
    if not_listed:
        errors.append(f"canonical joints realised by no bone and not listed in 'unrealised': {not_listed}")
    if wrongly_listed:
        errors.append(f"joints listed in 'unrealised' but realised by a bone: {wrongly_listed}")
    if errors:
        raise BoneMapError(f"{path}: invalid bone map:\n  - " + "\n  - ".join(errors))
    return BoneMap(
        name=str(data.get("name") or path.stem), path=path, bones=bones, root=root, rest_pose=rest_pose,
        unrealised=tuple(unrealised_raw), joints=joints, body=data.get("body"), rig=data.get("rig"),
        description=str(data.get("description", "")),
    )
