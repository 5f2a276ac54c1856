"""Import estimate files as armatures under a camera.

**Estimate import** (:func:`import_estimate`): an estimate file (:mod:`datagen.dataset.estimate_file`)
becomes

* a **camera object** with the estimate's camera (:func:`apply_camera_model`): a pinhole
  through :func:`datagen.render.blender_pinhole.blender_pinhole_params` (lens, sensor width, shifts, pixel
  aspect: exact); a fisheye as a Cycles ``FISHEYE_EQUIDISTANT`` panorama over the W x H image
  with the model's focal length (exact for a native equidistant model; Kannala-Brandt k and a
  principal-point offset are not represented). The exact model is kept as JSON in the camera's
  ``posesynth_camera`` custom property (what :func:`render_preview` renders). The scene's
  resolution and camera are set to it (``configure_render``).
  Placement: at ``blender_camera_matrix_world(world_to_camera)`` when the estimate's camera
  (or the ``world_to_camera`` argument) has a pose; otherwise at the world origin looking
  along world +Y with image-up = world +Z (:data:`DEFAULT_WORLD_TO_CAMERA`), so that an
  upright person in the image stands upright in the scene, ``z`` metres in front (+Y).
  The input image, when the file exists, is the camera's background image (stretched to the
  camera frame, which then matches the image pixel for pixel for a pinhole).
* an **armature** parented to the camera with an identity local transform: armature space
  is the Blender camera frame, i.e. OpenCV camera coordinates times diag(1, -1, -1). One
  bone per joint, named after the joint, whose **tail is the joint**: a joint with a parent
  joint gets the bone parent joint -> joint, connected to its parent's bone; a root joint gets
  a short bone that ends at the joint, in line with its first child (:data:`ROOT_BONE_LENGTH`).
  So every joint is exactly a bone tail (:func:`armature_joints`; float32 in Blender), world
  positions follow through the camera parent, and the rolls turn each bone's Z axis towards
  the camera. A joint closer than ``min_bone_length`` to its parent (Blender deletes
  zero-length bones) gets a bone of that length ending at it from below (image-up), not
  connected; the estimate itself is kept as JSON in the armature's ``posesynth_estimate``.

No retargeting onto a body template is done (the estimate is a skeleton only).

The add-on's other actions live in :mod:`datagen.blender.addon_actions`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import bpy
import numpy as np
from mathutils import Matrix, Vector

from datagen.blender import compat
from datagen.core.cameras import CameraModel, Pinhole, from_dict
from datagen.core.geometry import CV_TO_BLENDER_CAMERA, blender_camera_matrix_world
from datagen.dataset import estimate_file
from datagen.dataset.estimate_layout import DEFAULT_WORLD_TO_CAMERA, MIN_BONE_LENGTH, BoneSpec, bone_layout

#: Custom property holding a camera's exact model (JSON spec dict).
CAMERA_PROP = "posesynth_camera"
#: Custom property holding the imported estimate (JSON, contract fields and parents).
ESTIMATE_PROP = "posesynth_estimate"


# =========================================================================== estimate import


@contextmanager
def _keep_render_settings(scene: bpy.types.Scene, keep: bool) -> Iterator[None]:
    """Restore the scene's resolution, pixel aspect and camera afterwards when ``keep``."""
    r = scene.render
    saved = (r.resolution_x, r.resolution_y, r.resolution_percentage, r.pixel_aspect_x, r.pixel_aspect_y,
             scene.camera)
    try:
        yield
    finally:
        if keep:
            (r.resolution_x, r.resolution_y, r.resolution_percentage, r.pixel_aspect_x, r.pixel_aspect_y,
             scene.camera) = saved


