"""Render exact pinhole and Kannala-Brandt fisheye images and label passes with Cycles, headless.

On the CPU, or a GPU chosen by :func:`datagen.blender.render_setup.resolve_device`.

Works on Blender 3.4 (Debian binary), 4.2 and 5.0 (bpy wheels); see docs/rendering.md.

Frames and units (DESIGN.md): world = Blender world (metres, Z up); every camera is
given as an OpenCV ``world_to_camera`` 4x4 (x right, y down, z forward) and a camera
model from :mod:`datagen.core.cameras`; pixels in the OpenCV convention.

What Blender renders natively, and how the rest is made (measured on 3.4.1, 4.2.23
and 5.0.1, identical on all three):

* **Pinhole**: a perspective camera with ``sensor_fit = 'HORIZONTAL'``, lens, sensor
  width, shift and pixel aspect (:func:`datagen.render.blender_pinhole.blender_pinhole_params`)
  reproduces any fx, fy, cx, cy exactly. Its Depth pass holds **camera z**.
* **Equidistant fisheye**: ``FISHEYE_EQUIDISTANT`` on a square W x W image maps
  theta = r_px / (W/2) * fov/2 about ((W-1)/2, (W-1)/2). Its Depth pass holds the
  **ray distance** from the camera centre.
* **Kannala-Brandt** (and any other fisheye): an equidistant render planned to cover
  every target pixel (:func:`datagen.render.warp.plan_equidistant`), resampled exactly
  through the target model's ``unproject`` (:func:`render_kannala_brandt`).
* Depth, object index and material index are written by Cycles from the first sample
  only, and the first sample goes through the pixel centre: the data passes are exact
  point samples at pixel centres (box test: relative depth error 1e-5).
* Masks: the person mask is the Object Index pass (``object.pass_index``; see
  ``persons``); body parts come from the Material Index pass when the persons' materials
  were split by part (:func:`datagen.blender.render_passes.split_materials_by_part`, what
  dataset generation does), else from a second 1-sample render with a view-layer
  material override that emits the mesh's ``part_id`` attribute.
* Passes are written by a compositor File Output node as one single-layer float32
  OPEN_EXR per pass (the only method that works on all three versions; 5.0 writes
  only Combined with ``render(write_still=True)`` to a multilayer EXR) and read back with
  Blender's own image loader (the ``OpenEXR`` package crashes inside Blender 3.4, and
  OpenCV cannot read the single-channel EXRs 4.2 writes).

The returned dict (:func:`render_passes`, :func:`render_kannala_brandt`,
:func:`render_camera`), (H, W) = the camera model's image size:

``rgb``            (H, W, 3) uint8 sRGB (linear Combined through the sRGB OETF, i.e. the
                   ``Standard`` view transform; premultiplied over black when the film is transparent)
``alpha``          (H, W) float32 coverage (1 where anything was rendered, incl. the world)
``rgb_linear``     (H, W, 3) float32 linear Rec.709 radiance (``keep_linear=True``)
``depth``          (H, W) float32 camera z in the OpenCV frame of the labelled camera, metres;
                   ``inf`` where no surface (background or outside the field of view);
                   negative for surfaces behind the image plane (fisheye, theta > 90 deg)
``ray_distance``   (H, W) float32 distance from the camera centre along the pixel's ray
                   (``ray_distance=True``); ``inf`` where no surface
``object_index``   (H, W) int32 ``pass_index`` of the object seen (0: background / none)
``mask``           (H, W) bool, object_index > 0 (the person mask)
``part_index``     (H, W) uint8 body part (``part_id`` attribute; 0: background or an object
                   with pass_index 0) — with ``"parts"`` in ``passes``
``material_index`` (H, W) int32 ``Material.pass_index`` — with ``"material"`` in ``passes``
``valid``          (H, W) bool, pixel inside the camera's field of view
``timings``        {"render_s": pure ``bpy.ops.render.render`` time of the beauty render,
                   "label_render_s": of the parts render (0 when the parts come from the
                   Material Index pass), "overhead_s": everything else
                   (setup, EXR write/read, warps), "total_s"}
``info``           {"depth": definition, "model": the labelled camera (spec dict), "render_camera":
                   what Cycles rendered, "world_to_camera": 4x4 list, "blender": version string}
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Sequence
from typing import Any

import bpy
import numpy as np

from datagen.blender import compat
from datagen.blender.render_passes import (
    _collect,
    _label_render_settings,
    _pass_files,
    _person_indices,
    _render,
    parts_in_material_index,
)
from datagen.blender.render_setup import (
    ALL_PASSES,
    CYCLES_BACKGROUND_DEPTH,
    DEFAULT_PASSES,
    configure_camera,
    new_camera,
)
from datagen.core.cameras import CameraModel, Equidistant, KannalaBrandt, Pinhole
from datagen.core.geometry import world_to_camera_from_blender
from datagen.render.conversions import camera_z_from_ray_distance, linear_to_srgb8, ray_distance_from_camera_z
from datagen.render.warp import EquidistantRender, make_warp, pixel_grid, plan_equidistant

# =========================================================================== rendering


def _render_raw(scene: bpy.types.Scene, passes: Sequence[str], persons: Sequence[bpy.types.Object] | None,
                part_attribute: str, view_layer: bpy.types.ViewLayer | None, workdir: str | None,
                filter_scale: float = 1.0) -> dict[str, Any]:
    """Render the scene camera as configured; raw passes on the render grid, Cycles' own definitions."""
    unknown = sorted(set(passes) - set(ALL_PASSES))
    if unknown:
        raise ValueError(f"render: unknown pass(es) {unknown}; valid: {', '.join(ALL_PASSES)}")
    view_layer = view_layer or scene.view_layers[0]
    keys = ["rgb", "alpha", "object_index"]
    if "depth" in passes:
        keys.append("depth")
    parts_from_materials = "parts" in passes and parts_in_material_index(persons)
    if "material" in passes or parts_from_materials:
        keys.append("material_index")
    timings = {"render_s": 0.0, "label_render_s": 0.0}
    raw: dict[str, Any] = {}
    prev_filter = scene.cycles.filter_width
    with tempfile.TemporaryDirectory(prefix="posesynth_render_", dir=workdir) as tmp, \
            _person_indices(scene, persons):
        try:
            scene.cycles.filter_width = min(10.0, prev_filter * filter_scale)
            with _pass_files(scene, view_layer, tmp, keys):
                timings["render_s"] = _render(scene)
            files = _collect(tmp, keys)
        finally:
            scene.cycles.filter_width = prev_filter
        raw["rgb_linear"] = files["rgb"][..., :3]
        raw["alpha"] = files["alpha"][..., 0]
        raw["object_index"] = np.rint(files["object_index"][..., 0]).astype(np.int32)
        if "depth" in files:
            d = files["depth"][..., 0].astype(np.float32)
            raw["cycles_depth"] = np.where(d >= 0.5 * CYCLES_BACKGROUND_DEPTH, np.inf, d).astype(np.float32)
        if "material_index" in files:
            raw["material_index"] = np.rint(files["material_index"][..., 0]).astype(np.int32)
        if parts_from_materials:
            part = np.clip(raw["material_index"], 0, 255).astype(np.uint8)
            part[raw["object_index"] <= 0] = 0
            raw["part_index"] = part
            if "material" not in passes:
                del raw["material_index"]
        elif "parts" in passes:
            with _label_render_settings(scene, view_layer, part_attribute), \
                    _pass_files(scene, view_layer, tmp, ["rgb"]):
                timings["label_render_s"] = _render(scene)
            lab = _collect(tmp, ["rgb"])["rgb"]
            part = np.clip(np.rint(lab[..., 0]), 0, 255).astype(np.uint8)
            part[raw["object_index"] <= 0] = 0
            raw["part_index"] = part
    raw["timings"] = timings
    return raw


