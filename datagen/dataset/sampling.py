"""Per-sample randomisation (bpy-free): seeds and sample plans.

Every random choice of a sample (clip, frame, body and its MakeHuman shape and clothes, camera
intrinsics and pose, lights, background) is drawn here from the sample's own seed,
``sample_seed(global_seed, index)``, before anything touches Blender (the shape, the clothes and a
user character file, the environment placement (``scene.blend``, stream 5), the world kind, HDRI,
backplate (stream 4) and occluders (stream 8; :mod:`datagen.dataset.scene_plan`) and the sensor effects
(stream 6, ``plan["sensor"]``) from their own streams of that seed, so adding them changed no other draw).
A sample is therefore the same however the work was
sharded, resumed or spread over machines.
"""

from __future__ import annotations

import glob
import json
import math
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from datagen.core.calibration import CalibrationError, fov_from_mask, limit_fov, load_calibration, scale_camera
from datagen.core.camera_samplers import FisheyeSampler
from datagen.core.cameras import CameraModel, KannalaBrandt, Pinhole, from_dict
from datagen.core.paths import data_dir
from datagen.dataset.environments import draw_scene
from datagen.dataset.rigs import VIEWS16
from datagen.dataset.scene_plan import ScenePlanError, plan_occluders, plan_world
from datagen.dataset.sensor_config import SENSOR_DEFAULTS, draw_sensor
from datagen.mocap.index import category_names, read_index, take_categories, take_id


class PlanError(ValueError):
    """The config cannot produce samples (e.g. no motion files); the message says why."""


def sample_seed(global_seed: int, index: int) -> int:
    """The seed of sample ``index`` (a 63-bit int), a hash of (global seed, index)."""
    if global_seed < 0 or index < 0:
        raise ValueError(f"seed and index must be non-negative, got {global_seed}, {index}")
    return int(np.random.SeedSequence([int(global_seed), int(index)]).generate_state(1, np.uint64)[0]) >> 1


def sample_id(index: int) -> str:
    """File stem of sample ``index``: zero-padded to 8 digits."""
    return f"{index:08d}"


def resolve_clips(cfg: dict[str, Any]) -> list[Path]:
    """Motion files named by ``motion.clips`` minus ``motion.exclude`` (sorted; relative globs: data dir)."""
    def expand(patterns: list[str]) -> set[Path]:
        out: set[Path] = set()
        for pattern in patterns:
            full = pattern if Path(pattern).is_absolute() else str(data_dir() / pattern)
            out.update(Path(p).resolve() for p in glob.glob(full, recursive=True))
        return out

    m = cfg["motion"]
    clips = sorted(p for p in expand(m["clips"]) - expand(m["exclude"]) if p.suffix.lower() in (".bvh", ".amc"))
    if not clips:
        raise PlanError(f"no motion files (.bvh/.amc) match motion.clips = {m['clips']} "
                        f"(data directory {data_dir()})")
    held_out = set(held_out_takes())
    if m["split"] == "train":
        clips = [p for p in clips if take_id(p) not in held_out]
    elif m["split"] == "test":
        clips = [p for p in clips if take_id(p) in held_out]
    if m["categories"]:
        index = read_index()
        clips = [p for p in clips if set(take_categories(p, index)) & set(m["categories"])]
    if not clips:
        raise PlanError(f"no motion file of motion.clips = {m['clips']} is in motion.split = {m['split']!r} and "
                        f"motion.categories = {m['categories']}")
    return clips


HELD_OUT_FILE = Path(__file__).resolve().parent / "held_out.json"


@lru_cache(maxsize=1)
def held_out_takes() -> tuple[str, ...]:
    """The default held-out CMU takes (``held_out.json``): ``motion.split = "test"`` renders only these."""
    return tuple(json.loads(HELD_OUT_FILE.read_text(encoding="utf-8"))["takes"])


