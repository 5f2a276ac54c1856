"""Render exact pinhole and Kannala-Brandt fisheye images and label passes with Cycles on the CPU, headless.

Works on Blender 3.4 (Debian binary), 4.2 and 5.0 (bpy wheels); see docs/rendering.md.

Frames and units (DESIGN.md): world = Blender world (metres, Z up); every camera is
given as an OpenCV ``world_to_camera`` 4x4 (x right, y down, z forward) and a camera
model from :mod:`datagen.cameras`; pixels in the OpenCV convention.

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
  ``persons``); body parts come from a second 1-sample render with a view-layer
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
                   "label_render_s": of the parts render, "overhead_s": everything else
                   (setup, EXR write/read, warps), "total_s"}
``info``           {"depth": definition, "model": the labelled camera (spec dict), "render_camera":
                   what Cycles rendered, "world_to_camera": 4x4 list, "blender": version string}
"""

from __future__ import annotations

import tempfile
import time
import warnings
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

import bpy
import numpy as np
from mathutils import Matrix

from datagen.blender import compat
from datagen.core.cameras import CameraModel, Equidistant, KannalaBrandt, Pinhole
from datagen.core.geometry import blender_camera_matrix_world, world_to_camera_from_blender
from datagen.render.blender_pinhole import blender_pinhole_params
from datagen.render.conversions import camera_z_from_ray_distance, linear_to_srgb8, ray_distance_from_camera_z
from datagen.render.warp import EquidistantRender, is_native_equidistant, make_warp, pixel_grid, plan_equidistant

#: Passes :func:`render_passes` can produce besides rgb/alpha/valid.
ALL_PASSES = ("rgb", "depth", "mask", "parts", "material")
DEFAULT_PASSES = ("rgb", "depth", "mask", "parts")
#: Cycles writes this depth where a ray hits nothing.
CYCLES_BACKGROUND_DEPTH = 1.0e10
#: Name of the override material of the parts render.
LABEL_MATERIAL = "PoseSynth_part_labels"
#: Names of the Render Layers node's outputs, per pass, across versions (feature-detected).
_SOCKETS = {
    "rgb": ("Image",),
    "alpha": ("Alpha",),
    "depth": ("Depth",),
    "object_index": ("IndexOB", "Object Index"),
    "material_index": ("IndexMA", "Material Index"),
}


# =========================================================================== scene and camera setup


def denoiser_available() -> bool:
    """Whether this Cycles was built with OpenImageDenoise (Debian's Blender 3.4 is not)."""
    try:
        import _cycles  # Cycles' own module; its UI reads the same flag
    except ImportError:  # pragma: no cover - Cycles is in every Blender we support
        return False
    return bool(getattr(_cycles, "with_openimagedenoise", False))


def setup_cycles(scene: bpy.types.Scene, samples: int = 16, denoise: bool = False, seed: int = 0,
                 film_transparent: bool = False, tile_size: int | None = None, threads: int | None = None,
                 adaptive_sampling: bool = False, filter_width: float = 1.5, max_bounces: int | None = None,
                 persistent_data: bool = False) -> dict[str, Any]:
    """Make ``scene`` render with Cycles on the CPU; returns the effective settings.

    Args:
        samples: samples per pixel.
        denoise: OpenImageDenoise on the Combined pass (data passes are never denoised). Where
            Cycles has no OIDN (Debian's 3.4 build), a RuntimeWarning is issued and denoising
            stays off (the returned ``denoise`` says so): a render without it beats no render.
        seed: Cycles' noise seed (not animated).
        film_transparent: background alpha 0 (rgb is then premultiplied over black).
        tile_size: render tile edge (pixels); None leaves Blender's default.
        threads: fixed number of render threads; None = all cores.
        adaptive_sampling: Cycles' adaptive sampling (off: every pixel gets ``samples``).
        filter_width: Blackman-Harris pixel filter width (pixels). It only shapes the
            anti-aliasing of rgb; data passes are sampled at pixel centres whatever it is.
        max_bounces: total light bounces; None leaves the scene's value.
        persistent_data: keep synced scene data between renders (faster repeated renders of
            a scene that changes little; uses more memory).
    """
    scene.render.engine = "CYCLES"
    cyc = scene.cycles
    cyc.device = "CPU"
    cyc.samples = int(samples)
    if denoise and not denoiser_available():
        warnings.warn(f"Blender {compat.version_string()}: Cycles was built without OpenImageDenoise; "
                      "rendering without denoising", RuntimeWarning, stacklevel=2)
        denoise = False
    cyc.use_denoising = bool(denoise)
    if denoise and hasattr(cyc, "denoiser"):
        cyc.denoiser = "OPENIMAGEDENOISE"
    cyc.seed = int(seed)
    cyc.use_animated_seed = False
    cyc.use_adaptive_sampling = bool(adaptive_sampling)
    cyc.pixel_filter_type = "BLACKMAN_HARRIS"
    cyc.filter_width = float(filter_width)
    if max_bounces is not None:
        cyc.max_bounces = int(max_bounces)
    if tile_size is not None and hasattr(cyc, "tile_size"):
        cyc.use_auto_tile = True
        cyc.tile_size = int(tile_size)
    if threads is None:
        scene.render.threads_mode = "AUTO"
    else:
        scene.render.threads_mode = "FIXED"
        scene.render.threads = int(threads)
    scene.render.film_transparent = bool(film_transparent)
    scene.render.resolution_percentage = 100
    scene.render.use_persistent_data = bool(persistent_data)
    with suppress(TypeError):  # so that Blender's own previews match our sRGB conversion
        scene.view_settings.view_transform = "Standard"
        scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    return {"engine": "CYCLES", "device": "CPU", "samples": int(samples), "denoise": bool(denoise),
            "seed": int(seed), "film_transparent": bool(film_transparent), "filter_width": float(filter_width),
            "adaptive_sampling": bool(adaptive_sampling), "threads": threads, "tile_size": tile_size,
            "max_bounces": int(cyc.max_bounces), "persistent_data": bool(persistent_data)}


