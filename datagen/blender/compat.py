"""Every Blender-version difference PoseSynth depends on, in one place.

Nothing else in the project looks at ``bpy.app.version``: code that needs a
version-dependent API calls a function here. Supported: the Debian Blender 3.4
binary, the bpy wheels 4.2 LTS, 4.5 LTS and 5.0.

Facts encoded here (checked on 3.4.1, 4.2.23 and 5.0.1 unless noted):

* Panorama camera settings (``panorama_type``, ``fisheye_fov``,
  ``fisheye_polynomial_k*``) live on ``camera.cycles`` in 3.x and on the camera
  data itself from 4.0.
* Actions are slotted from 4.4: F-curves live in a channelbag of the action's
  layer/strip for one slot; ``Action.fcurves`` is gone in 5.0.
* ``Bone.select`` is gone in 5.0 (selection is on the pose bone).
* EEVEE's engine id is ``BLENDER_EEVEE`` in 3.x, ``BLENDER_EEVEE_NEXT`` in 4.2-4.5
  and ``BLENDER_EEVEE`` again in 5.0.
* The compositor node tree is ``scene.node_tree`` (after ``scene.use_nodes = True``)
  before 5.0 and a node group assigned to ``scene.compositing_node_group`` in 5.0.
* A new material has a node tree from 5.0 (``Material.use_nodes`` is deprecated
  there); before, ``use_nodes = True`` creates it.
* Image settings have a ``media_type`` that must be set before ``file_format`` for
  multilayer EXR in 5.0.
* Cycles' GPU devices are listed by the add-on's preferences: ``refresh_devices()``
  then ``get_devices_for_type(TYPE)`` on 3.4, 4.2 and 5.0 (``get_devices()`` is deprecated
  from 4.x); ``compute_device_type`` only accepts the backends this build has
  (no METAL on Linux: TypeError).
* The motion-blur shutter position is ``scene.cycles.motion_blur_position`` in 3.x and
  ``scene.render.motion_blur_position`` from 4.x (``use_motion_blur`` and
  ``motion_blur_shutter`` are on ``scene.render`` in all three).
"""

from __future__ import annotations

import contextlib
from typing import Any

import bpy

#: (major, minor, patch) of the running Blender.
BLENDER_VERSION: tuple[int, int, int] = tuple(bpy.app.version)  # type: ignore[assignment]

SLOTTED_ACTIONS = BLENDER_VERSION >= (4, 4, 0)
PANORAMA_ON_CAMERA = BLENDER_VERSION >= (4, 0, 0)
COMPOSITOR_NODE_GROUP = BLENDER_VERSION >= (5, 0, 0)
BONE_SELECT_ON_POSE_BONE = BLENDER_VERSION >= (5, 0, 0)
NODE_TREES_ALWAYS_USED = BLENDER_VERSION >= (5, 0, 0)


def version_string() -> str:
    """Blender's own version string, e.g. ``"4.2.23 LTS"``."""
    return str(bpy.app.version_string)


def eevee_engine_id() -> str:
    """The render-engine identifier of EEVEE in this Blender."""
    if (4, 2, 0) <= BLENDER_VERSION < (5, 0, 0):
        return "BLENDER_EEVEE_NEXT"
    return "BLENDER_EEVEE"


# --------------------------------------------------------------------------- cameras


def _panorama_owner(cam: bpy.types.Camera) -> Any:
    return cam if PANORAMA_ON_CAMERA else cam.cycles


def set_panorama(cam: bpy.types.Camera, panorama_type: str, **settings: float) -> None:
    """Make ``cam`` a Cycles panoramic camera of ``panorama_type``.

    ``settings`` are the panorama properties without their owner, e.g.
    ``fisheye_fov=3.3`` (radians) or ``fisheye_polynomial_k1=-0.01``.
    """
    cam.type = "PANO"
    owner = _panorama_owner(cam)
    owner.panorama_type = panorama_type
    for name, value in settings.items():
        if not hasattr(owner, name):
            raise AttributeError(f"Blender {version_string()}: camera has no panorama setting {name!r}")
        setattr(owner, name, value)


def get_panorama(cam: bpy.types.Camera, name: str) -> Any:
    """Read one panorama setting (``panorama_type``, ``fisheye_fov``, ...)."""
    return getattr(_panorama_owner(cam), name)


# --------------------------------------------------------------------------- actions


