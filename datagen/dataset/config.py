"""Dataset configuration: TOML presets, defaults, validation (bpy-free).

A config is a TOML file with the sections below; every key is optional and falls back to
the default given here. Unknown sections or keys are errors that name the key and list
the valid ones. Angles are in degrees in the file (converted to radians where used),
lengths in metres, ranges are ``[low, high]`` (uniform).

Presets live in ``datagen/dataset/presets/NAME.toml``; ``--config NAME`` finds them by name.
"""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any

from datagen.dataset.sensor_config import SENSOR_DEFAULTS, check_sensor
from datagen.dataset.sequences import SEQUENCE_DEFAULTS, check_sequence

PRESET_DIR = Path(__file__).resolve().parent / "presets"


class ConfigError(ValueError):
    """A config file is invalid; the message names the file and the key."""


#: ``render.supersample`` when the config does not set it: generated fisheyes, and calibrations
#: (rendered at their own size; see docs/rendering.md, "Calibrations at their own size").
DEFAULT_SUPERSAMPLE = 1.5
CALIBRATION_SUPERSAMPLE = 1.2

#: Every section and key with its default value.
DEFAULTS: dict[str, dict[str, Any]] = {
    "render": {
        "width": 256,                 # pixels
        "height": 256,
        "samples": 16,                # Cycles samples per pixel
        "denoise": True,
        "supersample": None,          # fisheye: equidistant render size / target size; default 1.5, calibrations 1.2
        "depth_ray_distance": False,  # also write ray distance next to camera z
        "device": "auto",             # auto (a GPU when Cycles finds one, else the CPU) | cpu | gpu
        "gpu_backend": "",            # OPTIX | CUDA | HIP | ONEAPI | METAL; "" = the first one found
    },
    "camera": {
        "rig": "external",            # external | egocentric
        "model": "pinhole",           # pinhole | kannala_brandt | equidistant | calibration
        "hfov_deg": [40.0, 65.0],     # pinhole horizontal field of view range
        "fov_deg": 190.0,             # fisheye field of view (full angle)
        "f_scale": [0.9, 1.1],        # fisheye focal length around the equidistant one
        "principal_jitter": 0.03,     # fisheye principal point shift, fraction of the image size
        "k1": [-0.06, 0.06],
        "k2": [-0.01, 0.01],
        "calibration": "",            # model = "calibration": a calibration file (data dir relative or absolute)
        "calibration_camera": "cam0",
        "calibration_size": "native",  # native: the calibration's own image size | render: scaled to render.width
        "calibration_fov_deg": 0.0,   # full angle the lens images; 0 = from calibration_mask, else the image corners
        "calibration_mask": "",       # valid-pixel mask of the calibrated image (PNG, data dir relative or absolute)
        "calibration_mask_valid": "black",  # black: dark pixels are imaged (OpenVINS, TUM-VI) | white
        "azimuth_deg": [0.0, 360.0],  # external: around the body; "views16" = the 16 views at 22.5 deg steps
        "elevation_deg": [-5.0, 25.0],
        "distance_m": [2.5, 4.5],     # external: from the pelvis; scaled to keep the body in view
        "roll_deg": [-5.0, 5.0],
        "target_jitter_m": 0.15,      # external: look-at point around the pelvis
        "mount_forward_m": 0.20,      # egocentric: camera ahead of the head joint (skull base)
        "mount_up_m": 0.10,           # egocentric: camera above the head joint
        "mount_pitch_deg": [55.0, 75.0],  # egocentric: downward tilt of the optical axis
        "mount_jitter_deg": 3.0,      # egocentric: random mount rotation (each axis)
        "mount_jitter_m": 0.01,       # egocentric: random mount shift (each axis)
    },
    "motion": {
        # globs, data dir relative or absolute (** = any subfolders): every shared BVH and AMC take
        "clips": ["mocap/cmu_bvh_mb/*.bvh", "mocap/cmu_asfamc/**/*.amc", "mocap/cmu_bvh_daz/*.bvh"],
        "exclude": [],                # globs to leave out
        "categories": [],             # only takes in these categories (datagen/mocap/categories.json); [] = all
        "balance": "take",            # draw uniformly over: take (a take in two formats counts once) | category | file
        "split": "all",               # all | train (no held-out take) | test (only them): dataset/held_out.json
        "frame_step": 4,              # candidate frames: every n-th
    },
    "body": {
        "kinds": ["mannequin", "makehuman"],  # mannequin | makehuman | quaternius | file (one of body.files)
        "height_m": [1.55, 1.95],     # standing height range (every body is scaled to it)
        "files": [],                  # kind "file": .glb/.gltf/.fbx/.blend characters (relative: the config's folder)
        "bone_map_dirs": [],          # extra bone-map folders searched first (relative: the config file's folder)
        # MakeHuman macro shape per sample (other bodies ignore it), ranges drawn uniformly (docs/bodies.md, "Shapes")
        "shape": {
            "enabled": True,              # false: the raw base mesh (label body.shape = null)
            "gender": [0.0, 1.0],         # 0 female .. 1 male
            "age_years": [18.0, 70.0],    # years on MakeHuman's age scale (1 .. 90)
            "muscle": [0.0, 1.0],         # 0 least .. 0.5 average .. 1 most
            "weight": [0.0, 1.0],         # 0 thinnest .. 0.5 average .. 1 heaviest
            "height": [0.0, 1.0],         # the body is then scaled to height_m: changes proportions, not stature
            "proportions": [0.0, 1.0],    # 0 uncommon .. 0.5 regular .. 1 ideal
            "ethnic": [1.0, 1.0, 1.0],    # Dirichlet concentrations of the african, asian, caucasian shares
        },
        # MakeHuman bodies only: "random" = one outfit and one pair of shoes drawn per sample, "none" (or [])
        # = no clothes, or a list of item names (bodies/makehuman/clothes/NAME) worn by every MakeHuman sample
        "clothes": "random",
        "unclothed_p": 0.1,           # clothes = "random": probability that a sample wears none
    },
    "lights": {
        "count": [1, 3],
        "power_w": [300.0, 1500.0],   # point-light power
        "distance_m": [3.0, 6.0],
        "colour_temperature_k": [3000.0, 7500.0],
        "ambient": [0.05, 0.4],       # world background strength
    },
    "background": {
        "images_dir": "",             # folder of backplate photos (.jpg/.png) for world kind "backplate" (relative:
                                      # the config file's folder)
        "floor": True,                # a textured floor plane under the body (never under a backplate)
    },
    "world": {                        # docs/dataset.md "Worlds and occluders"
        # weights of the world kinds drawn per sample: procedural (noise texture), hdri (seen and lighting),
        # hdri_procedural (HDRI lighting, noise seen), backplate (a photo of background.images_dir behind the
        # body, HDRI lighting; external rigs only, dropped without images_dir)
        "kinds": {"procedural": 1.0},
        "hdri_dirs": [],              # folders of equirectangular .exr/.hdr; [] = the eight Blender ships
        "hdri_rotation_deg": [0.0, 360.0],  # about world Z
        "hdri_strength": [0.5, 1.5],  # HDRI background strength
        "hdri_light_scale": 1.0,      # the point lights' power (lights.power_w) times this where an HDRI lights
    },
    "occluders": {                    # random objects between the camera and the body (external rigs only)
        "p": 0.0,                     # probability that a sample has any
        "count": [1, 2],
        "shapes": ["box", "cylinder", "sphere"],
        "size_m": [0.2, 1.0],         # edges / diameters / heights before fitting between camera and body
        "along": [0.35, 0.7],         # centre at this fraction of the pelvis's camera z
        "offset_m": [0.35, 0.5],      # [max |x|, max |y|] camera-frame offset from the camera-pelvis line
    },
    # sensor and camera effects per sample (datagen/dataset/sensor_config.py; all off by default)
    "sensor": dict(SENSOR_DEFAULTS),
    "scene": {
        # environment the body stands in (docs/environments.md): "" = the open world (floor + sky); a built-in
        # name ("room", "outdoor"); a .blend file with a PoseSynthPlacementArea mesh (relative: the config's
        # folder); or a list of these, one drawn per sample
        "blend": "",
    },
    # rendered sequences (datagen/dataset/sequences.py; length 1 = independent samples)
    "sequence": dict(SEQUENCE_DEFAULTS),
}


