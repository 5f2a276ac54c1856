"""The target of a retarget (bpy-free): a body rig's rest pose (:class:`TargetRig`) and the retarget errors."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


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