def _finish(out: dict[str, Any], keep_linear: bool, t_start: float, timings: dict[str, float]) -> dict[str, Any]:
    out["rgb"] = linear_to_srgb8(out["rgb_linear"])
    if not keep_linear:
        del out["rgb_linear"]
    out["mask"] = out["object_index"] > 0
    total = time.perf_counter() - t_start
    out["timings"] = {**timings, "overhead_s": total - timings["render_s"] - timings["label_render_s"],
                      "total_s": total}
    return out


def _depth_info(ray_distance: bool) -> str:
    extra = "; ray_distance: metres along the pixel ray" if ray_distance else ""
    return "camera_z: OpenCV-frame z of the surface seen at the pixel centre, metres, inf = none" + extra


def render_passes(scene: bpy.types.Scene, camera: bpy.types.Object, model: CameraModel | EquidistantRender,
                  world_to_camera: np.ndarray | None = None, *, passes: Sequence[str] = DEFAULT_PASSES,
                  ray_distance: bool = False, persons: Sequence[bpy.types.Object] | None = None,
                  part_attribute: str = "part_id", keep_linear: bool = False,
                  view_layer: bpy.types.ViewLayer | None = None, workdir: str | None = None) -> dict[str, Any]:
    """Render a camera Blender represents exactly (pinhole, or square centred equidistant) with its passes.

    Args:
        scene: a scene set up with :func:`setup_cycles`.
        camera: camera object; :func:`configure_camera` applies ``model`` (and the pose) to it.
        model: :class:`Pinhole` (with width/height), :class:`EquidistantRender`, or a native
            :class:`Equidistant`; other models: :func:`render_kannala_brandt`.
        world_to_camera: OpenCV 4x4 pose; None keeps the camera object's pose.
        passes: subset of :data:`ALL_PASSES` (rgb, alpha, object_index, mask and valid always come).
        ray_distance: also return the ray distance image.
        persons: objects (e.g. mannequin armatures) that get pass_index 1, 2, ... (their
            descendants too) while rendering, every other object 0; None keeps the pass indices.
        part_attribute: integer mesh attribute holding the body part (constant per face).
        keep_linear: also return ``rgb_linear``.
        view_layer: the view layer to render (default: the scene's first).
        workdir: parent of the temporary EXR directory (default: the system's).

    Returns:
        The pass dict described in the module docstring.
    """
    t0 = time.perf_counter()
    native = configure_camera(scene, camera, model, world_to_camera)
    raw = _render_raw(scene, passes, persons, part_attribute, view_layer, workdir)
    H, W = raw["alpha"].shape
    pix = pixel_grid(W, H).reshape(-1, 2)
    rays = np.asarray(native.unproject(pix)).reshape(H, W, 3)
    if isinstance(native, EquidistantRender):
        r = np.hypot(pix[:, 0] - native.centre, pix[:, 1] - native.centre).reshape(H, W)
        valid = r / native.focal <= native.max_theta
    else:
        valid = np.ones((H, W), dtype=bool)
    out: dict[str, Any] = {k: raw[k] for k in ("rgb_linear", "alpha", "object_index", "material_index",
                                                "part_index") if k in raw}
    if "depth" in passes:
        if isinstance(native, Pinhole):  # Cycles: camera z for perspective cameras
            z = raw["cycles_depth"]
            dist = ray_distance_from_camera_z(z, rays)
        else:  # Cycles: ray distance for panoramic cameras
            dist = raw["cycles_depth"]
            z = camera_z_from_ray_distance(dist, rays)
        out["depth"] = np.where(valid, z, np.inf).astype(np.float32)
        if ray_distance:
            out["ray_distance"] = np.where(valid, dist, np.inf).astype(np.float32)
    out["valid"] = valid
    for key in ("object_index", "part_index", "material_index"):
        if key in out:
            out[key][~valid] = 0
    out["rgb_linear"][~valid] = 0.0
    out["alpha"][~valid] = 0.0
    pose = world_to_camera if world_to_camera is not None else world_to_camera_from_blender(
        np.array(camera.matrix_world))
    out["info"] = {"depth": _depth_info(ray_distance), "model": _model_dict(native),
                   "render_camera": _model_dict(native), "world_to_camera": np.asarray(pose, float).tolist(),
                   "blender": compat.version_string()}
    return _finish(out, keep_linear, t0, raw["timings"])


