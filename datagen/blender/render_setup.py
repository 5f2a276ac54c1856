"""Cycles settings and cameras: passes, denoiser, Blender cameras configured from an OpenCV camera model."""

from __future__ import annotations

import warnings
from contextlib import suppress
from dataclasses import dataclass, field
from typing import Any

import bpy
import numpy as np
from mathutils import Matrix

from datagen.blender import compat
from datagen.core.cameras import CameraModel, Pinhole
from datagen.core.geometry import blender_camera_matrix_world
from datagen.render.blender_pinhole import blender_pinhole_params
from datagen.render.warp import EquidistantRender, is_native_equidistant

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


# =========================================================================== render device


class RenderDeviceError(ValueError):
    """``render.device = "gpu"`` (or a named backend) and Cycles finds no such GPU."""


@dataclass(frozen=True)
class RenderDevice:
    """Where Cycles renders: ``device`` "CPU" or "GPU", the GPU ``backend`` and device names."""

    device: str = "CPU"
    backend: str | None = None
    names: tuple[str, ...] = field(default_factory=tuple)
    requested: str = "cpu"

    def describe(self) -> str:
        """One line for the progress output, e.g. ``GPU (OPTIX: NVIDIA H100)`` or ``CPU``."""
        if self.device == "GPU":
            return f"GPU ({self.backend}: {', '.join(self.names)})"
        return "CPU (auto: Cycles found no GPU)" if self.requested == "auto" else "CPU"

    def to_dict(self) -> dict[str, Any]:
        """The manifest's record of it."""
        return {"device": self.device, "backend": self.backend, "names": list(self.names),
                "requested": self.requested}


def resolve_device(requested: str = "auto", backend: str = "") -> RenderDevice:
    """Pick the render device: ``"cpu"``, ``"gpu"`` (RenderDeviceError without one) or ``"auto"``.

    ``backend`` restricts the GPU search to one of :data:`datagen.blender.compat.GPU_BACKENDS`
    ("" = any, tried in that order). Probing costs a fraction of a second: do it once per worker.
    """
    requested = requested.lower()
    if requested not in ("auto", "cpu", "gpu"):
        raise ValueError(f"render.device must be auto, cpu or gpu, got {requested!r}")
    backend = backend.upper()
    if backend and backend not in compat.GPU_BACKENDS:
        raise ValueError(f"render.gpu_backend must be one of {', '.join(compat.GPU_BACKENDS)} or empty, "
                         f"got {backend!r}")
    if requested == "cpu":
        return RenderDevice(requested="cpu")
    found, names = compat.cycles_gpu_devices((backend,) if backend else compat.GPU_BACKENDS)
    if found is None:
        if requested == "gpu":
            which = backend or "/".join(compat.GPU_BACKENDS)
            raise RenderDeviceError(f"render.device = \"gpu\": Cycles in Blender {compat.version_string()} "
                                    f"finds no {which} GPU on this machine (use \"auto\" or \"cpu\")")
        return RenderDevice(requested="auto")
    return RenderDevice("GPU", found, tuple(names), requested)


# =========================================================================== scene and camera setup


def denoiser_available() -> bool:
    """Whether this Cycles was built with OpenImageDenoise (Debian's Blender 3.4 is not)."""
    try:
        import _cycles  # Cycles' own module; its UI reads the same flag
    except ImportError:  # pragma: no cover - Cycles is in every Blender we support
        return False
    return bool(getattr(_cycles, "with_openimagedenoise", False))


def _set_denoiser(cyc: Any, denoise: bool, prefilter: str, quality: str) -> bool:
    """OIDN on or off with its prefilter and quality; returns whether it is on (not without OIDN)."""
    if denoise and not denoiser_available():
        warnings.warn(f"Blender {compat.version_string()}: Cycles was built without OpenImageDenoise; "
                      "rendering without denoising", RuntimeWarning, stacklevel=3)
        denoise = False
    cyc.use_denoising = bool(denoise)
    if denoise and hasattr(cyc, "denoiser"):
        cyc.denoiser = "OPENIMAGEDENOISE"
    if prefilter not in ("ACCURATE", "FAST", "NONE"):
        raise ValueError(f"setup_cycles: denoise_prefilter={prefilter!r} must be ACCURATE, FAST or NONE")
    cyc.denoising_prefilter = prefilter
    if quality not in ("HIGH", "BALANCED", "FAST"):
        raise ValueError(f"setup_cycles: denoise_quality={quality!r} must be HIGH, BALANCED or FAST")
    if hasattr(cyc, "denoising_quality"):
        cyc.denoising_quality = quality
    return bool(denoise)


def setup_cycles(scene: bpy.types.Scene, samples: int = 16, denoise: bool = False, seed: int = 0,
                 film_transparent: bool = False, tile_size: int | None = None, threads: int | None = None,
                 adaptive_sampling: bool = False, filter_width: float = 1.5, max_bounces: int | None = None,
                 persistent_data: bool = False, denoise_prefilter: str = "ACCURATE",
                 light_tree: bool | None = None, device: RenderDevice | None = None,
                 denoise_quality: str = "HIGH") -> dict[str, Any]:
    """Make ``scene`` render with Cycles (on the CPU unless ``device`` says otherwise); returns the settings.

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
        denoise_prefilter: OIDN's prefilter of its albedo and normal guides: ``"ACCURATE"``
            (Blender's default), ``"FAST"`` (measured ~0.8 s less per 256² image, ~0.7 dB) or ``"NONE"``.
        light_tree: Cycles' light tree (Blender 3.5+; ignored before); None leaves the scene's
            value. Off is ~0.15 s faster per render with the few point lights of a dataset scene.
        device: from :func:`resolve_device` (None: the CPU).
        denoise_quality: OIDN's ``"HIGH"`` (default), ``"BALANCED"`` or ``"FAST"`` (Blender 4.1+;
            ignored before): FAST measured ~0.06 s less per 256² image for ~0.1 dB.
    """
    scene.render.engine = "CYCLES"
    cyc = scene.cycles
    device = device or RenderDevice()
    if device.device == "GPU":
        compat.use_cycles_gpu(scene, str(device.backend))
    else:
        cyc.device = "CPU"
    cyc.samples = int(samples)
    denoise = _set_denoiser(cyc, denoise, denoise_prefilter, denoise_quality)
    if light_tree is not None and hasattr(cyc, "use_light_tree"):
        cyc.use_light_tree = bool(light_tree)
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
    return {"engine": "CYCLES", "device": device.device, "gpu_backend": device.backend, "samples": int(samples),
            "denoise": bool(denoise),
            "seed": int(seed), "film_transparent": bool(film_transparent), "filter_width": float(filter_width),
            "adaptive_sampling": bool(adaptive_sampling), "threads": threads, "tile_size": tile_size,
            "max_bounces": int(cyc.max_bounces), "persistent_data": bool(persistent_data),
            "denoise_prefilter": denoise_prefilter, "denoise_quality": denoise_quality,
            "light_tree": bool(getattr(cyc, "use_light_tree", False))}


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

__all__ = [
    "ALL_PASSES",
    "DEFAULT_PASSES",
    "RenderDevice",
    "RenderDeviceError",
    "configure_camera",
    "denoiser_available",
    "native_camera",
    "new_camera",
    "resolve_device",
    "setup_cycles",
]