def new_camera(scene: bpy.types.Scene, name: str = "PoseSynthCamera", clip_start: float = 0.01,
               clip_end: float = 1000.0) -> bpy.types.Object:
    """A new camera object linked to ``scene``'s master collection and made the scene camera.

    ``clip_start`` / ``clip_end``: clipping distances (metres; Blender's default start of 0.1 m
    would cut a hand held close to an egocentric camera).
    """
    cam = bpy.data.objects.new(name, bpy.data.cameras.new(name))
    cam.data.clip_start = float(clip_start)
    cam.data.clip_end = float(clip_end)
    scene.collection.objects.link(cam)
    scene.camera = cam
    return cam


def native_camera(model: CameraModel | EquidistantRender) -> Pinhole | EquidistantRender:
    """``model`` as something Blender renders exactly, or ValueError (use :func:`render_kannala_brandt`)."""
    if isinstance(model, (Pinhole, EquidistantRender)):
        return model
    if is_native_equidistant(model):
        return EquidistantRender(int(model.width), float(model.fov_deg))
    raise ValueError(f"{model.model}: Blender cannot render this camera exactly; use render_kannala_brandt "
                     "(an equidistant render resampled to the model)")


def configure_camera(scene: bpy.types.Scene, camera: bpy.types.Object, model: CameraModel | EquidistantRender,
                     world_to_camera: np.ndarray | None = None) -> Pinhole | EquidistantRender:
    """Set ``camera`` (and the scene's resolution and pixel aspect) to render ``model`` exactly.

    Args:
        camera: a camera object; it becomes ``scene.camera``.
        model: a :class:`Pinhole` with width/height, an :class:`EquidistantRender`, or an
            :class:`Equidistant` that is exactly one (square, centred, f = (W/2)/(fov/2)).
        world_to_camera: OpenCV 4x4; sets ``camera.matrix_world`` (None keeps the pose).

    Returns:
        The native camera (the Pinhole, or the EquidistantRender).
    """
    native = native_camera(model)
    cam = camera.data
    render = scene.render
    if isinstance(native, Pinhole):
        p = blender_pinhole_params(native)
        cam.type = "PERSP"
        cam.lens_unit = "MILLIMETERS"
        cam.sensor_fit = p.sensor_fit
        cam.sensor_width = p.sensor_width_mm
        cam.lens = p.lens_mm
        cam.shift_x, cam.shift_y = p.shift_x, p.shift_y
        render.resolution_x, render.resolution_y = p.width, p.height
        render.pixel_aspect_x, render.pixel_aspect_y = p.pixel_aspect_x, p.pixel_aspect_y
    else:
        compat.set_panorama(cam, "FISHEYE_EQUIDISTANT", fisheye_fov=native.fov)
        cam.shift_x = cam.shift_y = 0.0  # the panorama view plane honours shifts: keep it centred
        render.resolution_x = render.resolution_y = native.size
        render.pixel_aspect_x = render.pixel_aspect_y = 1.0
    render.resolution_percentage = 100
    if world_to_camera is not None:
        camera.matrix_world = Matrix(blender_camera_matrix_world(np.asarray(world_to_camera, float)).tolist())
    scene.camera = camera
    return native