def _merge(base: dict[str, Any], over: dict[str, Any], path: str) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for section, values in over.items():
        if section not in DEFAULTS:
            raise ConfigError(f"{path}: unknown section [{section}]; valid sections: {', '.join(DEFAULTS)}")
        if not isinstance(values, dict):
            raise ConfigError(f"{path}: [{section}] must be a table")
        for key, value in values.items():
            if key not in DEFAULTS[section]:
                raise ConfigError(f"{path}: unknown key {section}.{key}; valid keys in [{section}]: "
                                  f"{', '.join(DEFAULTS[section])}")
            out[section][key] = value
    return out


def _check_range(cfg: dict[str, Any], section: str, key: str, path: str, low: float | None = None,
                 high: float | None = None) -> None:
    value = cfg[section][key]
    if (not isinstance(value, list) or len(value) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise ConfigError(f"{path}: {section}.{key} must be a [low, high] pair of numbers, got {value!r}")
    lo, hi = value
    if lo > hi:
        raise ConfigError(f"{path}: {section}.{key} = {value!r} has low > high")
    if (low is not None and lo < low) or (high is not None and hi > high):
        raise ConfigError(f"{path}: {section}.{key} = {value!r} must lie within [{low}, {high}]")


#: Bounds of the ``body.shape`` ranges (MakeHuman macro values are 0..1; ages in years).
SHAPE_BOUNDS: dict[str, tuple[float, float]] = {"gender": (0.0, 1.0), "age_years": (1.0, 90.0),
                                                "muscle": (0.0, 1.0), "weight": (0.0, 1.0),
                                                "height": (0.0, 1.0), "proportions": (0.0, 1.0)}


def _check_shape(cfg: dict[str, Any], path: str) -> None:
    """``body.shape``: a table of some of the keys of DEFAULTS (the others default), each range within
    :data:`SHAPE_BOUNDS`, ``enabled`` a boolean, ``ethnic`` three positive numbers."""
    spec, defaults = cfg["body"]["shape"], DEFAULTS["body"]["shape"]
    if not isinstance(spec, dict):
        raise ConfigError(f"{path}: body.shape must be a table (keys {', '.join(defaults)}), got {spec!r}")
    unknown = sorted(set(spec) - set(defaults))
    if unknown:
        raise ConfigError(f"{path}: unknown key body.shape.{unknown[0]}; valid keys in body.shape: "
                          f"{', '.join(defaults)}")
    cfg["body"]["shape"] = spec = {**copy.deepcopy(defaults), **spec}
    if not isinstance(spec["enabled"], bool):
        raise ConfigError(f"{path}: body.shape.enabled must be true or false, got {spec['enabled']!r}")
    for key, (low, high) in SHAPE_BOUNDS.items():
        _check_range({"body.shape": spec}, "body.shape", key, path, low, high)
    eth = spec["ethnic"]
    if (not isinstance(eth, list) or len(eth) != 3 or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in eth)):
        raise ConfigError(f"{path}: body.shape.ethnic must be 3 positive numbers (Dirichlet concentrations of "
                          f"the african, asian, caucasian shares), got {eth!r}")


