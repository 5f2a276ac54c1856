"""The target of a retarget (bpy-free): a body rig's rest pose (:class:`TargetRig`) and its bone map."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from datagen.mocap import canonical_joints


class RetargetError(ValueError):
    """The motion, the rig or the bone map cannot be used; the message says what is wrong."""


# ----------------------------------------------------------------------------------------------- rig + map


@dataclass
class TargetRig:
    """A body rig's rest pose.

    Attributes:
        name: rig (armature object) name.
        bone_names: ``B`` bone names, parents before children.
        parents: ``(B,)`` parent index, -1 for roots.
        rest_rotations: ``(B, 3, 3)`` armature-space rest frames (``bone.matrix_local``), Y along the bone.
        heads, tails: ``(B, 3)`` armature-space rest head and tail positions, metres.
        object_matrix: ``(4, 4)`` the armature object's ``matrix_world`` (no scale).
    """

    name: str
    bone_names: list[str]
    parents: np.ndarray
    rest_rotations: np.ndarray
    heads: np.ndarray
    tails: np.ndarray
    object_matrix: np.ndarray = field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        self.parents = np.asarray(self.parents, dtype=np.int64)
        self.rest_rotations = np.asarray(self.rest_rotations, dtype=np.float64)
        self.heads = np.asarray(self.heads, dtype=np.float64)
        self.tails = np.asarray(self.tails, dtype=np.float64)
        self.object_matrix = np.asarray(self.object_matrix, dtype=np.float64)
        n = len(self.bone_names)
        if len(set(self.bone_names)) != n:
            dup = sorted({b for b in self.bone_names if self.bone_names.count(b) > 1})
            raise RetargetError(f"rig {self.name!r}: duplicate bone names {dup}")
        for i, p in enumerate(self.parents):
            if p >= i:
                raise RetargetError(f"rig {self.name!r}: bones must be ordered parents first ({self.bone_names[i]})")
        lengths = np.linalg.norm(self.tails - self.heads, axis=1)
        if np.any(lengths < 1e-6):
            bad = [self.bone_names[i] for i in np.flatnonzero(lengths < 1e-6)]
            raise RetargetError(f"rig {self.name!r}: zero-length bones {bad}")
        R = self.object_matrix[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-5):
            raise RetargetError(f"rig {self.name!r}: the armature object is scaled or sheared; apply its scale first")

    def index(self, bone: str) -> int:
        return self.bone_names.index(bone)

    @property
    def world_rest_rotations(self) -> np.ndarray:
        return self.object_matrix[:3, :3] @ self.rest_rotations

    @property
    def world_heads(self) -> np.ndarray:
        return self.heads @ self.object_matrix[:3, :3].T + self.object_matrix[:3, 3]

    @property
    def world_tails(self) -> np.ndarray:
        return self.tails @ self.object_matrix[:3, :3].T + self.object_matrix[:3, 3]


@dataclass
class BoneMap:
    """Which rig bone realises which canonical segment.

    Attributes:
        name: the map's name.
        root: the bone that carries the root translation.
        bones: bone -> (canonical joint at its head, canonical joint it points to).
        joints: canonical joint -> list of (weight, "head" | "tail", bone) giving its position on the
            rig; derived from ``bones`` where not given (a canonical joint that is some mapped bone's
            head or tail), plus explicit entries such as the pelvis as the mean of the hip bones' heads.
    """

    name: str
    root: str
    bones: dict[str, tuple[str, str]]
    joints: dict[str, list[tuple[float, str, str]]] = field(default_factory=dict)
    source: str = ""

    def __post_init__(self) -> None:
        canon = set(canonical_joints())
        bad = sorted({j for pair in self.bones.values() for j in pair} - canon | set(self.joints) - canon)
        if bad:
            raise RetargetError(f"bone map {self.name!r}: unknown canonical joints {bad}")
        derived: dict[str, list[tuple[float, str, str]]] = {}
        for bone, (head, _tail) in self.bones.items():
            derived.setdefault(head, [(1.0, "head", bone)])
        for bone, (_head, tail) in self.bones.items():
            if tail not in derived:
                derived[tail] = [(1.0, "tail", bone)]
        self.joints = {**derived, **self.joints}

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "") -> BoneMap:
        """Build from the JSON form (grammar: ``docs/bodies.md``)."""
        where = source or "bone map"
        try:
            bones = {b: (v["head"], v["tail"]) for b, v in data["bones"].items() if v != "follow_parent"}
            joints = {}
            for c, spec in data.get("joints", {}).items():
                terms = spec["mean"] if "mean" in spec else [spec]
                joints[c] = [(1.0 / len(terms), "head" if "head" in t else "tail", t.get("head", t.get("tail")))
                             for t in terms]
            return cls(name=data.get("name", Path(source).stem), root=data["root"], bones=bones, joints=joints,
                       source=source)
        except (KeyError, TypeError, AttributeError) as exc:
            raise RetargetError(f"{where}: malformed bone map ({exc!r} missing or wrong type)") from None

    @classmethod
    def load(cls, name_or_path: str | Path) -> BoneMap:
        """Load ``datagen/bone_maps/NAME.json`` or a JSON file path, validated by
        :func:`datagen.bodies.bone_map.load_bone_map` (which lists every problem of the file)."""
        from datagen.bodies.bone_map import BoneMapError, load_bone_map

        try:
            asset_map = load_bone_map(name_or_path)
        except BoneMapError as exc:
            raise RetargetError(str(exc)) from None
        bones = {b: (seg.head, seg.tail) for b, seg in asset_map.mapped.items()}
        return cls(name=asset_map.name, root=asset_map.root, bones=bones,
                   joints={c: list(terms) for c, terms in asset_map.joints.items()}, source=str(asset_map.path))

    def check(self, rig: TargetRig) -> None:
        """Raise RetargetError listing every mapped bone the rig lacks."""
        used = {self.root, *self.bones, *(b for terms in self.joints.values() for _, _, b in terms)}
        missing = sorted(used - set(rig.bone_names))
        if missing:
            raise RetargetError(
                f"rig {rig.name!r} lacks bones named in bone map {self.name!r}: {', '.join(missing)}"
            )
        for needed in ("pelvis", "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle"):
            if needed not in self.joints:
                raise RetargetError(f"bone map {self.name!r}: canonical joint {needed!r} is not on the rig")

    def positions(self, rig: TargetRig, heads: np.ndarray, tails: np.ndarray) -> tuple[list[str], np.ndarray]:
        """Canonical joint positions (..., K, 3) from rig bone heads/tails (..., B, 3), canonical order."""
        names = [c for c in canonical_joints() if c in self.joints]
        out = np.zeros((*heads.shape[:-2], len(names), 3))
        for k, c in enumerate(names):
            for w, end, bone in self.joints[c]:
                b = rig.index(bone)
                out[..., k, :] += w * (heads[..., b, :] if end == "head" else tails[..., b, :])
        return names, out