# =========================================================================== pass output and input


def read_exr(path: str | Path) -> np.ndarray:
    """(H, W, 4) float32 pixels of an EXR, top row first, exactly as stored (Blender's loader).

    Single-channel files come back with the value in R, G and B and alpha 1.
    """
    img = bpy.data.images.load(str(path), check_existing=False)
    try:
        img.colorspace_settings.is_data = True
        w, h = img.size
        buf = np.empty(w * h * img.channels, dtype=np.float32)
        img.pixels.foreach_get(buf)
        arr = buf.reshape(h, w, img.channels)[::-1]
        if img.channels < 4:
            arr = np.concatenate([arr, np.ones((h, w, 4 - img.channels), np.float32)], axis=-1)
        return np.ascontiguousarray(arr)
    finally:
        bpy.data.images.remove(img)


def _socket(node: bpy.types.Node, key: str) -> bpy.types.NodeSocket:
    for name in _SOCKETS[key]:
        sock = node.outputs.get(name)
        if sock is not None:
            return sock
    raise KeyError(f"Render Layers node has none of {_SOCKETS[key]} (pass {key!r} not enabled?)")


def _add_file_input(node: bpy.types.Node, name: str, is_colour: bool) -> bpy.types.NodeSocket:
    """Add an input to a File Output node (file_slots before 5.0, file_output_items from 5.0)."""
    if hasattr(node, "file_output_items"):
        node.file_output_items.new("RGBA" if is_colour else "FLOAT", name)
        return node.inputs[name]
    node.file_slots.new(name)
    return node.inputs[-1]


@contextmanager
def _compositor(scene: bpy.types.Scene) -> Iterator[Any]:
    """The scene's compositor tree, enabled for the duration; afterwards the previous state.

    Before 5.0 ``scene.use_nodes`` is restored (the tree Blender created with its default nodes
    stays, unused); from 5.0 a node group created here is unassigned and removed again.
    """
    group_api = hasattr(scene, "compositing_node_group")
    prev_group = scene.compositing_node_group if group_api else None
    prev_use_nodes = None if group_api else scene.use_nodes
    prev_use_compositing = scene.render.use_compositing
    tree = compat.compositor_tree(scene, create=True)
    scene.render.use_compositing = True
    try:
        yield tree
    finally:
        scene.render.use_compositing = prev_use_compositing
        if group_api:
            if prev_group is None and scene.compositing_node_group is not None:
                created = scene.compositing_node_group
                scene.compositing_node_group = None
                if created.users == 0:
                    bpy.data.node_groups.remove(created)
        elif prev_use_nodes is not None:
            scene.use_nodes = prev_use_nodes


@contextmanager
def _pass_files(scene: bpy.types.Scene, view_layer: bpy.types.ViewLayer, directory: str,
                keys: Sequence[str]) -> Iterator[None]:
    """While active, every render writes ``keys`` (see ``_SOCKETS``) as float32 single-layer EXRs.

    A Render Layers node feeds a File Output node (added to the scene's compositor and removed
    afterwards, with the view layer's pass flags restored); files are ``directory/ps_KEY_[frame].exr``
    (before 5.0 Blender appends the frame number), read by :func:`_collect`.
    """
    flags = {"depth": "use_pass_z", "object_index": "use_pass_object_index",
             "material_index": "use_pass_material_index"}
    prev = {f: getattr(view_layer, f) for f in flags.values()}
    for key, flag in flags.items():
        if key in keys:
            setattr(view_layer, flag, True)
    with _compositor(scene) as tree:
        rl = tree.nodes.new("CompositorNodeRLayers")
        fo = tree.nodes.new("CompositorNodeOutputFile")
        try:
            rl.scene = scene
            rl.layer = view_layer.name
            compat.set_image_format(fo.format, "OPEN_EXR", color_depth="32", color_mode="RGBA", exr_codec="NONE")
            if hasattr(fo, "file_output_items"):
                fo.directory = directory
                fo.file_name = ""
                fo.file_output_items.clear()
            else:
                fo.base_path = directory
                fo.file_slots.clear()
            for key in keys:
                sock = _add_file_input(fo, f"ps_{key}_", key == "rgb")
                tree.links.new(_socket(rl, key), sock)
            yield
        finally:
            tree.nodes.remove(fo)
            tree.nodes.remove(rl)
            for flag, value in prev.items():
                setattr(view_layer, flag, value)


