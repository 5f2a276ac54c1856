"""Render dataset sequences inside Blender: one scene build per sequence, posed per frame.

:func:`run_sequences` is :func:`datagen.blender.worker.run_indices` for ``sequence.length > 1``
(:mod:`datagen.dataset.sequences` plans the frames): a sequence's body, appearance, lights and world
are built once on the worker's :class:`~datagen.blender.scene.SampleStage`, the retarget covers the
sequence's whole range of mocap frames, and each frame only poses the armature
(:func:`pose_sample`), places the camera (:func:`sequence_camera`) and renders. Frames whose label
exists are skipped (resume per frame); once every frame of a sequence has its label, its preview
``OUT/sequences/SEQID.mp4`` is written (the clip's fps / step frames per second).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from datagen.blender import clothes as blender_clothes
from datagen.blender.landmarks import face_keypoints
from datagen.blender.render_setup import RenderDevice
from datagen.blender.scene import SampleScene, SampleStage, body_anchor, camera_pose, pose_frame, posed_joints
from datagen.blender.worker import render_arrays
from datagen.dataset import reader as dataset_io
from datagen.dataset.layout import sample_files
from datagen.dataset.sampling import resolve_clips, sample_clip, sample_id
from datagen.dataset.sequences import (
    external_sequence_camera,
    plan_frame,
    plan_sequence,
    sequence_indices,
    sequence_length,
    sequence_of,
    video_path,
)
from datagen.render.video import write_video


def pose_sample(sample: SampleScene, frame: int) -> SampleScene:
    """``sample``'s body posed at mocap frame ``frame`` (within its retarget): the joints and face
    keypoints of that pose (world metres); the scene is changed in place, the rest is shared."""
    start = sample.frame - sample.result_frame  # mocap frame of the retarget's first frame
    result_frame = int(frame) - start
    if not 0 <= result_frame < sample.result.num_frames:
        last = start + sample.result.num_frames - 1
        raise ValueError(f"frame {frame} is outside the retargeted frames {start}..{last}")
    pose_frame(sample.armature, sample.result, result_frame)
    names, joints = posed_joints(sample.armature, sample.result)
    skin = blender_clothes.skin_meshes(sample.meshes)
    kp_names, kp_world, kp_source = face_keypoints(sample.armature, skin, sample.bone_map)
    return dataclasses.replace(sample, frame=int(frame), result_frame=result_frame, joint_names=names,
                               joints_world=joints, keypoint_names=kp_names, keypoints_world=kp_world,
                               keypoint_source=kp_source)


def sequence_camera(plan: dict[str, Any], sample: SampleScene, anchor: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """OpenCV world-to-camera of a sequence frame: egocentric rigs ride the posed head (the plan's pose
    holds the drifted mount); external ones aim at frame 0's ``anchor`` = (pelvis, facing) from
    :func:`~datagen.blender.scene.body_anchor`, fixed or moving smoothly."""
    if plan["rig"] == "egocentric":
        return camera_pose(plan, sample)
    return external_sequence_camera(plan["pose"], anchor[0], anchor[1])


def write_sequence_video(out_dir: Path, seq_plan: dict[str, Any]) -> Path | None:
    """Write sequence ``seq_plan``'s preview video from its frames' images once every frame has its label;
    returns the video (None while frames are missing)."""
    s = seq_plan["sequence"]
    ids = [sample_id(i) for i in sequence_indices(s["index"], s["length"])]
    if not all((out_dir / sample_files(i)["label"]).is_file() for i in ids):
        return None
    path = video_path(out_dir, s["index"])
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    write_video([out_dir / sample_files(i)["image"] for i in ids], tmp, s["fps"] / s["step"])
    tmp.replace(path)
    return path


# long function: the per-sequence build, the per-frame loop and the writer thread's bookkeeping
def run_sequences(cfg: dict[str, Any], out_dir: Path, seed: int, indices: Sequence[int],
                  progress: Callable[[int, dict[str, float]], None] | None = None,
                  device: RenderDevice | None = None) -> list[dict[str, float]]:
    """Render the frames of ``indices`` whose label does not exist yet, sequence by sequence (grouped by
    clip); returns the timings of the frames rendered. The first frame rendered of a sequence carries
    its scene build in ``build_s`` (``scene_build_s`` too); the others only their pose and camera."""
    out_dir = Path(out_dir)
    L = sequence_length(cfg)
    clips = resolve_clips(cfg)
    done = set(dataset_io.existing_ids(out_dir, valid_only=True))
    wanted = set(indices)
    todo: dict[int, list[int]] = {}
    for i in indices:
        q, k = sequence_of(i, L)
        todo.setdefault(q, [])
        if sample_id(i) not in done:
            todo[q].append(k)
    clip_of = {q: str(sample_clip(cfg, clips, seed, q * L)) for q in todo}
    timings: list[dict[str, float]] = []
    pending: list[tuple[int, dict[str, float], Future[float]]] = []
    stage: SampleStage | None = None

    def finish(keep: int = 0) -> None:
        while len(pending) > keep:
            index, t, future = pending.pop(0)
            t["write_s"] = future.result()
            t["total_s"] = t["build_s"] + t["render_call_s"] + t["write_s"]
            timings.append(t)
            if progress is not None:
                progress(index, t)

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="posesynth-writer") as helper:
        for q in sorted(todo, key=lambda q: (clip_of[q], q)):
            seq_plan = plan_sequence(cfg, clips, seed, q)
            frames = sorted(todo[q])
            if not frames:  # every frame rendered: only the preview may be missing
                if not video_path(out_dir, q).is_file() and all(i in wanted for i in sequence_indices(q, L)):
                    helper.submit(write_sequence_video, out_dir, seq_plan).result()
                continue
            t0 = time.perf_counter()
            plans = {k: plan_frame(seq_plan, seed, k) for k in range(L)}
            stage = stage or SampleStage()
            built = stage.build(plans[0], frames=(plans[0]["frame"], plans[L - 1]["frame"]))
            anchor = body_anchor(built)  # frame 0's pelvis and facing: where the external camera aims
            scene_build_s = time.perf_counter() - t0
            for n, k in enumerate(frames):
                t1 = time.perf_counter()
                sample = pose_sample(built, plans[k]["frame"])
                w2c = sequence_camera(plans[k], sample, anchor)
                pose_s = time.perf_counter() - t1
                write, t = render_arrays(cfg, plans[k], stage, device, sample=sample, world_to_camera=w2c)
                t["pose_s"] = pose_s
                t["scene_build_s"] = scene_build_s if n == 0 else 0.0
                t["build_s"] += pose_s + t["scene_build_s"]
                finish(keep=0)
                pending.append((plans[k]["index"], t, helper.submit(write, out_dir)))
            finish(keep=0)
            helper.submit(write_sequence_video, out_dir, seq_plan).result()
    return timings
