"""Render and write dataset samples inside Blender (a bpy wheel or ``blender -b``).

:func:`render_sample` turns one plan into files on a :class:`SampleStage` (one Blender
scene per worker, changed per sample); :func:`run_indices` does a list of indices with
resume (samples whose label exists are skipped), reporting progress through a callback.
Timings separate the scene changes, the pure Cycles render call and everything else.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from datagen.blender.motion_blur import render_with_motion_blur, shutter_frames
from datagen.blender.render import render_camera
from datagen.blender.render_setup import RenderDevice, resolve_device, setup_cycles
from datagen.blender.scene import SampleScene, SampleStage, camera_pose
from datagen.core import cameras
from datagen.core.paths import data_dir
from datagen.dataset import parts
from datagen.dataset import reader as dataset_io
from datagen.dataset.labels import make_label
from datagen.dataset.layout import sample_files
from datagen.dataset.sampling import load_motion, plan_sample, resolve_clips, sample_clip, sample_id
from datagen.dataset.sequences import label_fields
from datagen.dataset.writer import write_sample
from datagen.render.backplate import composite_over, fit_photo, read_photo
from datagen.render.sensor import SensorParams, apply_sensor


def _relative_to_data(path: str) -> str:
    try:
        return str(Path(path).resolve().relative_to(data_dir()))
    except ValueError:
        return str(path)


#: Render settings every dataset sample uses besides the config's (measured in docs/rendering.md).
DATASET_RENDER_SETTINGS = {"denoise_prefilter": "FAST", "denoise_quality": "FAST", "light_tree": False}


def render_arrays(cfg: dict[str, Any], plan: dict[str, Any], stage: SampleStage,
                  device: RenderDevice | None = None, sample: SampleScene | None = None,
                  world_to_camera: np.ndarray | None = None) -> tuple[Callable[[Path], float], dict[str, float]]:
    """Build and render one sample on ``stage`` (the Blender part); returns a function that computes
    its label and writes its files into a dataset folder (no bpy: it may run in another thread,
    returning its seconds), and the timings so far. A sequence frame passes its ``sample`` (built and
    posed already) and its ``world_to_camera`` (OpenCV, :mod:`datagen.blender.sequence_render`)."""
    t0 = time.perf_counter()
    sample = sample or stage.build(plan)
    scene = sample.scene
    r = cfg["render"]
    backplate = (plan.get("world") or {}).get("backplate")
    setup_cycles(scene, samples=int(r["samples"]), denoise=bool(r["denoise"]), seed=int(plan["seed"] % (1 << 31)),
                 device=device, film_transparent=backplate is not None, **DATASET_RENDER_SETTINGS)
    model = cameras.from_dict(plan["camera"])
    world_to_camera = camera_pose(plan, sample) if world_to_camera is None else world_to_camera
    if plan.get("sequence", {}).get("frame_in_sequence", 0) == 0:  # a sequence keeps its first frame's occluders
        stage.set_occluders(plan.get("occluders", []), world_to_camera,
                            sample.joints_world[sample.joint_names.index("pelvis")])
    occluders = stage.occluder_info
    t_build = time.perf_counter()
    camera = stage.camera("pinhole" if isinstance(model, cameras.Pinhole) else "fisheye")
    sensor = plan.get("sensor") or {"params": {}, "shutter_s": 0.0}
    params, shutter_s = SensorParams.from_dict(sensor["params"]), float(sensor["shutter_s"])
    kwargs = {"camera": camera, "persons": sample.meshes, "ray_distance": bool(r["depth_ray_distance"]),
              "passes": ("rgb", "depth", "mask", "parts"), "supersample": float(r["supersample"]),
              "keep_linear": not params.is_neutral or backplate is not None}
    if shutter_s > 0:  # the beauty image blurred over the shutter, the label passes at its centre
        out = render_with_motion_blur(scene, world_to_camera, model, armature=sample.armature, meshes=sample.meshes,
                                      result=sample.result, frame=sample.result_frame, shutter_s=shutter_s, **kwargs)
    else:
        out = render_camera(scene, world_to_camera, model, **kwargs)
    scene_label = {"world": dict(sample.world), "floor": bool(plan["background"]["floor"]),
                   "occluders": {"count": len(occluders), "items": occluders}}
    if backplate is not None:  # the render over the photo, in linear light (datagen.render.backplate)
        photo = fit_photo(read_photo(backplate["image"]), model.width, model.height, backplate["crop"])
        out["rgb"], out["rgb_linear"] = composite_over(out["rgb_linear"], out["alpha"], photo, out.get("valid"))
        scene_label["world"]["backplate"] = {"image": str(backplate["image"]), "crop": list(backplate["crop"])}
    t_render = time.perf_counter()
    names, joints, result = list(sample.joint_names), sample.joints_world.copy(), sample.result
    kp_names, kp_world, kp_source = list(sample.keypoint_names), sample.keypoints_world.copy(), sample.keypoint_source
    appearance = dict(sample.appearance)
    body = {"kind": plan["body"]["kind"], "height_m": plan["body"]["height_m"], "seed": plan["body"]["seed"],
            "shape": plan["body"].get("shape"), "clothes": list(plan["body"].get("clothes", [])),
            "appearance_seed": plan["appearance_seed"], "leg_ratio": result.scale_ratio, **appearance,
            "derived_joints": list(sample.derived_joints)}
    environment = {}  # an environment (scene.blend): its name, the user's file (None: built in), where the body stands
    if sample.placement is not None:
        environment = {**sample.placement, "file": plan["scene"]["file"]}
    if "file" in plan["body"]:  # the user's character file (body.files) and the bone map used
        body.update(file=plan["body"]["file"], bone_map=sample.bone_map.name)

    def write(out_dir: Path) -> float:
        t_write = time.perf_counter()
        depth = np.where(np.isfinite(out["depth"]) & (out["depth"] > 0), out["depth"], 0.0).astype(np.float32)
        person = out["mask"]
        part_ids = out["part_index"].astype(np.uint8)
        mask = np.where(person, part_ids, 0).astype(np.uint8)
        label = make_label(
            sample_id=plan["id"], seed=plan["seed"], files=sample_files(plan["id"]), camera=model,
            world_to_camera=world_to_camera, rig=plan["rig"], joint_names=names, joints_world=joints,
            depth=np.where(depth > 0, depth, np.inf), person=person, parts=part_ids,
            joint_parts=parts.joint_part_ids(names),
            body=body,
            motion={"source": _relative_to_data(plan["clip"]), "frame": int(plan["frame"]),
                    "fps": float(result.fps), "shutter": shutter_frames(shutter_s, result.fps), "shutter_s": shutter_s},
            extra={"lights": len(plan["lights"]), "render": {"samples": int(r["samples"]), "engine": "CYCLES"},
                   "sensor": params.to_dict(), "scene": {**scene_label, **environment},
                   **({"sequence": label_fields(plan)} if "sequence" in plan else {})},
            keypoint_names=kp_names, keypoints_world=kp_world, keypoint_source=kp_source,
        )
        ray = None
        if r["depth_ray_distance"]:
            ray = np.where(np.isfinite(out["ray_distance"]), out["ray_distance"], 0.0).astype(np.float32)
        rgb = out["rgb"] if params.is_neutral else apply_sensor(out["rgb_linear"], params, model, out["valid"])
        write_sample(out_dir, plan["id"], rgb, depth, mask, label, ray_distance=ray)
        return time.perf_counter() - t_write

    return write, {"build_s": t_build - t0, "render_call_s": t_render - t_build,
                   "cycles_s": float(out["timings"]["render_s"]) + float(out["timings"].get("label_render_s", 0.0))}


def render_sample(cfg: dict[str, Any], plan: dict[str, Any], out_dir: Path,
                  stage: SampleStage | None = None, device: RenderDevice | None = None) -> dict[str, float]:
    """Build, render and write one sample (on ``stage``, else a fresh one; on ``device``, else the CPU);
    return its timings (seconds)."""
    t0 = time.perf_counter()
    write, timings = render_arrays(cfg, plan, stage or SampleStage(), device)
    timings["write_s"] = write(Path(out_dir))
    timings["total_s"] = time.perf_counter() - t0
    return timings


def run_indices(cfg: dict[str, Any], out_dir: Path, seed: int, indices: Sequence[int],
                progress: Callable[[int, dict[str, float]], None] | None = None,
                device: RenderDevice | None = None) -> list[dict[str, float]]:
    """Render every index whose label does not exist yet (on ``device``: from the config when None);
    returns the timings of those rendered.

    Samples are rendered grouped by clip (each motion file is parsed about once per worker).
    A second thread uses the core that the single-threaded scene building leaves idle: it
    writes a sample's label and files while the next sample is built, and parses the motion
    file of the sample after next. ``progress`` is called once a sample's label is on disk;
    a failed write stops the run at the next sample (the samples written stay). Sequences
    (``sequence.length > 1``) go through :func:`datagen.blender.sequence_render.run_sequences`.
    """
    if device is None:
        device = resolve_device(cfg["render"]["device"], cfg["render"]["gpu_backend"])
    out_dir = Path(out_dir)
    clips = resolve_clips(cfg)
    done = set(dataset_io.existing_ids(out_dir, valid_only=True))
    clip_of = {i: str(sample_clip(cfg, clips, seed, i)) for i in indices if sample_id(i) not in done}
    order = sorted(clip_of, key=lambda i: (clip_of[i], i))
    timings: list[dict[str, float]] = []
    stage = None
    pending: tuple[int, dict[str, float], Future[float]] | None = None
    loads: dict[int, Future[Any]] = {}

    def finish() -> None:
        index, t, future = pending
        t["write_s"] = future.result()
        t["total_s"] = t["build_s"] + t["render_call_s"] + t["write_s"]
        timings.append(t)
        if progress is not None:
            progress(index, t)

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="posesynth-writer") as helper:
        def prefetch(k: int) -> None:
            if k < len(order):
                loads[k] = helper.submit(load_motion, clip_of[order[k]])

        prefetch(1)
        for k, index in enumerate(order):
            if k in loads:
                loads.pop(k).result()
            plan = plan_sample(cfg, clips, seed, index)
            stage = stage or SampleStage()
            write, t = render_arrays(cfg, plan, stage, device)
            if pending is not None:
                finish()
            pending = (index, t, helper.submit(write, out_dir))
            prefetch(k + 2)
        if pending is not None:
            finish()
    return timings