def _collect(directory: str, keys: Sequence[str]) -> dict[str, np.ndarray]:
    """Read and delete the EXRs the File Output node wrote (``ps_KEY_[frame].exr``)."""
    out = {}
    for key in keys:
        files = sorted(Path(directory).glob(f"ps_{key}_*.exr"))
        if len(files) != 1:
            raise RuntimeError(f"render: expected one EXR for pass {key!r} in {directory}, found "
                               f"{[f.name for f in files]} (compositor File Output did not run?)")
        out[key] = read_exr(files[0])
        files[0].unlink()
    return out


def _render(scene: bpy.types.Scene) -> float:
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=False, scene=scene.name)
    return time.perf_counter() - t0


# =========================================================================== person indices and part labels


def _mesh_objects(obj: bpy.types.Object) -> list[bpy.types.Object]:
    """The renderable objects of a person: the object itself and all its descendants."""
    out = [obj] if obj.type in {"MESH", "CURVE", "SURFACE", "META", "FONT", "CURVES"} else []
    for child in obj.children:
        out += _mesh_objects(child)
    return out


@contextmanager
def _person_indices(scene: bpy.types.Scene, persons: Sequence[bpy.types.Object] | None) -> Iterator[None]:
    """With ``persons``: person k (1-based) and its descendants get pass_index k, every other object 0."""
    if persons is None:
        yield
        return
    prev = {o.name: o.pass_index for o in scene.objects}
    try:
        for o in scene.objects:
            o.pass_index = 0
        for k, person in enumerate(persons, start=1):
            for o in _mesh_objects(person):
                o.pass_index = k
        yield
    finally:
        for o in scene.objects:
            if o.name in prev:
                o.pass_index = prev[o.name]


def _label_material(part_attribute: str) -> bpy.types.Material:
    """Emission-only material: colour = (attribute ``part_attribute``, object pass index, 0), strength 1."""
    mat = bpy.data.materials.new(LABEL_MATERIAL)  # always a fresh one (removed after the render)
    compat.ensure_material_nodes(mat)
    nt = mat.node_tree
    nt.nodes.clear()
    attr = nt.nodes.new("ShaderNodeAttribute")
    attr.attribute_type = "GEOMETRY"
    attr.attribute_name = part_attribute
    info = nt.nodes.new("ShaderNodeObjectInfo")
    comb = nt.nodes.new("ShaderNodeCombineXYZ")
    emit = nt.nodes.new("ShaderNodeEmission")
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(attr.outputs["Fac"], comb.inputs[0])
    nt.links.new(info.outputs["Object Index"], comb.inputs[1])
    nt.links.new(comb.outputs[0], emit.inputs["Color"])
    emit.inputs["Strength"].default_value = 1.0
    nt.links.new(emit.outputs[0], out.inputs["Surface"])
    return mat


@contextmanager
def _label_render_settings(scene: bpy.types.Scene, view_layer: bpy.types.ViewLayer,
                           part_attribute: str) -> Iterator[None]:
    """1 sample, no denoising, transparent film, no bounces, every surface emitting its labels."""
    cyc, render = scene.cycles, scene.render
    saved = {"samples": cyc.samples, "use_denoising": cyc.use_denoising, "max_bounces": cyc.max_bounces,
             "use_adaptive_sampling": cyc.use_adaptive_sampling}
    prev_film, prev_override = render.film_transparent, view_layer.material_override
    mat = _label_material(part_attribute)
    try:
        cyc.samples, cyc.use_denoising, cyc.max_bounces, cyc.use_adaptive_sampling = 1, False, 0, False
        render.film_transparent = True
        view_layer.material_override = mat
        yield
    finally:
        for k, v in saved.items():
            setattr(cyc, k, v)
        render.film_transparent = prev_film
        view_layer.material_override = prev_override
        bpy.data.materials.remove(mat)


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
    if "material" in passes:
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
        if "parts" in passes:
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
    "ALL_PASSES",
    "DEFAULT_PASSES",
    "configure_camera",
    "denoiser_available",
    "native_camera",
    "new_camera",
    "read_exr",
    "render_camera",
    "render_kannala_brandt",
    "render_passes",
    "setup_cycles",
]