def ensure_action(id_data: bpy.types.ID, name: str) -> bpy.types.Action:
    """Create an action named ``name`` and assign it to ``id_data`` (with a slot from 4.4)."""
    action = bpy.data.actions.new(name)
    anim = id_data.animation_data or id_data.animation_data_create()
    anim.action = action
    if SLOTTED_ACTIONS and anim.action_slot is None:
        slot = action.slots.new(id_type=id_data.id_type, name=id_data.name)
        anim.action_slot = slot
    return action


def _channelbag(action: bpy.types.Action, id_data: bpy.types.ID, create: bool) -> Any:
    from bpy_extras import anim_utils

    anim = id_data.animation_data
    slot = anim.action_slot if anim is not None and anim.action == action else None
    if slot is None:
        slot = action.slots[0] if len(action.slots) else None
    if slot is None:
        if not create:
            return None
        slot = action.slots.new(id_type=id_data.id_type, name=id_data.name)
    if create:
        return anim_utils.action_ensure_channelbag_for_slot(action, slot)
    return anim_utils.action_get_channelbag_for_slot(action, slot)


def action_fcurves(action: bpy.types.Action, id_data: bpy.types.ID) -> list[bpy.types.FCurve]:
    """All F-curves of ``action`` that animate ``id_data`` (its slot from 4.4)."""
    if not SLOTTED_ACTIONS:
        return list(action.fcurves)
    bag = _channelbag(action, id_data, create=False)
    return list(bag.fcurves) if bag is not None else []


def new_fcurve(action: bpy.types.Action, id_data: bpy.types.ID, data_path: str, index: int = 0,
               group: str = "") -> bpy.types.FCurve:
    """Create an F-curve in ``action`` for ``id_data`` (in its slot's channelbag from 4.4)."""
    if not SLOTTED_ACTIONS:
        return action.fcurves.new(data_path, index=index, action_group=group)
    bag = _channelbag(action, id_data, create=True)
    fcurve = bag.fcurves.new(data_path, index=index)
    if group:
        grp = bag.groups.get(group) or bag.groups.new(group)
        fcurve.group = grp
    return fcurve


# --------------------------------------------------------------------------- bones


def set_bone_selected(armature_obj: bpy.types.Object, bone_name: str, selected: bool) -> None:
    """Select or deselect a bone of an armature object."""
    if BONE_SELECT_ON_POSE_BONE:
        armature_obj.pose.bones[bone_name].select = selected
    else:
        armature_obj.data.bones[bone_name].select = selected


def is_bone_selected(armature_obj: bpy.types.Object, bone_name: str) -> bool:
    """Whether a bone of an armature object is selected."""
    if BONE_SELECT_ON_POSE_BONE:
        return bool(armature_obj.pose.bones[bone_name].select)
    return bool(armature_obj.data.bones[bone_name].select)


# --------------------------------------------------------------------------- materials


def ensure_material_nodes(mat: bpy.types.Material) -> None:
    """Make sure ``mat`` has its shader node tree (Principled BSDF + output)."""
    if mat.node_tree is None:
        mat.use_nodes = True


def ensure_world_nodes(world: bpy.types.World) -> None:
    """Make sure ``world`` has its node tree (``World.use_nodes`` is deprecated from 5.0)."""
    if NODE_TREES_ALWAYS_USED:
        return  # 5.0: a new world has its node tree and always uses it
    if world.node_tree is None or not world.use_nodes:
        world.use_nodes = True


# --------------------------------------------------------------------------- output


def compositor_tree(scene: bpy.types.Scene, create: bool = True) -> Any:
    """The scene's compositor node tree (created and enabled when ``create``)."""
    if COMPOSITOR_NODE_GROUP:
        tree = scene.compositing_node_group
        if tree is None and create:
            tree = bpy.data.node_groups.new(f"{scene.name} Compositor", "CompositorNodeTree")
            scene.compositing_node_group = tree
        return tree
    if create:
        scene.use_nodes = True
    return scene.node_tree


def set_image_format(image_settings: Any, file_format: str, **settings: Any) -> None:
    """Set an ImageFormatSettings' file format (``OPEN_EXR_MULTILAYER``, ``PNG``, ...).

    From 5.0 the media type must be chosen first; ``settings`` (``color_depth``,
    ``exr_codec``, ``color_mode``) are applied after the format.
    """
    if hasattr(image_settings, "media_type"):
        media = {"OPEN_EXR_MULTILAYER": "MULTI_LAYER_IMAGE"}.get(file_format, "IMAGE")
        image_settings.media_type = media
    image_settings.file_format = file_format
    for name, value in settings.items():
        setattr(image_settings, name, value)


