"""Motion blur from the neighbouring mocap frames (Cycles), with labels at the shutter centre.

:func:`render_with_motion_blur` keyframes the retargeted pose of the mocap frames the shutter
spans around the sample's frame (linear interpolation between them), renders the beauty image
with Cycles motion blur centred on that frame (``motion_blur_position = CENTER``), and takes the
label passes (depth, object and material index: mask and parts) from a second, 1-sample render
without motion blur: the labels are those of the unblurred pose at the shutter centre (the frame
the joints were computed for), so depth, mask and joints agree exactly, while the image shows
the body smeared over the open shutter. See docs/rendering.md, "Sensor effects".

Frames: mocap frames are the retarget's (``Retargeted``, the clip's fps); the shutter is given in
seconds and becomes ``shutter_s * fps`` frames (Cycles measures it in scene frames, one scene
frame per mocap frame here).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import bpy
import numpy as np

from datagen.blender import compat
from datagen.blender.render import render_camera
from datagen.retarget.transfer import Retargeted, matrices_to_quaternions

#: Largest Cycles ``motion_steps`` used (2**steps + 1 deformation samples over the shutter).
MAX_MOTION_STEPS = 4


def shutter_frames(shutter_s: float, fps: float) -> float:
    """The shutter time ``shutter_s`` (seconds) in frames of a clip at ``fps``."""
    return float(shutter_s) * float(fps)


@contextmanager
def keyframed_shutter(arm: bpy.types.Object, meshes: list[bpy.types.Object], result: Retargeted,
                      frame: int, frames: float) -> Iterator[dict[str, Any]]:
    """Animate ``arm`` over the mocap frames within ``frames / 2`` of ``frame`` (indices of ``result``),
    scene frame ``scene.frame_current`` = ``frame``; afterwards the static pose of ``frame`` again.

    Yields ``{"keyed_frames": [first, last] retarget indices, "motion_steps": Cycles steps}``.
    Quaternions are sign-aligned with the centre frame's so that interpolation takes the short way.
    """
    scene = bpy.context.scene
    centre = int(scene.frame_current)
    half = max(1, math.ceil(frames / 2))
    lo, hi = max(0, frame - half), min(result.num_frames - 1, frame + half)
    q_centre = matrices_to_quaternions(result.local_rotations[frame])
    action = compat.ensure_action(arm, f"PoseSynthShutter_{arm.name}")
    root = result.bone_map.root
    for i in range(lo, hi + 1):
        q = matrices_to_quaternions(result.local_rotations[i])
        q = q * np.where(np.sum(q * q_centre, axis=-1, keepdims=True) < 0, -1.0, 1.0)
        f = centre + (i - frame)
        for b, name in enumerate(result.rig.bone_names):
            pb = arm.pose.bones[name]
            pb.rotation_mode = "QUATERNION"
            pb.rotation_quaternion = tuple(q[b])
            pb.keyframe_insert("rotation_quaternion", frame=f)
            if name == root:
                pb.location = tuple(result.root_location[i])
                pb.keyframe_insert("location", frame=f)
    for fc in compat.action_fcurves(action, arm):
        for kp in fc.keyframe_points:
            kp.interpolation = "LINEAR"
    span = hi - lo
    steps = min(MAX_MOTION_STEPS, max(1, math.ceil(math.log2(max(span, 2)))))
    prev_steps = [m.cycles.motion_steps for m in meshes]
    for m in meshes:
        m.cycles.motion_steps = steps
    scene.frame_set(centre)
    try:
        yield {"keyed_frames": [lo, hi], "motion_steps": steps}
    finally:
        for m, s in zip(meshes, prev_steps, strict=True):
            m.cycles.motion_steps = s
        arm.animation_data_clear()
        bpy.data.actions.remove(action)
        scene.frame_set(centre)


@contextmanager
def _label_samples(scene: bpy.types.Scene) -> Iterator[None]:
    """One sample, no denoising, no motion blur (the label passes come from the first sample)."""
    cyc = scene.cycles
    prev = (cyc.samples, cyc.use_denoising, scene.render.use_motion_blur)
    cyc.samples, cyc.use_denoising = 1, False
    scene.render.use_motion_blur = False
    try:
        yield
    finally:
        cyc.samples, cyc.use_denoising, scene.render.use_motion_blur = prev


def render_with_motion_blur(scene: bpy.types.Scene, world_to_camera: np.ndarray, model: Any, *,
                            armature: bpy.types.Object, meshes: list[bpy.types.Object], result: Retargeted,
                            frame: int, shutter_s: float, **kwargs: Any) -> dict[str, Any]:
    """:func:`datagen.blender.render.render_camera` with motion blur of a ``shutter_s`` second shutter
    centred on retarget frame ``frame``: rgb (and ``rgb_linear``, alpha) from the blurred render, every
    label pass from an unblurred 1-sample render of the same frame (module docstring).

    ``kwargs`` go to ``render_camera`` (``passes``, ``persons``, ...). The result's ``timings`` add
    ``blur_render_s`` (the blurred Cycles call) and ``label_pass_render_s`` (the unblurred one, incl.
    its BVH build); ``info["motion_blur"]`` records the shutter.
    """
    frames = shutter_frames(shutter_s, result.fps)
    passes = kwargs.pop("passes", ("rgb", "depth", "mask", "parts"))
    t0 = time.perf_counter()
    with keyframed_shutter(armature, meshes, result, frame, frames) as keyed:
        compat.set_motion_blur(scene, True, frames, "CENTER")
        try:
            blurred = render_camera(scene, world_to_camera, model, passes=("rgb",), **kwargs)
        finally:
            compat.set_motion_blur(scene, False)
    t1 = time.perf_counter()
    with _label_samples(scene):
        out = render_camera(scene, world_to_camera, model, passes=passes, **kwargs)
    t2 = time.perf_counter()
    for key in ("rgb", "rgb_linear", "alpha"):
        if key in blurred:
            out[key] = blurred[key]
    timings = dict(blurred["timings"])
    timings["label_render_s"] = float(timings.get("label_render_s", 0.0)) + float(out["timings"]["render_s"]) \
        + float(out["timings"].get("label_render_s", 0.0))
    timings.update(blur_render_s=t1 - t0, label_pass_render_s=t2 - t1, total_s=t2 - t0)
    out["timings"] = timings
    out["info"]["motion_blur"] = {"shutter_s": float(shutter_s), "shutter_frames": frames, "position": "CENTER",
                                  "fps": float(result.fps), **keyed}
    return out


__all__ = ["keyframed_shutter", "render_with_motion_blur", "shutter_frames"]
