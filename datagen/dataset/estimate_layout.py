"""The armature layout of an imported estimate (bpy-free): one bone per joint, lengths, the default camera pose."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from datagen.core.geometry import unit_or_none

#: OpenCV world-to-camera used when an estimate has no camera pose: camera at the origin,
#: optical axis = world +Y, image right = world +X, image down = world -Z.
DEFAULT_WORLD_TO_CAMERA = np.array([[1.0, 0.0, 0.0, 0.0],
                                    [0.0, 0.0, -1.0, 0.0],
                                    [0.0, 1.0, 0.0, 0.0],
                                    [0.0, 0.0, 0.0, 1.0]])
#: Length (metres) of a root joint's bone when it has no child to size it from (else half the
#: first child bone, clamped to [0.05, 0.15] m).
ROOT_BONE_LENGTH = 0.1
#: Shortest bone (metres; Blender deletes bones under 1e-6 m): a joint nearer to its parent gets a
#: bone of this length that ends at it.
MIN_BONE_LENGTH = 1e-5


# =========================================================================== bone layout (numpy)


@dataclass(frozen=True)
class BoneSpec:
    """One bone of an estimate armature (armature space = Blender camera frame, metres)."""

    name: str
    head: tuple[float, float, float]
    tail: tuple[float, float, float]
    parent: str | None
    connect: bool
    roll_towards: tuple[float, float, float]


def bone_layout(names: Sequence[str], joints: np.ndarray, parents: Sequence[int],
                min_bone_length: float = MIN_BONE_LENGTH) -> list[BoneSpec]:
    """Bones (parents first) for joints (J, 3) in the Blender camera frame; see the module docstring."""
    joints = np.asarray(joints, dtype=np.float64)
    up = np.array([0.0, 1.0, 0.0])  # image up in the Blender camera frame
    children: dict[int, list[int]] = {j: [] for j in range(len(names))}
    for j, p in enumerate(parents):
        if p >= 0:
            children[p].append(j)
    order: list[int] = []

    def visit(j: int) -> None:
        order.append(j)
        for c in children[j]:
            visit(c)

    for j, p in enumerate(parents):
        if p < 0:
            visit(j)
    out = []
    for j in order:
        p = parents[j]
        tail = joints[j]
        if p >= 0:
            head, connect = joints[p], True
            if np.linalg.norm(tail - head) < min_bone_length:  # coincident joints: a tiny bone below the joint
                head, connect = tail - min_bone_length * up, False
        else:
            d, length = None, ROOT_BONE_LENGTH
            for c in children[j]:
                d = unit_or_none(joints[c] - tail)
                if d is not None:
                    length = float(np.clip(0.5 * np.linalg.norm(joints[c] - tail), 0.05, 0.15))
                    break
            head, connect = tail - length * (d if d is not None else up), False
        axis = unit_or_none(tail - head)
        towards = unit_or_none(-(head + tail) / 2.0)  # from the bone to the camera centre
        if towards is None or axis is None or abs(float(np.dot(towards, axis))) > 0.999:
            towards = np.array([0.0, 0.0, 1.0]) if axis is None or abs(axis[2]) < 0.9 else up
        out.append(BoneSpec(names[j], tuple(map(float, head)), tuple(map(float, tail)),
                            names[p] if p >= 0 else None, connect, tuple(map(float, towards))))
    return out

__all__ = [
    "DEFAULT_WORLD_TO_CAMERA",
    "BoneSpec",
    "bone_layout",
]
