"""Retarget a clip onto a body inside Blender and read the posed bones back (for ``python -m datagen.retarget``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from datagen import mocap
from datagen.retarget.quality import quality
from datagen.retarget.transfer import Retargeted

BODIES = ("mannequin", "makehuman", "quaternius")


def run_retarget(clip: Path, body: str) -> tuple[Retargeted, dict[str, Any]]:
    """Retarget ``clip`` onto a fresh ``body`` in Blender; return the result and its quality report."""
    import bpy

    from datagen.blender.bodies import build_body
    from datagen.blender.retarget import posed_bone_ends, retarget_onto

    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm = build_body(body)  # the registered kinds (datagen.blender.bodies), bone map marked
    motion = mocap.load(clip)
    motion = motion.slice(motion.leading_reference_frames())  # not motion: a T-pose frame and its blend
    result = retarget_onto(arm, motion, frame_start=1)
    frames = np.arange(1, result.num_frames + 1)
    heads, tails = posed_bone_ends(arm, frames, result.rig.bone_names)
    report = quality(result, heads, tails)
    report.update({"clip": str(clip), "body": body,
                   "blender_vs_ours_max_m": float(np.abs(heads - result.world_heads).max())})
    return result, report
