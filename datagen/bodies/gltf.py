"""glTF 2.0 binary (.glb) bodies: the JSON chunk and the skeleton in Blender's frame (bpy-free)."""

from __future__ import annotations

import json
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from datagen.bodies.assets import BodyAssetError

#: glTF (metres, Y up, front +Z) -> Blender world (metres, Z up, front -Y): ``(x, -z, y)``.
GLTF_TO_BLENDER: np.ndarray = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

#: The Quaternius body, relative to the data directory.
QUATERNIUS_FILE = "bodies/quaternius/modular_men_Casual.glb"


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
