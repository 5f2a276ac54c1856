"""The demo's ``demo.blend`` (step 4 of :mod:`datagen.demo`): the Blender side of the demo.

    path = build_demo_blend(out, records, clip, warn, names)   # -> out/demo.blend

Kept here, not in :mod:`datagen.demo`, because it imports ``bpy``; the demo calls it through
:func:`demo.estimates.build_blend`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import bpy

from datagen.blender.addon_actions import retarget_mocap
from datagen.blender.estimate_import import import_estimate
from datagen.blender.estimate_retarget import retarget_estimate
from datagen.blender.sequence_import import import_sequence
from datagen.core.files import atomic_write

#: The demo.blend scene holding the estimates on the rendered video.
VIDEO_SCENE = "PoseSynth video"


def build_demo_blend(out: Path, records: Sequence[Any], clip: Path, warn: Callable[[str], None],
                     estimator_names: Mapping[str, str], body: str = "mannequin",
                     onto_body: str | None = "mannequin", sequences: Sequence[Path] = ()) -> Path:
    """One Blender scene: ``clip`` retargeted onto a ``body``, every estimate imported under its camera
    (image as background) and, with ``onto_body``, a body of that kind posed like it; saved atomically
    as ``out/demo.blend``.

    ``records`` are :class:`demo.estimates.EstimateRecord` (their ``armature`` and ``body`` are set to
    the names of the created objects); ``warn`` reports an estimate that could not be retargeted;
    ``estimator_names`` names the objects (estimator key -> display name). Each sequence file of
    ``sequences`` (an estimator's result on a video) is imported as an animated armature under its camera
    with the video as background, in a second scene, ``VIDEO_SCENE`` (it sets that scene's camera, fps
    and frame range).
    """
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    arm = retarget_mocap(scene, clip, body)
    print(f"blend    {clip.name} retargeted onto {arm.name} ({scene.frame_end - scene.frame_start + 1} frames)")
    for rec in records:
        stem = rec.sample_id or rec.image.stem
        name = f"{estimator_names[rec.estimator]} {stem}"
        est_arm = import_estimate(rec.estimate, scene, name=name, world_to_camera=rec.world_to_camera,
                                  configure_render=False)
        rec.armature = est_arm.name
        if onto_body:
            try:
                rec.body = retarget_estimate(est_arm, onto_body, scene, name=f"{name} body").name
            except (ValueError, KeyError) as exc:  # EstimateRetargetError / RetargetError: a degenerate estimate
                warn(f"{name}: not retargeted onto a {onto_body}: {exc}")
    scene.frame_set(scene.frame_start)
    if sequences:
        video_scene = bpy.data.scenes.new(VIDEO_SCENE)
        for path in sequences:
            seq_arm = import_sequence(path, video_scene, name=f"video {Path(path).stem}")
            print(f"blend    {Path(path).name} -> animated armature {seq_arm.name} in scene {VIDEO_SCENE!r}")

    def save(tmp: Path) -> None:
        tmp.unlink(missing_ok=True)  # a fresh file: Blender keeps no .blend1 backup of it
        bpy.ops.wm.save_as_mainfile(filepath=str(tmp), copy=True)

    return atomic_write(out / "demo.blend", save)