def validate(cfg: dict[str, Any], path: str = "config") -> dict[str, Any]:
    """Check types and ranges; return ``cfg`` (raises ConfigError naming the key)."""
    r, c = cfg["render"], cfg["camera"]
    for key in ("width", "height", "samples"):
        if not isinstance(r[key], int) or isinstance(r[key], bool) or not 1 <= r[key] <= 8192:
            raise ConfigError(f"{path}: render.{key} must be an integer in [1, 8192], got {r[key]!r}")
    if r["supersample"] is None:  # calibrations render at their own (larger) size: 1.2 keeps them within 2x
        r["supersample"] = CALIBRATION_SUPERSAMPLE if c["model"] == "calibration" else DEFAULT_SUPERSAMPLE
    if not isinstance(r["supersample"], (int, float)) or not 1.0 <= r["supersample"] <= 4.0:
        raise ConfigError(f"{path}: render.supersample must be in [1, 4], got {r['supersample']!r}")
    if r["device"] not in ("auto", "cpu", "gpu"):
        raise ConfigError(f"{path}: render.device must be 'auto', 'cpu' or 'gpu', got {r['device']!r}")
    backends = ("OPTIX", "CUDA", "HIP", "ONEAPI", "METAL")
    if not isinstance(r["gpu_backend"], str) or (r["gpu_backend"] and r["gpu_backend"].upper() not in backends):
        raise ConfigError(f"{path}: render.gpu_backend must be one of {', '.join(backends)} or \"\", "
                          f"got {r['gpu_backend']!r}")
    if c["rig"] not in ("external", "egocentric"):
        raise ConfigError(f"{path}: camera.rig must be 'external' or 'egocentric', got {c['rig']!r}")
    models = ("pinhole", "kannala_brandt", "equidistant", "calibration")
    if c["model"] not in models:
        raise ConfigError(f"{path}: camera.model must be one of {', '.join(models)}, got {c['model']!r}")
    if c["model"] == "calibration" and not c["calibration"]:
        raise ConfigError(f"{path}: camera.model = 'calibration' needs camera.calibration (a file)")
    if c["calibration_size"] not in ("native", "render"):
        raise ConfigError(f"{path}: camera.calibration_size must be 'native' or 'render', "
                          f"got {c['calibration_size']!r}")
    if (not isinstance(c["calibration_fov_deg"], (int, float)) or isinstance(c["calibration_fov_deg"], bool)
            or not 0.0 <= c["calibration_fov_deg"] <= 220.0):
        raise ConfigError(f"{path}: camera.calibration_fov_deg must be in [0, 220] (0: from the mask or the image), "
                          f"got {c['calibration_fov_deg']!r}")
    if c["calibration_mask_valid"] not in ("black", "white"):
        raise ConfigError(f"{path}: camera.calibration_mask_valid must be 'black' or 'white', "
                          f"got {c['calibration_mask_valid']!r}")
    _check_range(cfg, "camera", "hfov_deg", path, 1.0, 170.0)
    _check_range(cfg, "camera", "f_scale", path, 0.2, 5.0)
    _check_range(cfg, "camera", "k1", path)
    _check_range(cfg, "camera", "k2", path)
    _check_range(cfg, "camera", "elevation_deg", path, -89.0, 89.0)
    _check_range(cfg, "camera", "distance_m", path, 0.3, 100.0)
    _check_range(cfg, "camera", "roll_deg", path, -180.0, 180.0)
    _check_range(cfg, "camera", "mount_pitch_deg", path, 0.0, 90.0)
    if c["azimuth_deg"] != "views16":
        _check_range(cfg, "camera", "azimuth_deg", path, -360.0, 720.0)
    if not isinstance(c["fov_deg"], (int, float)) or not 10.0 <= c["fov_deg"] <= 220.0:
        raise ConfigError(f"{path}: camera.fov_deg must be in [10, 220], got {c['fov_deg']!r}")
    if c["model"] in ("kannala_brandt", "equidistant"):
        from datagen.core.camera_samplers import FisheyeSampler
        from datagen.core.cameras import CameraModelError

        try:
            FisheyeSampler(r["width"], r["height"], float(c["fov_deg"]), tuple(c["f_scale"]),
                           float(c["principal_jitter"]), tuple(c["k1"]), tuple(c["k2"]))
        except CameraModelError as exc:
            raise ConfigError(f"{path}: camera: {exc}") from None
    m = cfg["motion"]
    if not isinstance(m["clips"], list) or not m["clips"] or not all(isinstance(g, str) for g in m["clips"]):
        raise ConfigError(f"{path}: motion.clips must be a non-empty list of file globs")
    from datagen.mocap.index import category_names

    if not isinstance(m["categories"], list) or any(c not in category_names() for c in m["categories"]):
        raise ConfigError(f"{path}: motion.categories must be a list from {', '.join(category_names())}, "
                          f"got {m['categories']!r}")
    if m["balance"] not in ("take", "category", "file"):
        raise ConfigError(f"{path}: motion.balance must be 'take', 'category' or 'file', got {m['balance']!r}")
    if m["split"] not in ("all", "train", "test"):
        raise ConfigError(f"{path}: motion.split must be 'all', 'train' or 'test', got {m['split']!r}")
    if not isinstance(m["frame_step"], int) or m["frame_step"] < 1:
        raise ConfigError(f"{path}: motion.frame_step must be a positive integer, got {m['frame_step']!r}")
    _check_body(cfg, path)
    _check_scene(cfg, path)
    lt = cfg["lights"]
    _check_range(cfg, "lights", "count", path, 0, 16)
    for key in ("power_w", "distance_m", "colour_temperature_k", "ambient"):
        _check_range(cfg, "lights", key, path, 0.0)
    if not all(isinstance(v, int) for v in lt["count"]):
        raise ConfigError(f"{path}: lights.count must be integers, got {lt['count']!r}")
    cfg["sensor"] = check_sensor(cfg.get("sensor", {}), path, ConfigError)
    _check_world(cfg, path)
    cfg["sequence"] = check_sequence(cfg.get("sequence", {}), path, ConfigError)
    return cfg


