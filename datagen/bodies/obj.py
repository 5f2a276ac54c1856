"""Wavefront OBJ meshes as stored (file units and axes), read without Blender (numpy only).

Used for the MakeHuman base mesh (``bodies/makehuman/base.obj``, decimetres, Y up, front +Z) and,
through the same reader, any OBJ asset fitted to it (clothes).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datagen.bodies.assets import BodyAssetError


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
