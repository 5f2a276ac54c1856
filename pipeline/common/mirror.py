"""Left/right mirror maps of joint sets (horizontal-flip augmentation of both estimators)."""

from __future__ import annotations

from collections.abc import Sequence

#: Side prefixes of the shipped joint sets: ``l_``/``r_`` (canonical, HumanEva-15), ``Left``/``Right``
#: (xR-EgoPose). No shipped joint name carries both.
SIDE_PREFIXES = (("l_", "r_"), ("Left", "Right"))


def mirror_name(name: str) -> str:
    """The joint name of the other side (``l_knee`` <-> ``r_knee``, ``LeftLeg`` <-> ``RightLeg``), else ``name``."""
    for left, right in SIDE_PREFIXES:
        if name.startswith(left):
            return right + name[len(left):]
        if name.startswith(right):
            return left + name[len(right):]
    return name


def mirror_permutation(joint_names: Sequence[str]) -> list[int]:
    """Index of each joint's mirror joint (others, and joints whose mirror is not in the set, map to themselves)."""
    idx = {n: i for i, n in enumerate(joint_names)}
    return [idx.get(mirror_name(n), idx[n]) for n in joint_names]


__all__ = ["SIDE_PREFIXES", "mirror_name", "mirror_permutation"]
