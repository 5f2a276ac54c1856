"""Retarget checks that run inside any Blender (bpy wheels under pytest, the 3.4 binary via a script)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from datagen import mocap
from datagen.core.paths import data_dir

#: Short pieces of every shared clip: (file relative to the data dir, first frame, frame count).
SHORT_CLIPS = [
    ("mocap/cmu_bvh_mb/02_01.bvh", 1, 150),
    ("mocap/cmu_bvh_mb/01_01.bvh", 600, 150),
    ("mocap/cmu_bvh_mb/49_02.bvh", 300, 150),
    ("mocap/cmu_bvh_daz/salsa_10.bvh", 200, 150),
    ("mocap/cmu_asfamc/49_08_cartwheel.amc", 100, 200),
    ("mocap/cmu_asfamc/09_06-run.amc", 0, 141),
    ("mocap/cmu_asfamc/131_04-dance.amc", 300, 150),
]


def short_motion(rel: str, start: int, count: int) -> mocap.Motion:
    return mocap.load(data_dir() / rel).slice(start, start + count)


def retarget_and_measure(body: str, rel: str, start: int, count: int, **build_kwargs: Any) -> dict[str, Any]:
    """Build ``body`` in an empty scene (``build_kwargs`` go to ``build_body``, e.g. a MakeHuman
    ``shape=``), retarget a clip piece, read Blender's pose back, measure."""
    import bpy

    from datagen.blender.bodies import build_body
    from datagen.blender.retarget import posed_bone_ends, read_rig, retarget_onto
    from datagen.retarget.quality import quality

    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm = build_body(body, **build_kwargs)
    rest = read_rig(arm)
    result = retarget_onto(arm, short_motion(rel, start, count))
    frames = np.arange(1, result.num_frames + 1)
    heads, tails = posed_bone_ends(arm, frames, result.rig.bone_names)
    report = quality(result, heads, tails)
    fcurves = arm.animation_data.action
    report.update({
        "clip": Path(rel).name,
        "body": body,
        "blender_vs_ours_max_m": float(np.abs(heads - result.world_heads).max()),
        "constraints": sum(len(pb.constraints) for pb in arm.pose.bones),
        "has_action": fcurves is not None,
        "rest_unchanged_max_m": float(np.abs(read_rig(arm).heads - rest.heads).max()),
        "scene_frames": [bpy.context.scene.frame_start, bpy.context.scene.frame_end],
    })
    return report


def assert_report(report: dict[str, Any]) -> None:
    from datagen.retarget.quality import check_quality

    name = f"{report['clip']} -> {report['body']}"
    assert not check_quality(report), f"{name}: {check_quality(report)}"
    assert report["blender_vs_ours_max_m"] < 1e-4, name  # Blender's evaluation agrees with our FK
    assert report["constraints"] == 0 and report["has_action"], name
    assert report["rest_unchanged_max_m"] < 1e-9, name
    assert report["scene_frames"] == [1, report["frames"]], name
