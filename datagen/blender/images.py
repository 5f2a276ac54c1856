"""Texture images kept in memory for repeated renders (skins, clothes, HDRIs).

Blender frees the pixel buffers of a file-backed image after every render, so each render call
decodes every PNG/EXR texture of the scene again (measured: ~0.1 s per external_pinhole sample for
a skin, a garment and an HDRI, docs/rendering.md "Dataset throughput"). :func:`resident_image`
decodes a file once per process with Blender's own reader (same colour space, alpha and bit depth
handling as ``bpy.data.images.load``) and copies its pixels into an in-memory image that no render
frees: the rendered pixels are the same, without the decode.

The in-memory image is not a file: a .blend saved with it keeps the pixels only if it is packed
(``image.pack()``). The dataset stage never saves its scene; the add-on's own scenes do not use it.
"""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

#: Custom property on a resident image: the resolved path of the file it was made from.
SOURCE_KEY = "posesynth_source"


def resident_image(path: str | Path) -> bpy.types.Image:
    """The image of ``path`` as an in-memory image with a fake user, made once per process.

    Pixels are identical to ``bpy.data.images.load(path)`` (Blender decodes the file; byte images
    stay byte images, float images float), as are the colour space and alpha mode; the image's name
    is the file name and ``filepath`` the file's (informative: the image is not reloaded from it).
    Raises FileNotFoundError naming the file when it does not exist or Blender cannot read it.
    """
    source = Path(path).resolve()
    key = str(source)
    for img in bpy.data.images:
        if img.get(SOURCE_KEY) == key and img.has_data:
            return img
    if not source.is_file():
        raise FileNotFoundError(f"texture {source}: no such file")
    try:
        loaded = bpy.data.images.load(key, check_existing=False)
    except RuntimeError as exc:
        raise FileNotFoundError(f"texture {source}: Blender cannot read it ({exc})") from exc
    try:
        w, h = (int(v) for v in loaded.size)
        if w == 0 or h == 0:
            raise FileNotFoundError(f"texture {source}: Blender read an empty image")
        pixels = np.empty(w * h * 4, dtype=np.float32)
        loaded.pixels.foreach_get(pixels)
        img = bpy.data.images.new(source.name, w, h, alpha=True, float_buffer=bool(loaded.is_float))
        img.colorspace_settings.name = loaded.colorspace_settings.name
        img.alpha_mode = loaded.alpha_mode
        img.pixels.foreach_set(pixels)
        img.update()
    finally:
        bpy.data.images.remove(loaded)
    img[SOURCE_KEY] = key
    img.filepath_raw = key  # where the pixels came from (the image stays GENERATED: nothing reloads it)
    img.use_fake_user = True
    return img


__all__ = ["SOURCE_KEY", "resident_image"]
