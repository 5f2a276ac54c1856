"""Body parts for segmentation masks and visibility (bpy-free).

Part ids are 1-based indices into :data:`PART_NAMES` (0 = background), the same for every
body: the mannequin builds them into its mesh, the asset bodies get them from each
vertex's dominant bone through the bone map (see :func:`bone_parts`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from datagen.bodies.body_model import PART_IDS, PART_NAMES

__all__ = ["JOINT_PARTS", "PART_IDS", "PART_NAMES", "bone_parts", "joint_part_ids"]

#: The part of the body a bone belongs to, by the canonical joint at its head.
_SEGMENT_PART = {
    "pelvis": "torso", "spine_lower": "torso", "spine_mid": "torso", "spine_upper": "neck", "neck": "neck",
    "head": "head", "head_top": "head",
    **{f"{s}_clavicle": "torso" for s in "lr"},
    **{f"{s}_{j}": f"{side}_{p}" for s, side in (("l", "left"), ("r", "right"))
       for j, p in (("shoulder", "upper_arm"), ("elbow", "forearm"), ("wrist", "hand"), ("hand_tip", "hand"),
                    ("hip", "thigh"), ("knee", "shin"), ("ankle", "foot"), ("toe", "foot"), ("toe_tip", "foot"))},
}

#: Parts that touch each canonical joint: a joint whose pixel shows one of them is visible.
JOINT_PARTS: dict[str, tuple[str, ...]] = {
    "pelvis": ("torso", "left_thigh", "right_thigh"), "spine_lower": ("torso",), "spine_mid": ("torso",),
    "spine_upper": ("torso", "neck"), "neck": ("neck", "head"), "head": ("head", "neck"), "head_top": ("head",),
    **{f"{s}_{j}": parts for s, side in (("l", "left"), ("r", "right")) for j, parts in (
        ("clavicle", ("torso",)), ("shoulder", ("torso", f"{side}_upper_arm")),
        ("elbow", (f"{side}_upper_arm", f"{side}_forearm")), ("wrist", (f"{side}_forearm", f"{side}_hand")),
        ("hand_tip", (f"{side}_hand",)), ("hip", ("torso", f"{side}_thigh")),
        ("knee", (f"{side}_thigh", f"{side}_shin")), ("ankle", (f"{side}_shin", f"{side}_foot")),
        ("toe", (f"{side}_foot",)), ("toe_tip", (f"{side}_foot",)))},
}


def joint_part_ids(joint_names: Sequence[str]) -> list[list[int]]:
    """For each canonical joint, the part ids that count as 'the joint itself' for visibility."""
    return [[PART_IDS[p] for p in JOINT_PARTS.get(n, ())] for n in joint_names]


def bone_parts(bone_names: Sequence[str], parents: Sequence[int], segments: Mapping[str, tuple[str, str]]) -> list[int]:
    """Part id of every rig bone: a mapped bone's from its segment's head joint, others from their parent.

    ``segments`` is a bone map's bone -> (head joint, tail joint); unmapped parentless bones are torso.
    """
    out: list[int] = []
    for b, name in enumerate(bone_names):
        if name in segments:
            out.append(PART_IDS[_SEGMENT_PART[segments[name][0]]])
        elif parents[b] >= 0:
            out.append(out[parents[b]])
        else:
            out.append(PART_IDS["torso"])
    return out
