"""Linear blend skinning in numpy: the oracle for points Blender evaluates on a skinned mesh (bpy-free: it
only reads the objects it is given)."""

from __future__ import annotations

from typing import Any

import numpy as np


def lbs_points(arm: Any, mesh_obj: Any, landmarks: dict[str, Any]) -> np.ndarray:
    """Landmarks by linear blend skinning in numpy (world metres; the armature object is the identity)."""
    groups = {g.index: g.name for g in mesh_obj.vertex_groups}
    out = []
    for lm in landmarks.values():
        p = np.zeros(3)
        for vid, w in zip(lm.vertices, lm.weights, strict=True):
            v = mesh_obj.data.vertices[vid]
            acc, total = np.zeros(4), 0.0
            for g in v.groups:
                pb = arm.pose.bones[groups[g.group]]
                M = np.array(pb.matrix) @ np.linalg.inv(np.array(pb.bone.matrix_local))
                acc += g.weight * (M @ np.array([*v.co, 1.0]))
                total += g.weight
            p += w * acc[:3] / total
        out.append(p)
    return np.array(out)