def _check_world(cfg: dict[str, Any], path: str) -> None:
    """``[world]`` (kind weights, HDRI folders, rotation and strength ranges) and ``[occluders]``."""
    from datagen.dataset.scene_plan import OCCLUDER_SHAPES, WORLD_KINDS

    w, o = cfg["world"], cfg["occluders"]
    kinds = w["kinds"]
    if (not isinstance(kinds, dict) or not kinds or any(k not in WORLD_KINDS for k in kinds)
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0 for v in kinds.values())
            or sum(kinds.values()) <= 0):
        raise ConfigError(f"{path}: world.kinds must be a table of non-negative weights (not all 0) of "
                          f"{', '.join(WORLD_KINDS)}, got {kinds!r}")
    if not isinstance(w["hdri_dirs"], list) or not all(isinstance(d, str) and d for d in w["hdri_dirs"]):
        raise ConfigError(f"{path}: world.hdri_dirs must be a list of folders, got {w['hdri_dirs']!r}")
    for d in w["hdri_dirs"]:
        if not Path(d).expanduser().is_dir():
            raise ConfigError(f"{path}: world.hdri_dirs: {d}: not a folder")
    _check_range(cfg, "world", "hdri_rotation_deg", path, -360.0, 720.0)
    _check_range(cfg, "world", "hdri_strength", path, 0.0)
    scale = w["hdri_light_scale"]
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not 0.0 <= scale <= 10.0:
        raise ConfigError(f"{path}: world.hdri_light_scale must be a number in [0, 10], got {scale!r}")
    bg = cfg["background"]["images_dir"]
    if bg and not Path(bg).expanduser().is_dir():
        raise ConfigError(f"{path}: background.images_dir: {bg}: not a folder")
    p = o["p"]
    if isinstance(p, bool) or not isinstance(p, (int, float)) or not 0.0 <= p <= 1.0:
        raise ConfigError(f"{path}: occluders.p must be a probability in [0, 1], got {p!r}")
    _check_range(cfg, "occluders", "count", path, 1, 8)
    if not all(isinstance(v, int) for v in o["count"]):
        raise ConfigError(f"{path}: occluders.count must be integers, got {o['count']!r}")
    if not isinstance(o["shapes"], list) or not o["shapes"] or any(s not in OCCLUDER_SHAPES for s in o["shapes"]):
        raise ConfigError(f"{path}: occluders.shapes must be a non-empty list from {', '.join(OCCLUDER_SHAPES)}, "
                          f"got {o['shapes']!r}")
    _check_range(cfg, "occluders", "size_m", path, 0.01, 5.0)
    _check_range(cfg, "occluders", "along", path, 0.05, 0.95)
    off = o["offset_m"]
    if (not isinstance(off, list) or len(off) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v <= 5 for v in off)):
        raise ConfigError(f"{path}: occluders.offset_m must be [max |x|, max |y|] in metres (0-5), got {off!r}")


