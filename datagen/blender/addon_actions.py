"""What the add-on's operators call, besides estimate import (:mod:`datagen.blender.estimate_import`).

Retarget a clip onto a new body, set up a PoseSynth camera, render a preview, run a dataset
job in a separate Blender process with progress and cancel, and the default paths of
estimates. Frames and units as in DESIGN.md (world = Blender world, metres, Z up; cameras as
OpenCV world-to-camera; pixels with (0, 0) at the centre of the top-left pixel).
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix

from datagen.blender import compat
from datagen.blender.estimate_import import apply_camera_model, camera_model_of
from datagen.bodies.bone_map import bone_map_name
from datagen.core.cameras import CameraModel, Pinhole

#: OpenCV world-to-camera used when an estimate has no camera pose: camera at the origin,
from datagen.core.geometry import blender_camera_matrix_world, unit_or_none, world_to_camera_from_blender
from datagen.dataset.estimators import camera_file_of
from datagen.dataset.jobs import DatasetJob


def retarget_mocap(scene: bpy.types.Scene, motion_path: str | Path, body: str = "mannequin",
                   target: bpy.types.Object | None = None, data_dir: str | Path | None = None) -> bpy.types.Object:
    """Retarget a motion file onto ``target`` (an armature with a bone map) or a new body of kind ``body``.

    The clip is baked as an action (frames 1..N, the scene's frame range and fps follow the clip,
    :func:`datagen.blender.retarget.retarget_onto`); returns the armature object.
    """
    from datagen.blender.bodies import build_body
    from datagen.blender.retarget import retarget_onto

    path = Path(motion_path).expanduser()
    if not path.is_file():
        raise FileNotFoundError(f"motion file {path} not found")
    arm = target if target is not None else build_body(body, data_dir=data_dir or None, collection=scene.collection)
    retarget_onto(arm, path)
    arm["posesynth_motion"] = str(path)
    return arm


def body_joints(arm_obj: bpy.types.Object) -> tuple[list[str], np.ndarray]:
    """Canonical joint names and world positions (K, 3, metres) of a PoseSynth body as posed now."""
    from datagen.blender.retarget import read_rig
    from datagen.bodies.bone_map import load_bone_map

    bone_map = load_bone_map(str(bone_map_name(arm_obj)))
    rig = read_rig(arm_obj)
    mw = np.array(arm_obj.matrix_world)
    heads = np.array([mw[:3, :3] @ np.array(arm_obj.pose.bones[n].head) + mw[:3, 3] for n in rig.bone_names])
    tails = np.array([mw[:3, :3] @ np.array(arm_obj.pose.bones[n].tail) + mw[:3, 3] for n in rig.bone_names])
    return bone_map.positions(rig.bone_names, heads, tails)


def camera_pose_for_body(arm_obj: bpy.types.Object | None, egocentric: bool, distance_m: float = 3.5,
                         elevation_deg: float = 10.0, pitch_deg: float = 65.0) -> np.ndarray:
    """OpenCV world-to-camera of the panel's camera: in front of the body (external) or on its head.

    External: ``distance_m`` from the pelvis, ``elevation_deg`` up, facing the body (without a body:
    from (0, -distance, 1) looking at (0, 0, 1)). Egocentric: 0.2 m ahead of and 0.1 m above the
    head joint, pitched ``pitch_deg`` down (``datagen.dataset.rigs.egocentric_camera``); needs a body.
    """
    from datagen.core.geometry import look_at_world_to_camera
    from datagen.dataset.rigs import body_facing, egocentric_camera, external_camera

    if arm_obj is None:
        if egocentric:
            raise ValueError("an egocentric camera needs a body: retarget a mocap clip first (PoseSynth > Mocap)")
        return look_at_world_to_camera(np.array([0.0, -distance_m, 1.0]), np.array([0.0, 0.0, 1.0]))
    bpy.context.view_layer.update()
    names, J = body_joints(arm_obj)
    at = {n: J[i] for i, n in enumerate(names)}
    facing = body_facing(at["l_hip"], at["r_hip"])
    if not egocentric:
        return external_camera(at["pelvis"], facing, 0.0, math.radians(elevation_deg), distance_m)
    top = at.get("head_top", at["head"] + np.array([0.0, 0.0, 0.1]))
    up = unit_or_none(top - at.get("neck", at["head"] - np.array([0.0, 0.0, 0.1])))
    return egocentric_camera(at["head"], facing, up if up is not None else np.array([0.0, 0.0, 1.0]),
                             math.radians(pitch_deg), 0.2, 0.1)


def setup_camera(scene: bpy.types.Scene, model: CameraModel, egocentric: bool = False,
                 body: bpy.types.Object | None = None, camera: bpy.types.Object | None = None,
                 name: str = "PoseSynthCamera") -> bpy.types.Object:
    """Create (or reuse ``camera`` / the scene object ``name``) and set up the PoseSynth camera.

    Intrinsics: :func:`apply_camera_model`; pose: :func:`camera_pose_for_body` (external: 3.5 m from the
    pelvis for a pinhole, 2 m for a fisheye). An egocentric camera
    is parented to the body's head bone so that it follows the animation. The camera becomes the
    scene camera; returns it.
    """
    from datagen.blender.render_setup import new_camera

    if camera is None:
        existing = scene.objects.get(name)
        camera = existing if existing is not None and existing.type == "CAMERA" else new_camera(scene, name)
    T = camera_pose_for_body(body, egocentric, distance_m=3.5 if isinstance(model, Pinhole) else 2.0)
    camera.parent = None
    apply_camera_model(scene, camera, model, None)
    M = Matrix(blender_camera_matrix_world(T).tolist())
    if egocentric and body is not None:
        from datagen.bodies.bone_map import load_bone_map

        bone_map = load_bone_map(str(bone_map_name(body)))
        head_bone = next(b for b, (h, _) in bone_map.mapped.items() if h == "head")
        camera.parent = body
        camera.parent_type = "BONE"
        camera.parent_bone = head_bone
        bpy.context.view_layer.update()
    camera.matrix_world = M
    bpy.context.view_layer.update()
    camera["posesynth_rig"] = "egocentric" if egocentric else "external"
    scene.camera = camera
    return camera


def write_png(path: str | Path, rgb: np.ndarray, image_name: str = "PoseSynth Preview") -> bpy.types.Image:
    """Write an (H, W, 3) uint8 sRGB image as PNG through a Blender image (kept as ``image_name``)."""
    H, W = rgb.shape[:2]
    img = bpy.data.images.get(image_name)
    if img is None or tuple(img.size) != (W, H):
        if img is not None:
            bpy.data.images.remove(img)
        img = bpy.data.images.new(image_name, W, H, alpha=True)
    rgba = np.concatenate([rgb.astype(np.float32) / 255.0, np.ones((H, W, 1), np.float32)], axis=-1)
    img.pixels.foreach_set(np.ascontiguousarray(rgba[::-1]).ravel())
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    img.filepath_raw = str(path)
    img.file_format = "PNG"
    img.save()
    return img


def default_preview_path() -> Path:
    """Where the preview render goes by default: ``<Blender temp dir>/posesynth_preview.png``."""
    return Path(bpy.app.tempdir or tempfile.gettempdir()) / "posesynth_preview.png"


# --- compat shim candidate (move to datagen/blender/compat.py next to ensure_material_nodes) ---
@contextmanager
def _default_lighting(scene: bpy.types.Scene) -> Iterator[None]:
    """A uniform grey world (strength 1) for the duration when the scene has no world and no light."""
    if scene.world is not None or any(o.type == "LIGHT" for o in scene.objects):
        yield
        return
    world = bpy.data.worlds.new("PoseSynth preview world")
    compat.ensure_world_nodes(world)
    bg = next(n for n in world.node_tree.nodes if n.type == "BACKGROUND")
    bg.inputs["Color"].default_value = (0.6, 0.6, 0.6, 1.0)
    bg.inputs["Strength"].default_value = 1.0
    scene.world = world
    try:
        yield
    finally:
        scene.world = None
        bpy.data.worlds.remove(world)


def render_preview(scene: bpy.types.Scene, camera: bpy.types.Object | None = None, samples: int = 16,
                   path: str | Path | None = None) -> Path:
    """Render the scene from ``camera`` (default: the scene camera) with its exact model; return the PNG.

    Cycles on the CPU (:func:`datagen.blender.render_setup.setup_cycles`, ``samples`` per pixel, no
    denoising), colour only; a scene without world and lights is lit by a temporary grey world.
    The PNG (default :func:`default_preview_path`) is kept as the image ``PoseSynth Preview``; its
    camera (spec with ``world_to_camera``) is written to :func:`camera_file_of` so that an estimate
    of it can be placed at the real camera.
    """
    from datagen.blender.render import render_camera
    from datagen.blender.render_setup import setup_cycles
    from datagen.core.files import atomic_write_json

    camera = camera or scene.camera
    if camera is None:
        raise ValueError("the scene has no camera: set one up with PoseSynth > Camera first")
    model = camera_model_of(camera, scene)
    T = world_to_camera_from_blender(np.array(camera.matrix_world))
    setup_cycles(scene, samples=int(samples), denoise=False)
    with _default_lighting(scene):
        out = render_camera(scene, T, model, camera=camera, passes=("rgb",))
    apply_camera_model(scene, camera, model, None)  # a fisheye render re-planned the Blender camera
    path = Path(path) if path else default_preview_path()
    write_png(path, out["rgb"])
    spec = model.to_dict()
    spec.update(world_to_camera=np.asarray(T).tolist(), rig=str(camera.get("posesynth_rig", "external")))
    atomic_write_json(camera_file_of(path), spec)
    return path


def default_estimate_path(image: str | Path, estimator: str) -> Path:
    """Where an estimate of ``image`` goes by default: ``<Blender temp dir>/<stem>.<estimator>.estimate.json``
    (``.sequence.json`` for a video: :data:`datagen.dataset.estimators.VIDEO_SUFFIXES`)."""
    from datagen.dataset.estimators import is_video

    kind = "sequence" if is_video(image) else "estimate"
    return Path(bpy.app.tempdir or tempfile.gettempdir()) / f"{Path(image).stem}.{estimator}.{kind}.json"


#: Running dataset jobs by id (the modal operator polls them; operators cannot hold Python objects).
JOBS: dict[int, DatasetJob] = {}


def this_blender() -> str | None:
    """The running Blender's executable, or None inside a bpy wheel (no binary)."""
    path = bpy.app.binary_path
    return path if path and Path(path).is_file() else None

__all__ = [
    "JOBS",
    "camera_pose_for_body",
    "default_estimate_path",
    "default_preview_path",
    "render_preview",
    "retarget_mocap",
    "setup_camera",
    "this_blender",
    "write_png",
]