@lru_cache(maxsize=8)
def _clip_groups(clips: tuple[Path, ...], balance: str) -> list[list[list[Path]]]:
    """``clips`` as groups to draw from: [category][take][file] (one category for ``take``)."""
    takes: dict[str, list[Path]] = {}
    for p in clips:
        takes.setdefault(take_id(p), []).append(p)
    if balance == "take":
        return [[takes[t] for t in sorted(takes)]]
    index = read_index()
    cats: dict[str, list[list[Path]]] = {}
    for t in sorted(takes):
        for cat in take_categories(takes[t][0], index):
            cats.setdefault(cat, []).append(takes[t])
    return [cats[c] for c in category_names() if c in cats]


@lru_cache(maxsize=8)
def load_motion(path: str) -> Any:
    """The parsed motion file (:class:`datagen.mocap.Motion`), the last 8 cached: planning and
    rendering share it, and a worker renders its samples grouped by clip."""
    from datagen import mocap

    return mocap.load(path)


@lru_cache(maxsize=1024)
def clip_frames(path: str) -> tuple[int, int]:
    """(number of frames, leading reference frames to skip) of a motion file (cached)."""
    motion = load_motion(path)
    return motion.num_frames, motion.leading_reference_frames()


def _data_path(name: str) -> Path:
    path = Path(name)
    return path if path.is_absolute() else data_dir() / path