def set_motion_blur(scene: bpy.types.Scene, enabled: bool, shutter_frames: float = 0.5,
                    position: str = "CENTER") -> None:
    """Cycles motion blur on or off; ``shutter_frames``: open time in frames; ``position``: CENTER |
    START | END of the shutter relative to the current frame."""
    scene.render.use_motion_blur = bool(enabled)
    scene.render.motion_blur_shutter = float(shutter_frames)
    owner = scene.render if hasattr(scene.render, "motion_blur_position") else scene.cycles
    owner.motion_blur_position = position


# --------------------------------------------------------------------------- render devices

#: Cycles GPU backends in the order ``auto`` tries them.
GPU_BACKENDS = ("OPTIX", "CUDA", "HIP", "ONEAPI", "METAL")


def _cycles_preferences() -> Any:
    addon = bpy.context.preferences.addons.get("cycles")
    return None if addon is None else addon.preferences


def cycles_gpu_devices(backends: tuple[str, ...] = GPU_BACKENDS) -> tuple[str | None, list[str]]:
    """The first of ``backends`` for which Cycles finds a GPU: (backend, device names), or (None, [])."""
    prefs = _cycles_preferences()
    if prefs is None:
        return None, []
    for backend in backends:
        try:
            prefs.compute_device_type = backend
        except TypeError:  # not built into this Blender
            continue
        prefs.refresh_devices()
        gpus = [d for d in prefs.get_devices_for_type(backend) if d.type == backend]
        if gpus:
            return backend, [d.name for d in gpus]
    prefs.compute_device_type = "NONE"
    return None, []


def use_cycles_gpu(scene: bpy.types.Scene, backend: str) -> list[str]:
    """Render ``scene`` on every GPU of ``backend`` (only those; CPU devices off); returns their names."""
    prefs = _cycles_preferences()
    prefs.compute_device_type = backend
    prefs.refresh_devices()
    names = []
    for dev in prefs.get_devices_for_type(backend):
        dev.use = dev.type == backend
        if dev.use:
            names.append(dev.name)
    scene.cycles.device = "GPU"
    return names


# --------------------------------------------------------------------------- importers

#: Options of Blender's bundled FBX importer used for character files, passed where the importer has them.
FBX_IMPORT_OPTIONS: dict[str, Any] = {"use_anim": False, "ignore_leaf_bones": False,
                                      "automatic_bone_orientation": False, "use_custom_props": False}


def import_fbx(path: Any) -> list[bpy.types.Object]:
    """Run Blender's bundled FBX importer (add-on ``io_scene_fbx``, enabled if needed) on ``path``; returns
    the objects it created and restores the selection. Options: :data:`FBX_IMPORT_OPTIONS` where this
    Blender's importer has them (the same on 3.4, 4.2 and 5.0). RuntimeError when the importer fails."""
    import addon_utils

    if not hasattr(bpy.types, "IMPORT_SCENE_OT_fbx"):
        addon_utils.enable("io_scene_fbx", default_set=True)
    if not hasattr(bpy.types, "IMPORT_SCENE_OT_fbx"):
        raise RuntimeError("Blender's FBX importer (add-on io_scene_fbx) is not available")
    result, new = run_importer(bpy.ops.import_scene.fbx, path, FBX_IMPORT_OPTIONS)
    if "FINISHED" not in result:
        raise RuntimeError(f"the FBX importer returned {result}")
    return new


def run_importer(operator: Any, path: Any, options: dict[str, Any],
                 wrap: Any = contextlib.nullcontext) -> tuple[set[str], list[bpy.types.Object]]:
    """Run an import operator (e.g. ``bpy.ops.import_scene.gltf``) on ``path`` with those of ``options`` this
    Blender's operator has, inside the context manager ``wrap()``, in object mode; returns its result and
    the objects it created, and restores the selection and the active object. The operator's own
    exceptions propagate."""
    view_layer = bpy.context.view_layer
    active = view_layer.objects.active
    if active is not None and active.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    before = set(bpy.data.objects)
    selected = [o for o in view_layer.objects if o.select_get(view_layer=view_layer)]
    available = {p.identifier for p in operator.get_rna_type().properties}
    try:
        with wrap():
            result = operator(filepath=str(path), **{k: v for k, v in options.items() if k in available})
    finally:
        new = [o for o in bpy.data.objects if o not in before]
        for o in view_layer.objects:
            o.select_set(o in selected, view_layer=view_layer)
        view_layer.objects.active = active if active is not None and active.name in view_layer.objects else None
    return set(result), new