def _check_body(cfg: dict[str, Any], path: str) -> None:
    """The ``[body]`` section: kinds, the user's character files, the height range, the MakeHuman shape ranges
    and clothes."""
    kinds = ("mannequin", "makehuman", "quaternius", "file")
    b = cfg["body"]
    if not isinstance(b["kinds"], list) or not b["kinds"] or any(k not in kinds for k in b["kinds"]):
        raise ConfigError(f"{path}: body.kinds must be a non-empty list from {', '.join(kinds)}, got {b['kinds']!r}")
    _resolve_body_paths(cfg, Path.cwd())  # a config file's relative paths were resolved against its folder
    _check_body_files(b, path)
    _check_range(cfg, "body", "height_m", path, 1.4, 2.1)
    _check_shape(cfg, path)
    _check_clothes(b, path)


def _check_body_files(b: dict[str, Any], path: str) -> None:
    """``body.files`` (the user's characters) and ``body.bone_map_dirs``: lists of existing paths, files with a
    supported extension, given exactly when ``body.kinds`` has ``"file"``."""
    from datagen.bodies.user_rigs import USER_RIG_SUFFIXES

    for key in ("files", "bone_map_dirs"):
        if not isinstance(b[key], list) or not all(isinstance(f, str) and f for f in b[key]):
            raise ConfigError(f"{path}: body.{key} must be a list of paths, got {b[key]!r}")
    if ("file" in b["kinds"]) != bool(b["files"]):
        raise ConfigError(f"{path}: body.kinds has 'file' but body.files is empty" if b["files"] == [] else
                          f"{path}: body.files is set but body.kinds = {b['kinds']!r} lacks 'file'")
    for f in b["files"]:
        if Path(f).suffix.lower() not in USER_RIG_SUFFIXES:
            raise ConfigError(f"{path}: body.files: {f}: unsupported file type {Path(f).suffix!r} "
                              f"(supported: {', '.join(USER_RIG_SUFFIXES)})")
        if not Path(f).is_file():
            raise ConfigError(f"{path}: body.files: {f}: file not found")
    for d in b["bone_map_dirs"]:
        if not Path(d).is_dir():
            raise ConfigError(f"{path}: body.bone_map_dirs: {d}: not a folder")