def apply_camera_model(scene: bpy.types.Scene, camera: bpy.types.Object, model: CameraModel,
                       world_to_camera: np.ndarray | None = None, configure_render: bool = True) -> None:
    """Set ``camera`` to ``model`` and store the model as JSON in its ``posesynth_camera`` property.

    Pinhole: :func:`datagen.blender.render_setup.configure_camera` (exact). Fisheye: a Cycles
    ``FISHEYE_EQUIDISTANT`` panorama (:func:`datagen.blender.compat.set_panorama`) over the model's
    W x H image with ``fisheye_fov = W / f`` (radians), i.e. an equidistant lens with the model's
    focal length about the image centre: exact for a native equidistant model (square, centred);
    for Kannala-Brandt, k and a principal-point offset are not represented (:func:`render_preview`
    renders the exact model). ``world_to_camera`` (OpenCV 4x4) sets the pose. The scene's
    resolution, pixel aspect and camera are set too, unless ``configure_render`` is False.
    """
    from datagen.blender.render_setup import configure_camera

    with _keep_render_settings(scene, keep=not configure_render):
        if isinstance(model, Pinhole):
            configure_camera(scene, camera, model, world_to_camera)
        else:
            W, H = int(model.width), int(model.height)
            fov = min(W / math.sqrt(model.fx * model.fy), 2.0 * math.pi)
            compat.set_panorama(camera.data, "FISHEYE_EQUIDISTANT", fisheye_fov=fov)
            camera.data.shift_x = camera.data.shift_y = 0.0
            r = scene.render
            r.resolution_x, r.resolution_y, r.resolution_percentage = W, H, 100
            r.pixel_aspect_x = r.pixel_aspect_y = 1.0
            if world_to_camera is not None:
                camera.matrix_world = Matrix(blender_camera_matrix_world(np.asarray(world_to_camera, float)).tolist())
            scene.camera = camera
    camera[CAMERA_PROP] = json.dumps(model.to_dict())


def camera_model_of(camera: bpy.types.Object, scene: bpy.types.Scene | None = None) -> CameraModel:
    """The exact model of a camera object: its ``posesynth_camera`` property, or (a plain perspective
    camera) the pinhole its lens, sensor, shifts and the scene's resolution give."""
    from datagen.render.blender_pinhole import BlenderPinhole

    if camera is None or camera.type != "CAMERA":
        raise ValueError(f"{getattr(camera, 'name', camera)!r} is not a camera object")
    if camera.get(CAMERA_PROP):
        return from_dict(json.loads(camera[CAMERA_PROP]))
    cam, r = camera.data, (scene or bpy.context.scene).render
    W = round(r.resolution_x * r.resolution_percentage / 100)
    H = round(r.resolution_y * r.resolution_percentage / 100)
    horizontal = cam.sensor_fit == "HORIZONTAL" or (cam.sensor_fit == "AUTO" and W * r.pixel_aspect_x
                                                    >= H * r.pixel_aspect_y)
    if cam.type != "PERSP" or cam.lens_unit != "MILLIMETERS" or not horizontal:
        raise ValueError(f"camera {camera.name!r}: not a PoseSynth camera and not a perspective camera with a "
                         "horizontal sensor fit; set it up with PoseSynth > Camera first")
    return BlenderPinhole(width=W, height=H, lens_mm=cam.lens, sensor_width_mm=cam.sensor_width,
                          shift_x=cam.shift_x, shift_y=cam.shift_y, pixel_aspect_x=r.pixel_aspect_x,
                          pixel_aspect_y=r.pixel_aspect_y).to_pinhole()


def _background_image(camera: bpy.types.Object, path: Path | None) -> bool:
    if path is None or not path.is_file():
        return False
    image = bpy.data.images.load(str(path), check_existing=True)
    bg = camera.data.background_images.new()
    bg.image = image
    bg.frame_method = "STRETCH"  # the image fills the camera frame: pixels line up with the render
    bg.alpha = 1.0
    camera.data.show_background_images = True
    return True


def _build_bones(arm_obj: bpy.types.Object, bones: Sequence[BoneSpec]) -> None:
    from datagen.blender.context import edit_mode

    with edit_mode(arm_obj):
        ebones = arm_obj.data.edit_bones
        made: dict[str, Any] = {}
        for spec in bones:
            eb = ebones.new(spec.name)
            eb.head, eb.tail = Vector(spec.head), Vector(spec.tail)
            made[spec.name] = eb
        for spec in bones:
            eb = made[spec.name]
            if spec.parent is not None:
                eb.parent = made[spec.parent]
                eb.use_connect = spec.connect
            eb.align_roll(Vector(spec.roll_towards))


