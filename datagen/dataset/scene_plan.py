"""Per-sample draws of the scene randomisers (bpy-free): the world (HDRI, procedural, backplate) and occluders.

Called by :func:`datagen.dataset.sampling.plan_sample` with generators of their own streams of the
sample seed (``default_rng([seed, 4])`` for the world, ``[seed, 8]`` for the occluders), so that
every other draw of a plan is the same with or without them. Config keys: ``[world]`` and
``[occluders]`` (:mod:`datagen.dataset.config`, docs/dataset.md "Worlds and occluders").

World kinds (``plan["world"]["kind"]``):

* ``procedural``: today's look, a noise texture in random colours seen and lighting (``background``).
* ``hdri``: an equirectangular HDRI lights the body and is seen behind it.
* ``hdri_procedural``: the HDRI lights the body; camera rays see the procedural background.
* ``backplate``: a photo of ``background.images_dir`` behind the body (external rigs only), the
  HDRI lighting it; the render is composited over the photo (:mod:`datagen.render.backplate`).

Occluders are placed in the camera frame at render time (:func:`occluder_placement`): the plan stores
their shapes, sizes, the fraction ``along`` of the camera-to-pelvis depth they sit at, a lateral offset
(OpenCV camera frame, metres), a yaw and a colour.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

#: The eight CC0 HDRIs every Blender ships in ``datafiles/studiolights/world`` (3.4, 4.2 and 5.0), by name.
BUNDLED_HDRIS = ("city", "courtyard", "forest", "interior", "night", "studio", "sunrise", "sunset")
WORLD_KINDS = ("procedural", "hdri", "hdri_procedural", "backplate")
OCCLUDER_SHAPES = ("box", "cylinder", "sphere")
HDRI_SUFFIXES = (".exr", ".hdr")
PHOTO_SUFFIXES = (".jpg", ".jpeg", ".png")

#: Occluders keep at least this camera-z clearance to the camera centre and in front of the pelvis (metres).
OCCLUDER_CAMERA_CLEARANCE_M = 0.3
OCCLUDER_BODY_CLEARANCE_M = 0.35


class ScenePlanError(ValueError):
    """A scene randomiser cannot be planned (e.g. an empty HDRI folder); the message says why."""


def _files(folder: str, suffixes: tuple[str, ...]) -> list[str]:
    return sorted(str(p) for p in Path(folder).expanduser().glob("*") if p.suffix.lower() in suffixes)


def list_hdris(hdri_dirs: list[str]) -> list[str]:
    """The HDRIs to draw from: the ``.exr``/``.hdr`` files of ``hdri_dirs`` (absolute paths, sorted), or, for
    ``[]``, the names of Blender's bundled ones (:data:`BUNDLED_HDRIS`, resolved inside Blender)."""
    if not hdri_dirs:
        return list(BUNDLED_HDRIS)
    files = sorted(f for d in hdri_dirs for f in _files(d, HDRI_SUFFIXES))
    if not files:
        raise ScenePlanError(f"world.hdri_dirs {hdri_dirs!r} hold no .exr/.hdr images")
    return files


def list_photos(images_dir: str) -> list[str]:
    """The backplate photos of ``background.images_dir`` (.jpg/.jpeg/.png, absolute paths, sorted)."""
    photos = _files(images_dir, PHOTO_SUFFIXES)
    if not photos:
        raise ScenePlanError(f"background.images_dir {images_dir!r} holds no .jpg/.png images")
    return photos


def world_weights(world_cfg: dict[str, Any], rig: str, images_dir: str) -> dict[str, float]:
    """``world.kinds`` as normalised weights; ``backplate`` is dropped for egocentric rigs and when there is no
    ``background.images_dir`` (nothing left: procedural only)."""
    weights = {k: float(v) for k, v in world_cfg["kinds"].items() if float(v) > 0}
    if rig != "external" or not images_dir:
        weights.pop("backplate", None)
    total = sum(weights.values())
    return {k: v / total for k, v in weights.items()} if total > 0 else {"procedural": 1.0}