def _check_scene(cfg: dict[str, Any], path: str) -> None:
    """``scene.blend``: "", a built-in environment name, a usable .blend file, or a non-empty list of these."""
    from datagen.dataset.environments import BUILTIN_ENVIRONMENTS, blend_names, check_blend_file

    value = cfg["scene"]["blend"]
    if not (isinstance(value, str) or (isinstance(value, list) and value
                                       and all(isinstance(v, str) and v for v in value))):
        raise ConfigError(f"{path}: scene.blend must be \"\", an environment name ({', '.join(BUILTIN_ENVIRONMENTS)}), "
                          f"a .blend file or a non-empty list of these, got {value!r}")
    _resolve_scene_paths(cfg, Path.cwd())
    for entry in blend_names(cfg["scene"]["blend"]):
        if entry in BUILTIN_ENVIRONMENTS:
            continue
        problem = check_blend_file(Path(entry))
        if problem:
            builtin = ", ".join(BUILTIN_ENVIRONMENTS)
            hint = "" if entry.lower().endswith(".blend") else f" (built-in environments: {builtin})"
            raise ConfigError(f"{path}: scene.blend: {entry}: {problem}{hint}")


def _resolve_scene_paths(cfg: dict[str, Any], base: Path) -> None:
    """Make the .blend entries of ``scene.blend`` absolute (relative ones against ``base``); names stay."""
    from datagen.dataset.environments import BUILTIN_ENVIRONMENTS

    def resolve(entry: Any) -> Any:
        if not isinstance(entry, str) or not entry or entry in BUILTIN_ENVIRONMENTS:
            return entry
        return str((base / Path(entry).expanduser()).resolve())

    value = cfg["scene"]["blend"]
    cfg["scene"]["blend"] = [resolve(v) for v in value] if isinstance(value, list) else resolve(value)


