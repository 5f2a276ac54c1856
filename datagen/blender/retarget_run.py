"""Retarget a clip onto a body inside Blender and read the posed bones back (for ``python -m datagen.retarget``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from datagen import mocap
from datagen.bodies.bone_map import BONE_MAP_PROP
from datagen.retarget.quality import quality
from datagen.retarget.transfer import Retargeted

BODIES = ("mannequin", "makehuman", "quaternius")


def build_body(kind: str) -> Any:
    """Build a body armature in the current Blender scene (mannequin, makehuman, quaternius)."""
    if kind == "mannequin":
        from datagen.blender.mannequin import build_mannequin

        arm = build_mannequin()
        arm[BONE_MAP_PROP] = "mannequin"
        return arm
    from datagen.blender import bodies  # the asset-file bodies

    return bodies.build_body(kind)


def run_retarget(clip: Path, body: str) -> tuple[Retargeted, dict[str, Any]]:
    """Retarget ``clip`` onto a fresh ``body`` in Blender; return the result and its quality report."""
    import bpy

    from datagen.blender.retarget import posed_bone_ends, retarget_onto

    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm = build_body(body)
    motion = mocap.load(clip)
    motion = motion.slice(motion.leading_reference_frames())  # not motion: a T-pose frame and its blend
    result = retarget_onto(arm, motion, frame_start=1)
    frames = np.arange(1, result.num_frames + 1)
    heads, tails = posed_bone_ends(arm, frames, result.rig.bone_names)
    report = quality(result, heads, tails)
    report.update({"clip": str(clip), "body": body,
                   "blender_vs_ours_max_m": float(np.abs(heads - result.world_heads).max())})
    return result, report