def plan_world(cfg: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """The world of one sample: ``{"kind", "hdri": {"name", "rotation", "strength"} | None, "backplate":
    {"image", "crop"} | None, "light_scale"}`` (rotation in radians about world Z; ``crop``: where the
    photo's cover-fit crop sits, fractions in [0, 1] of the slack in x and y; ``light_scale``: factor on
    the point lights' power, ``world.hdri_light_scale`` where an HDRI lights, else 1)."""
    w, rig, images_dir = cfg["world"], cfg["camera"]["rig"], cfg["background"]["images_dir"]
    weights = world_weights(w, rig, images_dir)
    kinds = sorted(weights)  # a fixed order whatever the TOML's
    kind = kinds[int(rng.choice(len(kinds), p=[weights[k] for k in kinds]))]
    hdri = None
    if kind != "procedural":
        names = list_hdris(list(w["hdri_dirs"]))
        hdri = {"name": names[int(rng.integers(len(names)))],
                "rotation": math.radians(float(rng.uniform(*w["hdri_rotation_deg"]))),
                "strength": float(rng.uniform(*w["hdri_strength"]))}
    backplate = None
    if kind == "backplate":
        photos = list_photos(images_dir)
        backplate = {"image": photos[int(rng.integers(len(photos)))], "crop": rng.uniform(0, 1, 2).tolist()}
    light_scale = 1.0 if kind == "procedural" else float(w["hdri_light_scale"])
    return {"kind": kind, "hdri": hdri, "backplate": backplate, "light_scale": light_scale}


def plan_occluders(cfg: dict[str, Any], rng: np.random.Generator) -> list[dict[str, Any]]:
    """The occluders of one sample (external rigs only; none with probability 1 - ``occluders.p``).

    Each: ``shape`` (box | cylinder | sphere), ``size_m`` (box edges x, y, z; cylinder diameter, diameter,
    height; sphere diameter x 3), ``along`` (fraction of the pelvis's camera z at which the centre sits),
    ``offset_m`` (x right, y down in the OpenCV camera frame, from the camera-pelvis line), ``yaw`` (radians
    about world Z), ``colour`` (linear RGB) and ``roughness``."""
    o = cfg["occluders"]
    if cfg["camera"]["rig"] != "external" or rng.uniform() >= float(o["p"]):
        return []
    out = []
    for _ in range(int(rng.integers(o["count"][0], o["count"][1] + 1))):
        shape = o["shapes"][int(rng.integers(len(o["shapes"])))]
        size = rng.uniform(*o["size_m"], 3)
        if shape == "cylinder":
            size[1] = size[0]
        elif shape == "sphere":
            size[:] = size[0]
        out.append({"shape": shape, "size_m": size.tolist(), "along": float(rng.uniform(*o["along"])),
                    "offset_m": [float(rng.uniform(-1, 1) * o["offset_m"][0]),
                                 float(rng.uniform(-1, 1) * o["offset_m"][1])],
                    "yaw": float(rng.uniform(0, 2 * math.pi)),
                    "colour": [float(c) for c in rng.uniform(0.03, 0.8, 3)],
                    "roughness": float(rng.uniform(0.3, 0.9))})
    return out


def occluder_placement(occluder: dict[str, Any], pelvis_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Centre (OpenCV camera frame, metres) and size (metres) of a planned occluder for a pelvis at
    ``pelvis_cam`` (camera frame); scaled down so that its bounding sphere keeps
    :data:`OCCLUDER_CAMERA_CLEARANCE_M` to the camera and :data:`OCCLUDER_BODY_CLEARANCE_M` to the pelvis
    (in camera z); None when no size fits (the pelvis too near the camera)."""
    P = np.asarray(pelvis_cam, dtype=np.float64)
    centre = float(occluder["along"]) * P
    centre[:2] += np.asarray(occluder["offset_m"], dtype=np.float64)
    size = np.asarray(occluder["size_m"], dtype=np.float64)
    radius = 0.5 * float(np.linalg.norm(size))
    room = min(centre[2] - OCCLUDER_CAMERA_CLEARANCE_M, P[2] - OCCLUDER_BODY_CLEARANCE_M - centre[2])
    if room < 0.05:
        return None
    return centre, size * min(1.0, room / radius)