def _resolve_body_paths(cfg: dict[str, Any], base: Path) -> None:
    """Make ``body.files`` and ``body.bone_map_dirs`` absolute: relative ones against ``base`` (the config
    file's folder; the working directory for configs given as dicts)."""
    b = cfg["body"]
    for key in ("files", "bone_map_dirs"):
        if isinstance(b[key], list):
            b[key] = [str((base / Path(f).expanduser()).resolve()) if isinstance(f, str) and f else f
                      for f in b[key]]


def _check_clothes(b: dict[str, Any], path: str) -> None:
    """``body.clothes``: "random", "none" or a list of known, distinct item names; ``body.unclothed_p`` in [0, 1]."""
    clothes = b["clothes"]
    p = b["unclothed_p"]
    if isinstance(p, bool) or not isinstance(p, (int, float)) or not 0.0 <= p <= 1.0:
        raise ConfigError(f"{path}: body.unclothed_p must be a probability in [0, 1], got {p!r}")
    if clothes in ("random", "none"):
        return
    if not isinstance(clothes, list) or not all(isinstance(c, str) for c in clothes):
        raise ConfigError(f"{path}: body.clothes must be 'random', 'none' or a list of item names, got {clothes!r}")
    if len(set(clothes)) != len(clothes):
        raise ConfigError(f"{path}: body.clothes lists an item twice: {clothes!r}")
    if clothes:
        from datagen.bodies.clothes import list_clothes

        known = [c.name for c in list_clothes()]
        unknown = [c for c in clothes if c not in known]
        if unknown:
            raise ConfigError(f"{path}: body.clothes names unknown items {unknown}; known: "
                              f"{', '.join(known) or 'none (no bodies/makehuman/clothes in the data directory)'}")


#: Keys that say where a dataset is rendered, not what it holds: a resume may change them.
RUNTIME_KEYS = {"render": ("device", "gpu_backend")}


def content_config(cfg: dict[str, Any]) -> dict[str, Any]:
    """``cfg`` without :data:`RUNTIME_KEYS` (what must match when a dataset is resumed); a default
    ``[sequence]`` counts as absent (datasets made before it existed resume)."""
    out = copy.deepcopy(cfg)
    if out.get("sequence") == SEQUENCE_DEFAULTS:
        out.pop("sequence")
    for section, keys in RUNTIME_KEYS.items():
        for key in keys:
            out.get(section, {}).pop(key, None)
    return out


def resolve_path(name_or_path: str | Path) -> Path:
    """A preset name (``external_pinhole``) or a TOML file path."""
    path = Path(name_or_path)
    if path.suffix != ".toml" and not path.exists():
        preset = PRESET_DIR / f"{name_or_path}.toml"
        if preset.is_file():
            return preset
        known = sorted(p.stem for p in PRESET_DIR.glob("*.toml"))
        raise ConfigError(f"{name_or_path}: no such config file or preset (presets: {', '.join(known)})")
    if not path.is_file():
        raise ConfigError(f"{path}: config file not found")
    return path


def load_config(name_or_path: str | Path | None = None,
                overrides: dict[str, dict[str, Any]] | None = None) -> dict[str, Any]:
    """Load, merge with the defaults and validate a config (None: the defaults); ``overrides``
    ({section: {key: value}}, e.g. the command line's ``--sequence-length``) replace the file's values."""
    if name_or_path is None:
        return validate(_merge(copy.deepcopy(DEFAULTS), overrides or {}, "command line"), "defaults")
    path = resolve_path(name_or_path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    cfg = _merge(_merge(DEFAULTS, data, str(path)), overrides or {}, "command line")
    _resolve_body_paths(cfg, path.resolve().parent)
    _resolve_scene_paths(cfg, path.resolve().parent)
    bg = cfg["background"]["images_dir"]
    if isinstance(bg, str) and bg:  # relative: against the config file's folder, like body.files
        cfg["background"]["images_dir"] = str((path.resolve().parent / Path(bg).expanduser()).resolve())
    return validate(cfg, str(path))
