"""Canonical joints a rig lacks, derived from its other joints and its mesh (bpy-free).

A body's bone map may leave canonical joints unrealised (``"unrealised"``: Quaternius has no upper
neck and no toe bone; Mixamo, VRM and MakeHuman game_engine rigs have one neck bone). Dataset labels
need all 27 joints, so these rules derive them instead of refusing the body. Each derived joint is an
affine combination of bone ends (weights summing to 1, terms of the bone map's ``joints`` grammar), so it
follows the pose like any other joint and stays put when the body is scaled. All positions are the rest
pose in armature space = world (metres, Z up, body facing -Y; docs/bodies.md "Frames and units").

Rules (``J`` = the joint derived; ``P(x)`` = the position of canonical joint ``x`` on the rig):

* ``neck`` (upper neck): on the line from ``spine_upper`` (neck base) to ``head``, at
  :data:`NECK_FRACTION` of the way (MakeHuman's cmu_mb rig: 0.513).
* ``l_toe`` / ``r_toe`` (ball of the foot) when the ankle and the toe tip are realised: the foot's
  vertices are those whose largest weight is on the foot bone (the bone whose head is the ankle) or on
  a bone below it; along the horizontal foot direction ``d`` (ankle -> toe tip, z dropped) they span
  from the heel ``s_heel`` to the tip ``s_tip``; the ball is at ``s_ball = s_heel + BALL_FRACTION
  (s_tip - s_heel)`` and ``J`` is the point of the ankle -> toe-tip line whose ``d`` coordinate is
  ``s_ball`` (MakeHuman's toe joint: 0.775 of its foot's heel-to-tip length).
* ``l_toe_tip`` / ``r_toe_tip`` when the ankle and the toe are realised: the same foot vertices; ``J``
  is the point of the ankle -> toe line (extended) whose ``d`` coordinate is ``s_tip``, the foremost vertex.

Anything else unrealised is not derived; :func:`derive_joints` lists it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from datagen import mocap
from datagen.bodies.bone_map import BoneMap, JointTerm

#: Upper neck: fraction of the way from the neck base (``spine_upper``) to the ``head`` joint.
NECK_FRACTION = 0.513
#: Ball of the foot: fraction of the foot's heel-to-tip length (along the foot direction) from the heel.
BALL_FRACTION = 0.775
#: Joints these rules can derive.
DERIVABLE = ("neck", "l_toe", "r_toe", "l_toe_tip", "r_toe_tip")


def _mix(a: Sequence[JointTerm], b: Sequence[JointTerm], t: float) -> tuple[JointTerm, ...]:
    """The terms of ``(1 - t) A + t B``."""
    return tuple((w * (1.0 - t), end, bone) for w, end, bone in a) + tuple((w * t, end, bone) for w, end, bone in b)


def _position(terms: Sequence[JointTerm], heads: Mapping[str, np.ndarray],
              tails: Mapping[str, np.ndarray]) -> np.ndarray:
    """The rest position (metres) of a joint given by weighted bone ends."""
    return sum((w * np.asarray(heads[b] if end == "head" else tails[b], dtype=np.float64) for w, end, b in terms),
               np.zeros(3))


def _foot_vertices(bone_map: BoneMap, side: str, parents: Mapping[str, str | None], vertices: np.ndarray,
                   dominant: Sequence[str | None]) -> np.ndarray:
    """Vertices whose dominant bone is the foot bone of ``side`` (``"l"``/``"r"``) or a bone below it."""
    foot = bone_map.bone_with_head(f"{side}_ankle")
    if foot is None:
        return np.zeros((0, 3))

    def below_foot(b: str | None) -> bool:
        while b is not None:
            if b == foot:
                return True
            b = parents.get(b)
        return False

    cache: dict[str | None, bool] = {}
    keep = np.array([cache.setdefault(b, below_foot(b)) for b in dominant], dtype=bool)
    return vertices[keep] if len(vertices) else np.zeros((0, 3))


def derive_joints(bone_map: BoneMap, heads: Mapping[str, np.ndarray], tails: Mapping[str, np.ndarray],
                  parents: Mapping[str, str | None], vertices: np.ndarray,
                  dominant: Sequence[str | None]) -> tuple[dict[str, tuple[JointTerm, ...]], list[str]]:
    """Derive the canonical joints ``bone_map`` does not realise (module docstring rules).

    Args:
        bone_map: the body's map (fitted to the rig).
        heads, tails: rest bone ends, armature space (metres).
        parents: bone -> parent bone (``None`` for a root).
        vertices: (N, 3) rest vertices of the body meshes, same frame.
        dominant: per vertex, the bone with its largest weight (``None`` if unweighted).

    Returns:
        (derived joint -> terms, canonical order; the unrealised joints no rule derives).
    """
    terms = dict(bone_map.terms)
    derived: dict[str, tuple[JointTerm, ...]] = {}
    for joint in mocap.canonical_joints():
        if joint in terms:
            continue
        side = joint[0]
        if joint == "neck" and {"spine_upper", "head"} <= set(terms):
            derived[joint] = _mix(terms["spine_upper"], terms["head"], NECK_FRACTION)
        elif joint in ("l_toe", "r_toe", "l_toe_tip", "r_toe_tip") and f"{side}_ankle" in terms:
            other = f"{side}_toe_tip" if joint.endswith("_toe") else f"{side}_toe"
            if other not in terms:
                continue
            ankle = _position(terms[f"{side}_ankle"], heads, tails)
            far = _position(terms[other], heads, tails)
            d = far - ankle
            d[2] = 0.0
            feet = _foot_vertices(bone_map, side, parents, vertices, dominant)
            if np.linalg.norm(d) < 1e-6 or len(feet) == 0:
                continue
            d /= np.linalg.norm(d)
            s = (feet - ankle) @ d
            s_far = float((far - ankle) @ d)
            target = s.min() + BALL_FRACTION * (s.max() - s.min()) if joint.endswith("_toe") else s.max()
            derived[joint] = _mix(terms[f"{side}_ankle"], terms[other], float(target) / s_far)
        terms.update({joint: derived[joint]} if joint in derived else {})
    missing = [j for j in mocap.canonical_joints() if j not in terms]
    return derived, missing