@lru_cache(maxsize=16)
def calibrated_camera(calibration: str, camera: str = "cam0", size: str = "native", fov_deg: float = 0.0,
                      mask: str = "", mask_valid: str = "black", render_width: int = 256) -> dict[str, Any]:
    """The camera of ``camera.model = "calibration"`` as a spec dict (cached: one file read per worker).

    * size ``"native"``: the calibration's own image size; ``"render"``: resampled uniformly by
      s = render_width / calibration width (fx, fy, cx, cy times s; height round(H s)).
    * field of view: ``fov_deg`` when > 0, else what ``mask`` says is imaged
      (:func:`datagen.core.calibration.fov_from_mask`), else the calibration's own (the image corners,
      within the lens's monotonic range). Pixels beyond it are invalid and not rendered.
    """
    model = load_calibration(_data_path(calibration), camera)
    if mask:
        import cv2

        mask_path = _data_path(mask)
        image = cv2.imread(str(mask_path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise PlanError(f"camera.calibration_mask {mask!r}: cannot read {mask_path} (a PNG image)")
        try:
            mask_fov = fov_from_mask(model, image, mask_valid, mask_path)
        except CalibrationError as exc:
            raise PlanError(f"camera.calibration_mask: {exc}") from None
        if fov_deg <= 0:
            fov_deg = mask_fov
    if fov_deg > 0:
        model = limit_fov(model, fov_deg)
    if size == "render" and model.width != render_width:
        model = scale_camera(model, render_width / float(model.width))
    return model.to_dict()


def _uniform(rng: np.random.Generator, pair: list[float]) -> float:
    return float(rng.uniform(pair[0], pair[1]))


def sample_intrinsics(cfg: dict[str, Any], rng: np.random.Generator) -> CameraModel:
    """The camera model of one sample."""
    r, c = cfg["render"], cfg["camera"]
    W, H = r["width"], r["height"]
    if c["model"] == "pinhole":
        hfov = math.radians(_uniform(rng, c["hfov_deg"]))
        f = (W / 2) / math.tan(hfov / 2)
        return Pinhole(fx=f, fy=f, cx=(W - 1) / 2, cy=(H - 1) / 2, width=W, height=H)
    if c["model"] == "calibration":
        return from_dict(calibrated_camera(c["calibration"], c["calibration_camera"], c["calibration_size"],
                                           float(c["calibration_fov_deg"]), c["calibration_mask"],
                                           c["calibration_mask_valid"], int(W)))
    sampler = FisheyeSampler(W, H, float(c["fov_deg"]), tuple(c["f_scale"]), float(c["principal_jitter"]),
                             tuple(c["k1"]), tuple(c["k2"]))
    model: KannalaBrandt = sampler.sample(rng)
    if c["model"] == "equidistant":
        spec = model.to_dict()
        spec.update(model="equidistant", k=[])
        return from_dict(spec)
    return model


def _draw_clip(rng: np.random.Generator, clips: list[Path], balance: str) -> Path:
    """A motion file: uniform over files (``balance = "file"``), over takes (then their files), or over
    categories (then their takes, then files)."""
    if balance == "file":
        return clips[int(rng.integers(len(clips)))]
    groups = _clip_groups(tuple(clips), balance)
    takes = groups[int(rng.integers(len(groups)))] if len(groups) > 1 else groups[0]
    files = takes[int(rng.integers(len(takes)))]
    return files[int(rng.integers(len(files)))] if len(files) > 1 else files[0]


def sample_clip(cfg: dict[str, Any], clips: list[Path], global_seed: int, index: int) -> Path:
    """The clip of sample ``index`` (the plan's first draws) without planning the rest (no file is read)."""
    return _draw_clip(np.random.default_rng(sample_seed(global_seed, index)), clips, cfg["motion"]["balance"])


def sample_shape(spec: dict[str, Any], seed: int) -> dict[str, float] | None:
    """The MakeHuman macro shape of the sample of seed ``seed`` (``body.shape`` ranges, uniform; ethnic shares
    from a Dirichlet), as :meth:`datagen.bodies.mh_shape.MacroShape.to_dict`; ``None`` when disabled.

    Drawn from its own generator, ``default_rng([seed, 1])``, so every other draw of the plan is the
    same with or without shapes."""
    from datagen.bodies.mh_shape import MacroShape

    if not spec["enabled"]:
        return None
    rng = np.random.default_rng([int(seed), 1])
    values = {k: _uniform(rng, spec[k]) for k in ("gender", "age_years", "muscle", "weight", "height", "proportions")}
    age = MacroShape.age_value(values.pop("age_years"))
    african, asian, caucasian = (float(x) for x in rng.dirichlet(spec["ethnic"]))
    return MacroShape(age=age, african=african, asian=asian, caucasian=caucasian, **values).to_dict()


@lru_cache(maxsize=4)
def _clothes_items(sex: str | None = None) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(outfits, shoes): the clothing items of the data directory by name (listed once per process);
    with ``sex`` ("female" | "male") only the outfits tagged with it or with neither sex (unisex)."""
    from datagen.bodies.clothes import list_clothes

    items = list_clothes()
    outfits = [c for c in items if not c.is_shoes]
    if sex is not None:
        outfits = [c for c in outfits if sex in c.tags or not {"female", "male"} & set(c.tags)] or outfits
    return tuple(c.name for c in outfits), tuple(c.name for c in items if c.is_shoes)


def dominant_sex(shape: dict[str, Any] | None) -> str | None:
    """``"female"`` (MakeHuman gender < 0.5), ``"male"``, or None without a shape: which skins and outfits
    a shaped body draws from (their ``female`` / ``male`` tags)."""
    if not shape:
        return None
    return "male" if float(shape["gender"]) >= 0.5 else "female"


def draw_clothes(body_cfg: dict[str, Any], kind: str, rng: np.random.Generator,
                 shape: dict[str, Any] | None = None) -> list[str]:
    """The clothing items a sample's body wears (``body.clothes``; only MakeHuman bodies wear any).

    ``"random"``: nothing with probability ``body.unclothed_p``, else one outfit and one pair of shoes,
    each uniform over the items of the data directory (none there: nothing); a shaped body draws its
    outfit among those of its dominant sex (:func:`dominant_sex`) and the unisex ones. ``rng`` is the
    sample's own clothes stream, so that the other draws of a plan do not depend on it."""
    clothes = body_cfg["clothes"]
    if kind != "makehuman" or clothes == "none":
        return []
    if clothes != "random":
        return list(clothes)
    outfits, shoes = _clothes_items(dominant_sex(shape))
    if rng.uniform() < float(body_cfg["unclothed_p"]):
        return []
    return [group[int(rng.integers(len(group)))] for group in (outfits, shoes) if group]


def plan_sample(cfg: dict[str, Any], clips: list[Path], global_seed: int, index: int) -> dict[str, Any]:
    """Every random choice of sample ``index`` as a JSON-able dict (see the module docstring)."""
    seed = sample_seed(global_seed, index)
    rng = np.random.default_rng(seed)
    c, m, b, lt, bg = cfg["camera"], cfg["motion"], cfg["body"], cfg["lights"], cfg["background"]
    clip = _draw_clip(rng, clips, m["balance"])
    n, skip = clip_frames(str(clip))
    candidates = np.arange(skip, n, m["frame_step"])
    frame = int(candidates[rng.integers(len(candidates))])
    body = {"kind": b["kinds"][int(rng.integers(len(b["kinds"])))],
            "height_m": _uniform(rng, b["height_m"]),
            "seed": int(rng.integers(1 << 31))}
    body["shape"] = sample_shape(b["shape"], seed) if body["kind"] == "makehuman" else None
    if body["kind"] == "file":  # which of body.files: its own stream, so that the other draws stay as they were
        files = b["files"]
        body["file"] = files[int(np.random.default_rng([seed, 3]).integers(len(files)))]
        body["bone_map_dirs"] = list(b["bone_map_dirs"])
    camera = sample_intrinsics(cfg, rng).to_dict()
    if c["rig"] == "external":
        az = (float(VIEWS16[rng.integers(16)]) if c["azimuth_deg"] == "views16"
              else math.radians(_uniform(rng, c["azimuth_deg"])))
        pose = {"azimuth": az, "elevation": math.radians(_uniform(rng, c["elevation_deg"])),
                "distance_m": _uniform(rng, c["distance_m"]), "roll": math.radians(_uniform(rng, c["roll_deg"])),
                "target_offset_m": (rng.uniform(-1, 1, 3) * c["target_jitter_m"]).tolist()}
    else:
        pose = {"pitch": math.radians(_uniform(rng, c["mount_pitch_deg"])),
                "forward_m": float(c["mount_forward_m"]), "up_m": float(c["mount_up_m"]),
                "jitter_rot": np.radians(rng.uniform(-1, 1, 3) * c["mount_jitter_deg"]).tolist(),
                "jitter_shift_m": (rng.uniform(-1, 1, 3) * c["mount_jitter_m"]).tolist()}
    lights = []
    for _ in range(int(rng.integers(lt["count"][0], lt["count"][1] + 1))):
        lights.append({"power_w": _uniform(rng, lt["power_w"]), "distance_m": _uniform(rng, lt["distance_m"]),
                       "azimuth": float(rng.uniform(0, 2 * math.pi)),
                       "elevation": float(rng.uniform(math.radians(10), math.radians(80))),
                       "colour_temperature_k": _uniform(rng, lt["colour_temperature_k"])})
    background: dict[str, Any] = {"ambient": _uniform(rng, lt["ambient"]), "floor": bool(bg["floor"]),
                                  "hue": float(rng.uniform()), "saturation": float(rng.uniform(0.0, 0.5)),
                                  "value": float(rng.uniform(0.2, 0.9)), "noise_scale": float(rng.uniform(2, 20))}
    body["clothes"] = draw_clothes(b, body["kind"], np.random.default_rng([seed, 2]), body["shape"])
    sensor = draw_sensor(cfg.get("sensor", SENSOR_DEFAULTS), seed, camera["model"] != "pinhole")  # stream 6
    try:  # the world and the occluders: streams 4 and 8 of the seed (the draws above stay as they were)
        world = plan_world(cfg, np.random.default_rng([seed, 4]))
        occluders = plan_occluders(cfg, np.random.default_rng([seed, 8]))
    except ScenePlanError as exc:
        raise PlanError(str(exc)) from None
    if world["kind"] == "backplate":
        background["floor"] = False  # the photo shows its own ground (docs/dataset.md "Worlds and occluders")
    extra = {}
    # the environment placement: its own stream ([seed, 5]), so that the other draws stay as they were
    scene = draw_scene(cfg.get("scene", {"blend": ""}), seed)
    if scene is not None:
        extra["scene"] = scene
    return {"index": index, "id": sample_id(index), "seed": seed, "clip": str(clip), "frame": frame,
            "body": body, "camera": camera, "rig": c["rig"], "pose": pose, "lights": lights,
            "background": background, "world": world, "occluders": occluders,
            "appearance_seed": int(rng.integers(1 << 31)), "sensor": sensor, **extra}