def _model_dict(model: CameraModel | EquidistantRender) -> dict[str, Any]:
    if isinstance(model, EquidistantRender):
        return {"model": "cycles_fisheye_equidistant", "size": model.size, "fov_deg": model.fov_deg,
                "f": model.focal, "c": model.centre}
    return model.to_dict()


def render_kannala_brandt(scene: bpy.types.Scene, world_to_camera: np.ndarray, kb_model: KannalaBrandt, *,
                          camera: bpy.types.Object | None = None, supersample: float = 1.0,
                          scale_filter: bool = True, passes: Sequence[str] = DEFAULT_PASSES,
                          ray_distance: bool = False, persons: Sequence[bpy.types.Object] | None = None,
                          part_attribute: str = "part_id", keep_linear: bool = False,
                          view_layer: bpy.types.ViewLayer | None = None, workdir: str | None = None,
                          depth_rel_tol: float = 0.05) -> dict[str, Any]:
    """Render a Kannala-Brandt (or any equidistant) fisheye image exactly, with all passes.

    Renders the equidistant fisheye of :func:`datagen.render.warp.plan_equidistant`
    (``supersample``) from the same pose and resamples every pass into ``kb_model``'s
    image: colour and alpha bilinearly (in linear radiance), depth by the edge-aware
    bilinear of :func:`datagen.render.warp.warp_image` on the ray distance, then
    z = distance * ray_z of the target pixel's ray; indices and parts by nearest pixel.
    Pixels beyond the model's fov/2 are invalid: rgb 0, alpha 0, depth inf, indices 0.

    Args:
        world_to_camera: OpenCV 4x4 pose of the fisheye camera.
        kb_model: the labelled camera (width and height required).
        camera: camera object to use (default: a new one named ``PoseSynthFisheye``).
        supersample: render resolution over target resolution, at least, everywhere.
        scale_filter: widen Cycles' pixel filter by ``supersample`` so that rgb is filtered
            at the target's scale (data passes are unaffected).
        depth_rel_tol: depth edge threshold of the depth warp.
        Other arguments: as :func:`render_passes`.

    Returns:
        The pass dict of the module docstring; ``info["render_camera"]`` describes the
        equidistant render.
    """
    t0 = time.perf_counter()
    if not isinstance(kb_model, KannalaBrandt):
        raise TypeError(f"render_kannala_brandt: needs a KannalaBrandt/Equidistant model, got {kb_model.model}")
    plan = plan_equidistant(kb_model, supersample)
    if camera is None:
        camera = new_camera(scene, "PoseSynthFisheye")
    configure_camera(scene, camera, plan, world_to_camera)
    raw = _render_raw(scene, passes, persons, part_attribute, view_layer, workdir,
                      filter_scale=supersample if scale_filter else 1.0)
    warp = make_warp(kb_model, plan)
    out: dict[str, Any] = {}
    rgba = np.concatenate([raw["rgb_linear"], raw["alpha"][..., None]], axis=-1).astype(np.float32)
    wr = warp.warp(rgba, "linear", fill=0.0)
    out["rgb_linear"], out["alpha"] = wr[..., :3], wr[..., 3]
    for key in ("object_index", "part_index", "material_index"):
        if key in raw:
            out[key] = warp.warp(raw[key], "nearest", fill=0)
    if "depth" in passes:
        dist = warp.warp(raw["cycles_depth"], "depth", fill=np.inf, depth_rel_tol=depth_rel_tol)
        rays = np.where(warp.valid[..., None], warp.rays, 0.0)
        out["depth"] = np.where(warp.valid, camera_z_from_ray_distance(dist, rays), np.inf).astype(np.float32)
        if ray_distance:
            out["ray_distance"] = dist.astype(np.float32)
    out["valid"] = warp.valid
    out["info"] = {"depth": _depth_info(ray_distance), "model": kb_model.to_dict(),
                   "render_camera": _model_dict(plan), "world_to_camera": np.asarray(world_to_camera, float).tolist(),
                   "blender": compat.version_string()}
    return _finish(out, keep_linear, t0, raw["timings"])


def render_camera(scene: bpy.types.Scene, world_to_camera: np.ndarray, model: CameraModel, *,
                  camera: bpy.types.Object | None = None, **kwargs: Any) -> dict[str, Any]:
    """Render ``model`` from ``world_to_camera``: pinhole natively, any fisheye via :func:`render_kannala_brandt`."""
    if isinstance(model, Pinhole):
        kwargs.pop("supersample", None)
        kwargs.pop("scale_filter", None)
        kwargs.pop("depth_rel_tol", None)
        if camera is None:
            camera = new_camera(scene, "PoseSynthPinhole")
        return render_passes(scene, camera, model, world_to_camera, **kwargs)
    if isinstance(model, (KannalaBrandt, Equidistant)):
        return render_kannala_brandt(scene, world_to_camera, model, camera=camera, **kwargs)
    raise TypeError(f"render_camera: unsupported camera model {type(model).__name__}")

__all__ = [
    "render_camera",
    "render_kannala_brandt",
    "render_passes",
]