def import_estimate(source: str | Path | Mapping[str, Any], scene: bpy.types.Scene | None = None, *,
                    name: str | None = None, collection: bpy.types.Collection | None = None,
                    world_to_camera: np.ndarray | None = None, base_dir: str | Path | None = None,
                    configure_render: bool = True, background_image: bool = True,
                    min_bone_length: float = MIN_BONE_LENGTH) -> bpy.types.Object:
    """Import an estimate (a file path or an estimate dict) as an armature under a new camera.

    Args:
        source: estimate file or dict (validated by :func:`datagen.dataset.estimate_file.load`).
        scene: the scene (default: the context's); the camera becomes its camera with ``configure_render``.
        name: base name of the objects (default ``"<estimator> estimate"``); the camera gets ``" camera"``.
        collection: where to link both objects (default: the scene's master collection).
        world_to_camera: OpenCV 4x4 pose overriding the estimate's ``camera.world_to_camera``.
        base_dir: folder a relative ``image`` is relative to (default: the estimate file's folder).
        configure_render: set the scene's resolution, pixel aspect and camera to the estimate's camera.
        background_image: show the input image (when its file exists) as the camera's background.
        min_bone_length: shortest bone (metres), see the module docstring.

    Returns:
        The armature object (its ``parent`` is the camera object). Custom properties:
        ``posesynth_estimate`` (JSON), ``posesynth_estimator``, ``posesynth_image`` (the image path or
        ""), ``posesynth_image_loaded`` (whether it became the background); each bone has
        ``posesynth_score`` when the estimate has scores.
    """
    est = estimate_file.load(source if not isinstance(source, Path) else str(source))
    scene = scene or bpy.context.scene
    collection = collection or scene.collection
    name = name or f"{est['estimator']} estimate"
    model = estimate_file.camera_model(est)
    T = world_to_camera if world_to_camera is not None else estimate_file.world_to_camera(est)
    T = DEFAULT_WORLD_TO_CAMERA if T is None else np.asarray(T, dtype=np.float64)

    cam_obj = bpy.data.objects.new(f"{name} camera", bpy.data.cameras.new(f"{name} camera"))
    cam_obj.data.clip_start, cam_obj.data.clip_end = 0.01, 1000.0
    collection.objects.link(cam_obj)
    apply_camera_model(scene, cam_obj, model, T, configure_render=configure_render)
    cam_obj["posesynth_rig"] = str(est["camera"].get("rig", ""))

    image = estimate_file.image_path(est, base_dir)
    loaded = _background_image(cam_obj, image) if background_image else False

    arm_obj = bpy.data.objects.new(name, bpy.data.armatures.new(name))
    collection.objects.link(arm_obj)
    arm_obj.parent = cam_obj
    arm_obj.matrix_parent_inverse = Matrix.Identity(4)
    arm_obj.matrix_basis = Matrix.Identity(4)
    arm_obj.show_in_front = True
    joints_bl = estimate_file.joints_3d_cam(est) @ CV_TO_BLENDER_CAMERA[:3, :3].T
    bones = bone_layout(est["joint_names"], joints_bl, est["parents"], min_bone_length)
    _build_bones(arm_obj, bones)
    scores = est.get("scores")
    for j, joint in enumerate(est["joint_names"]):
        if scores is not None:
            arm_obj.data.bones[joint]["posesynth_score"] = float(scores[j])
    arm_obj[ESTIMATE_PROP] = json.dumps({k: v for k, v in est.items() if not k.startswith("_")})
    arm_obj["posesynth_estimator"] = str(est["estimator"])
    arm_obj["posesynth_image"] = str(image) if image is not None else ""
    arm_obj["posesynth_image_loaded"] = bool(loaded)
    return arm_obj


def armature_joints(arm_obj: bpy.types.Object, world: bool = True) -> tuple[list[str], np.ndarray]:
    """Joint names and positions (J, 3, metres) of an imported estimate armature: its bone tails.

    ``world`` True: Blender world coordinates (through the camera parent); False: the OpenCV
    camera frame of the estimate (as in ``joints_3d_cam``).
    """
    est = json.loads(arm_obj[ESTIMATE_PROP])
    names = list(est["joint_names"])
    return names, tails_in_frame(arm_obj, np.array([np.array(arm_obj.data.bones[n].tail_local) for n in names]),
                                 world)


def tails_in_frame(arm_obj: bpy.types.Object, tails: np.ndarray, world: bool) -> np.ndarray:
    """Armature-space points ``(J, 3)`` of an estimate or sequence armature (parented to its camera, whose
    Blender axes it uses) in Blender world coordinates (``world``) or in the OpenCV camera frame, metres."""
    if not world:
        return tails @ CV_TO_BLENDER_CAMERA[:3, :3].T
    M = np.array(arm_obj.matrix_world)
    return tails @ M[:3, :3].T + M[:3, 3]

__all__ = [
    "CAMERA_PROP",
    "ESTIMATE_PROP",
    "apply_camera_model",
    "armature_joints",
    "camera_model_of",
    "import_estimate",
    "tails_in_frame",
]
