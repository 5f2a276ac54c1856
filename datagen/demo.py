"""The PoseSynth demo (``bash scripts/demo.sh`` or ``python -m datagen.demo``): the whole path on real data.

1. Geometry: loads a CMU clip, prints what is in it, maps it to the canonical and xR-EgoPose 16-joint
   skeletons, projects the joints through an external pinhole camera and a head-mounted paper-B fisheye
   with random k1, k2, and writes ``contact_sheet.png`` and ``projections.json``.
2. Renders (unless ``--no-render``): two small datasets with Cycles, retargeted CMU motion on the bodies,
   through the ``external_pinhole`` and ``egocentric_fisheye`` presets; checks them against the dataset
   contract and draws their labels (``PRESET_sheet.png``).
3. Estimates (unless ``--no-estimate``): estimator A (paper A, ``selfocc``) on the pinhole renders (with
   the label's camera) and on one real photo (no camera), estimator B (paper B, ``fisheye``) on the fisheye
   renders (no camera: it predicts the lens), each as ``python -m pipeline estimate`` in its own process
   (``estimates/*.json``). A missing checkpoint or estimator is a loud warning that skips that step.
4. ``demo.blend``: the clip retargeted onto a body, every estimate imported as an armature under its camera
   (the render's own camera pose; the photo's at x = 4 m looking along +Y) with the image as background,
   each also retargeted onto a mannequin (:mod:`datagen.blender.estimate_retarget`); saved atomically.
5. ``estimates_sheet.png``: a tile per (image, estimator): the image, the label's 2D skeleton (thin, light),
   the estimate's (thick, red), the MPJPE against the label (millimetres, camera frame, no alignment; and
   after centring both skeletons) and, for B, the predicted / true f, k1, k2.
6. A summary of every output path, the MPJPE per estimator and the time taken (``demo_summary.json``).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from . import mocap
from .atomic import atomic_write, atomic_write_json
from .cameras import CameraModel, FisheyeSampler, PinholeSampler
from .geometry import look_at_world_to_camera, transform_points
from .paths import data_dir

DEFAULT_CLIP = Path("mocap") / "cmu_bvh_mb" / "02_01.bvh"
TILE = 256


def _colour(name: str) -> tuple[int, int, int]:
    if name.startswith(("l_", "Left")):
        return (255, 170, 60)  # BGR: blue-ish for the left side
    if name.startswith(("r_", "Right")):
        return (60, 90, 255)  # red-ish for the right side
    return (90, 230, 90)


def draw_skeleton(canvas: np.ndarray, uv: np.ndarray, ok: np.ndarray, names: list[str],
                  parents: list[int], colour: tuple[int, int, int] | None = None, thickness: int = 2,
                  radius: float = 3.0) -> None:
    """Draw bones and joints (pixels, OpenCV convention) on ``canvas`` in place.

    ``colour`` (BGR): one colour for everything (default: by side, from the joint names);
    ``thickness``: bone width in pixels; ``radius``: joint dots in pixels (0: none).
    """
    shift = 4  # sub-pixel drawing: cv2 takes fixed-point coordinates with 4 fractional bits
    uv = np.asarray(uv, dtype=np.float64)
    ok = np.asarray(ok, dtype=bool) & np.isfinite(uv).all(axis=1) & (np.abs(np.nan_to_num(uv)) < 1e5).all(axis=1)
    pts = np.round(np.nan_to_num(uv) * (1 << shift)).astype(np.int64)
    for j, p in enumerate(parents):
        if p >= 0 and ok[j] and ok[p]:
            cv2.line(canvas, tuple(map(int, pts[p])), tuple(map(int, pts[j])), colour or _colour(names[j]),
                     thickness, cv2.LINE_AA, shift)
    if radius > 0:
        for j in np.flatnonzero(ok):
            cv2.circle(canvas, tuple(map(int, pts[j])), round(radius * (1 << shift)), colour or _colour(names[j]),
                       -1, cv2.LINE_AA, shift)


def render_tile(camera: CameraModel, world_to_camera: np.ndarray, joints_world: np.ndarray, names: list[str],
                parents: list[int], caption: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """A TILE x TILE picture of the skeleton seen by ``camera``; returns (image, joints_2d)."""
    cam_pts = transform_points(world_to_camera, joints_world)
    uv = np.asarray(camera.project(cam_pts))
    ok = camera.in_fov(cam_pts) & np.isfinite(uv).all(axis=1)
    canvas = np.full((TILE, TILE, 3), 38, np.uint8)
    if camera.model != "pinhole":
        # the image circle: where the field of view ends
        rays = np.array([[np.sin(camera.max_theta) * np.cos(a), np.sin(camera.max_theta) * np.sin(a),
                          np.cos(camera.max_theta)] for a in np.linspace(0, 2 * np.pi, 181)])
        circle = np.round(np.asarray(camera.project(rays)) * 16).astype(np.int32)
        cv2.polylines(canvas, [circle], True, (70, 70, 70), 1, cv2.LINE_AA, 4)
    draw_skeleton(canvas, uv, ok, names, parents)
    for i, line in enumerate(caption):
        cv2.putText(canvas, line, (5, 14 + 13 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (235, 235, 235), 1, cv2.LINE_AA)
    return canvas, uv


def egocentric_camera(joints: np.ndarray, names: list[str]) -> np.ndarray:
    """World-to-camera of a head-mounted camera 10 cm in front of the head, looking down the body."""
    head, pelvis = joints[names.index("head")], joints[names.index("pelvis")]
    l_sh, r_sh = joints[names.index("l_shoulder")], joints[names.index("r_shoulder")]
    up = head - pelvis
    up /= np.linalg.norm(up)
    side = l_sh - r_sh
    forward = np.cross(side, up)  # body facing direction (right-handed, Z up)
    forward /= np.linalg.norm(forward)
    eye = head + 0.10 * forward + 0.05 * up
    target = eye + 0.35 * forward - up  # mostly down, slightly forward
    return look_at_world_to_camera(eye, target, up=forward)


def run(clip: Path, out: Path, frames: int = 4, seed: int = 0) -> dict:
    """Run the demo on ``clip``; write ``out/contact_sheet.png`` and ``out/projections.json``."""
    motion = mocap.load(clip)
    height, how = mocap.standing_height(motion, mocap.detect_mapping(motion))
    print(f"clip     {clip}")
    print(f"joints   {motion.num_joints} ({', '.join(motion.joint_names[:6])}, ...)")
    print(f"frames   {motion.num_frames} at {motion.fps:g} fps = {motion.duration:.2f} s")
    print(f"height   {height:.2f} m ({how})")
    names, canonical = mocap.to_canonical(motion)
    parents = mocap.canonical_parents()
    ego_names, _ = mocap.to_target(canonical, "xr_egopose16")
    print(f"mapping  {mocap.detect_mapping(motion).name} -> canonical ({len(names)} joints) -> "
          f"xr_egopose16 ({len(ego_names)} joints)")

    rng = np.random.default_rng(seed)
    pinhole = PinholeSampler(TILE, TILE, hfov_deg_range=(50.0, 50.0)).sample(rng)
    fisheye_sampler = FisheyeSampler(TILE, TILE)
    picks = np.linspace(0, motion.num_frames - 1, frames + 2).round().astype(int)[1:-1]
    rows: list[list[np.ndarray]] = [[], []]
    record = []
    for frame in picks:
        joints = canonical[frame]
        pelvis = joints[names.index("pelvis")]
        azimuth = rng.uniform(0, 2 * np.pi)
        eye = pelvis + np.array([4.0 * np.cos(azimuth), 4.0 * np.sin(azimuth), 0.3])
        ext = look_at_world_to_camera(eye, pelvis)
        caption = [f"frame {frame}", f"pinhole f={pinhole.fx:.0f}px", f"az {np.degrees(azimuth):.0f} deg"]
        tile, uv_ext = render_tile(pinhole, ext, joints, names, parents, caption)
        rows[0].append(tile)
        fisheye = fisheye_sampler.sample(rng)
        ego = egocentric_camera(joints, names)
        k1, k2 = fisheye.k[:2]
        tile, uv_ego = render_tile(fisheye, ego, joints, names, parents,
                                   [f"frame {frame} ego", f"f={fisheye.fx:.0f} k1={k1:+.3f}", f"k2={k2:+.4f}"])
        rows[1].append(tile)
        record.append({"frame": int(frame), "joint_names": names, "joints_3d_world": joints.tolist(),
                       "external": {"camera": {**pinhole.to_dict(), "world_to_camera": ext.tolist()},
                                    "joints_2d": uv_ext.round(4).tolist()},
                       "egocentric": {"camera": {**fisheye.to_dict(), "world_to_camera": ego.tolist()},
                                      "joints_2d": uv_ego.round(4).tolist()}})
    sheet = np.vstack([np.hstack(r) for r in rows])
    out.mkdir(parents=True, exist_ok=True)
    sheet_path = atomic_write(out / "contact_sheet.png", lambda p: cv2.imwrite(str(p), sheet))
    json_path = atomic_write_json(out / "projections.json", {"clip": str(clip), "samples": record})
    print(f"wrote    {sheet_path}")
    print(f"wrote    {json_path}")
    return {"sheet": sheet_path, "projections": json_path}


def render_datasets(out: Path, num: int, seed: int, size: int = 160) -> dict[str, Path]:
    """Render ``num`` samples of two presets at ``size`` px; check them; draw their labels."""
    from .config import load_config
    from .contact_sheet import contact_sheet
    from .dataset_io import verify_dataset
    from .generate import generate

    sheets = {}
    for preset in ("external_pinhole", "egocentric_fisheye"):
        cfg = load_config(preset)
        text = (Path(__file__).parent / "presets" / f"{preset}.toml").read_text()
        small = out / f"{preset}.toml"
        small.parent.mkdir(parents=True, exist_ok=True)
        small.write_text(text.replace(f"width = {cfg['render']['width']}", f"width = {size}")
                         .replace(f"height = {cfg['render']['height']}", f"height = {size}"))
        dataset = out / preset
        summary = generate(small, dataset, num, seed)
        problems = verify_dataset(dataset)
        sheets[preset] = contact_sheet(dataset, out / f"{preset}_sheet.png", n=num, cols=num)
        print(f"rendered {summary['samples']} {preset} samples in {summary['seconds']:.0f} s -> {dataset} "
              f"({'consistent' if not problems else '; '.join(problems)}); labels drawn: {sheets[preset]}")
    return sheets


# =========================================================================== estimates (issue 7 section 6)

#: Default real photo (in the data directory) that estimator A runs on.
DEFAULT_PHOTO = Path("images") / "mpii" / "005808361.jpg"
#: Which estimator runs on which rendered preset (A: external pinhole; B: egocentric fisheye).
ESTIMATOR_PRESETS = {"selfocc": "external_pinhole", "fisheye": "egocentric_fisheye"}
#: How the sheet and the summary name the estimators.
ESTIMATOR_NAMES = {"selfocc": "A selfocc", "fisheye": "B fisheye"}
#: Joint sets the estimates may come in (labels are mapped to the estimate's one).
JOINT_SETS = ("humaneva15", "xr_egopose16", "canonical")
#: Where the real photo's estimate camera sits in the demo scene (metres, world; it looks along +Y).
PHOTO_CAMERA_CENTRE = (4.0, 0.0, 0.0)
#: Estimates sheet: caption lines under each tile.
SHEET_CAPTION_LINES = 4
_GT_BGR = (240, 240, 240)
_EST_BGR = (40, 40, 255)


@dataclass
class EstimateRecord:
    """One estimate of the demo: which estimator ran on which image, and how it compares with the label.

    Frames: ``world_to_camera`` (OpenCV, 4x4) places the estimate's camera in the demo scene (the label's
    camera for renders); ``mpjpe_mm``: mean joint error in the camera frame without alignment,
    ``centred_mpjpe_mm``: after subtracting each skeleton's mean joint (millimetres).
    """

    estimator: str
    image: Path
    estimate_path: Path
    estimate: dict[str, Any]
    world_to_camera: np.ndarray
    sample_id: str | None = None
    preset: str | None = None
    label_2d: np.ndarray | None = None
    label_visible: np.ndarray | None = None
    label_camera: dict[str, Any] | None = None
    mpjpe_mm: float | None = None
    centred_mpjpe_mm: float | None = None
    armature: str | None = None
    body: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def warn(warnings: list[str], message: str) -> None:
    """A loud warning on stderr, kept for the summary."""
    print(f"WARNING: {message}", file=sys.stderr, flush=True)
    warnings.append(message)


def checkpoint_problem(estimator: str, given: Path | None) -> tuple[Path | None, str | None]:
    """(checkpoint to pass, or None to let the CLI use its default; why it cannot run, or None)."""
    if given is not None:
        return (given, None) if given.exists() else (None, f"checkpoint {given} not found")
    from pipeline.common.models import default_checkpoint

    default = default_checkpoint(estimator)
    if not default.exists():
        return None, (f"the shipped checkpoint {default} does not exist yet (train one, or pass "
                      f"--{estimator}-checkpoint)")
    return None, None


def _label_joints(root: Path, index: int, names: list[str], cache: dict) -> tuple[np.ndarray, np.ndarray,
                                                                                 np.ndarray] | None:
    """The label of sample ``index`` in the estimate's joint set (pipeline.data.PoseDataset does the mapping):
    (joints_2d (J, 2) px, joints_3d_cam (J, 3) m, visibility (J,)) in the order of ``names``; None if no set fits."""
    from pipeline.common.dataset import PoseDataset

    for joint_set in JOINT_SETS:
        key = (str(root), joint_set)
        if key not in cache:
            cache[key] = PoseDataset(root, joint_set=joint_set, load_images=False)
        ds = cache[key]
        if set(names) <= set(ds.joint_names):
            sample = ds[index]
            order = [ds.joint_names.index(n) for n in names]
            return (sample["joints_2d"].double().numpy()[order], sample["joints_3d_cam"].double().numpy()[order],
                    sample["visibility"].numpy()[order])
    return None


def _photo_world_to_camera() -> np.ndarray:
    """OpenCV world-to-camera of the photo's estimate: at :data:`PHOTO_CAMERA_CENTRE`, optical axis world +Y,
    image down = world -Z (as ``estimate_import.DEFAULT_WORLD_TO_CAMERA``, moved aside from the body)."""
    T = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    T[:3, 3] = -T[:3, :3] @ np.asarray(PHOTO_CAMERA_CENTRE)
    return T


def run_estimates(out: Path, python: str, checkpoints: dict[str, Path | None], photo: Path | None,
                  warnings: list[str], device: str = "cpu", timeout: float = 900.0) -> list[EstimateRecord]:
    """Run estimator A on the external pinhole renders (with the label's camera) and on ``photo`` (no camera),
    estimator B on the egocentric fisheye renders (no camera: it predicts the lens); compare with the labels.

    Each estimator runs as ``python -m pipeline estimate ...`` (:func:`datagen.estimate_file.run_estimator`);
    estimates go to ``out/estimates``. A missing checkpoint or estimator is a warning and skips that step.
    """
    from .dataset_io import existing_ids, label_path, read_label
    from .estimate_file import EstimateFileError, EstimatorError, check_estimator, run_estimator
    from .paths import REPO_ROOT

    records: list[EstimateRecord] = []
    cache: dict = {}
    est_dir = out / "estimates"
    for estimator, preset in ESTIMATOR_PRESETS.items():
        who = f"estimator {ESTIMATOR_NAMES[estimator]}"
        ckpt, problem = checkpoint_problem(estimator, checkpoints.get(estimator))
        if problem is None:
            try:
                check_estimator(python, estimator, search_path=REPO_ROOT)
            except EstimatorError as exc:
                problem = str(exc)
        if problem is not None:
            warn(warnings, f"{who} skipped: {problem}")
            continue
        root = out / preset
        jobs: list[tuple[Path, str | None, int | None]] = []
        if (root / "labels").is_dir():
            jobs += [(root, sid, i) for i, sid in enumerate(existing_ids(root))]
        if estimator == "selfocc" and photo is not None:
            jobs.append((photo, None, None))
        for where, sid, index in jobs:
            label = read_label(label_path(root, sid)) if sid is not None else None
            image = (root / label["image"]) if label is not None else where
            name = f"{preset}_{sid}" if sid is not None else f"photo_{image.stem}"
            camera = dict(label["camera"]) if label is not None and estimator == "selfocc" else None
            t0 = time.perf_counter()
            try:
                est = run_estimator(python, estimator, image, est_dir / f"{name}.{estimator}.json", device,
                                    camera=camera, checkpoint=ckpt, search_path=REPO_ROOT, timeout=timeout)
            except (EstimatorError, EstimateFileError) as exc:
                rest = len(jobs) - 1 - jobs.index((where, sid, index))
                warn(warnings, f"{who} on {image}: {exc}" + (f"; skipping its other {rest} image(s)" if rest else ""))
                break
            seconds = time.perf_counter() - t0
            T = (np.asarray(label["camera"]["world_to_camera"], float) if label is not None
                 else _photo_world_to_camera())
            rec = EstimateRecord(estimator, image, Path(est["_path"]), est, T, sample_id=sid,
                                 preset=preset if label is not None else None, extra={"seconds": seconds})
            if label is not None:
                rec.label_camera = dict(label["camera"])
                mapped = _label_joints(root, index, list(est["joint_names"]), cache)
                if mapped is None:
                    warn(warnings, f"{who}: joints {est['joint_names']} match no known joint set; no MPJPE")
                else:
                    rec.label_2d, gt3, rec.label_visible = mapped
                    e3 = np.asarray(est["joints_3d_cam"], float)
                    rec.mpjpe_mm = float(1000 * np.linalg.norm(e3 - gt3, axis=1).mean())
                    rec.centred_mpjpe_mm = float(1000 * np.linalg.norm((e3 - e3.mean(0)) - (gt3 - gt3.mean(0)),
                                                                       axis=1).mean())
            records.append(rec)
            mp = f", MPJPE {rec.mpjpe_mm:.0f} mm" if rec.mpjpe_mm is not None else ""
            print(f"estimate {ESTIMATOR_NAMES[estimator]} on {image.name} in {seconds:.1f} s{mp} -> "
                  f"{rec.estimate_path}", flush=True)
    return records


def build_blend(out: Path, records: list[EstimateRecord], clip: Path, warnings: list[str], body: str = "mannequin",
                onto_body: str | None = "mannequin") -> Path:
    """One Blender scene: ``clip`` retargeted onto a ``body``, every estimate imported under its camera
    (image as background) and, with ``onto_body``, a body of that kind posed like it; saved atomically
    as ``out/demo.blend`` (by :func:`datagen.blender.demo_scene.build_demo_blend`: it imports bpy)."""
    from .blender.demo_scene import build_demo_blend

    return build_demo_blend(out, records, clip, lambda message: warn(warnings, message), ESTIMATOR_NAMES, body,
                            onto_body)


def _fit(rgb: np.ndarray, tile: int) -> tuple[np.ndarray, float, int, int]:
    """``rgb`` scaled into a tile x tile BGR square (aspect kept, centred): (tile, scale, x0, y0)."""
    H, W = rgb.shape[:2]
    s = min(tile / W, tile / H)
    w, h = max(1, round(W * s)), max(1, round(H * s))
    canvas = np.full((tile, tile, 3), 20, np.uint8)
    x0, y0 = (tile - w) // 2, (tile - h) // 2
    canvas[y0:y0 + h, x0:x0 + w] = cv2.resize(np.ascontiguousarray(rgb[:, :, ::-1]), (w, h),
                                              interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
    return canvas, s, x0, y0


def estimate_caption(rec: EstimateRecord) -> list[str]:
    """Caption lines of a tile: image and estimator; MPJPE; the lens (B: predicted / true f, k1, k2)."""
    lines = [f"{rec.sample_id or rec.image.name} {ESTIMATOR_NAMES[rec.estimator]}"]
    if rec.mpjpe_mm is not None:
        lines.append(f"MPJPE {rec.mpjpe_mm:.0f} mm (centred {rec.centred_mpjpe_mm:.0f})")
    else:
        lines.append("real photo: no label")
    if rec.estimator == "fisheye":
        pred = rec.estimate.get("predicted_camera") or rec.estimate["camera"]
        true = rec.label_camera or {}
        kp, kt = [*(pred.get("k") or []), 0.0, 0.0], [*(true.get("k") or []), 0.0, 0.0]
        lines.append(f"f {pred['fx']:.1f}/{true.get('fx', float('nan')):.1f} k1 {kp[0]:+.3f}/{kt[0]:+.3f}")
        lines.append(f"k2 {kp[1]:+.4f}/{kt[1]:+.4f} (pred/true)")
    else:
        lines.append("camera: the label's pinhole" if rec.label_camera else "camera: assumed by the CLI")
    return lines[:SHEET_CAPTION_LINES]


def estimate_tile(rec: EstimateRecord, tile: int = TILE) -> np.ndarray:
    """One tile (BGR): the image, the label's 2D skeleton (thin, light) and the estimate's (thick, red), caption."""
    from .cameras import from_dict
    from .contact_sheet import caption_height
    from .dataset_io import read_image
    from .estimate_file import skeleton_parents

    canvas, s, x0, y0 = _fit(read_image(rec.image), tile)
    names = list(rec.estimate["joint_names"])
    parents = rec.estimate.get("parents") or skeleton_parents(names)

    def to_tile(uv: np.ndarray) -> np.ndarray:
        return (np.asarray(uv, float) + 0.5) * s - 0.5 + np.array([x0, y0])

    est_uv = rec.estimate.get("joints_2d")
    if est_uv is None:
        est_uv = from_dict(dict(rec.estimate["camera"])).project(np.asarray(rec.estimate["joints_3d_cam"], float))
    if rec.label_2d is not None:
        draw_skeleton(canvas, to_tile(rec.label_2d), rec.label_visible > 0, names, parents, _GT_BGR, 1, 1.5)
    draw_skeleton(canvas, to_tile(est_uv), np.ones(len(names), bool), names, parents, _EST_BGR, 3, 3.0)
    strip = np.full((caption_height(tile) + 14, tile, 3), 30, np.uint8)
    for i, line in enumerate(estimate_caption(rec)):
        cv2.putText(strip, line, (4, 14 + 14 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.36 * tile / 256, (235, 235, 235), 1,
                    cv2.LINE_AA)
    return np.vstack([canvas, strip])


def sheet_rows(records: list[EstimateRecord]) -> list[list[EstimateRecord]]:
    """The sheet's rows: A on the pinhole renders, B on the fisheye renders, A on the photo (empty rows dropped)."""
    rows = [[r for r in records if r.estimator == "selfocc" and r.sample_id is not None],
            [r for r in records if r.estimator == "fisheye" and r.sample_id is not None],
            [r for r in records if r.sample_id is None]]
    return [r for r in rows if r]


def estimates_sheet(records: list[EstimateRecord], dest: Path, tile: int = TILE) -> Path | None:
    """Write the estimates sheet (one tile per estimate, rows of :func:`sheet_rows`); None without estimates."""
    from .atomic import atomic_write

    rows = sheet_rows(records)
    if not rows:
        return None
    tiles = [[estimate_tile(r, tile) for r in row] for row in rows]
    cell_h = tiles[0][0].shape[0]
    cols = max(len(r) for r in rows)
    sheet = np.full((len(rows) * cell_h, cols * tile, 3), 64, np.uint8)
    for i, row in enumerate(tiles):
        for j, t in enumerate(row):
            sheet[i * cell_h:(i + 1) * cell_h, j * tile:(j + 1) * tile] = t

    def write(tmp: Path) -> None:
        if not cv2.imwrite(str(tmp), sheet):
            raise OSError(f"{dest}: cv2.imwrite failed")

    return atomic_write(dest, write)


#: Largest size of the documentation copy of the estimates sheet (bytes).
DOCS_SHEET_MAX_BYTES = 300_000


def small_copy(png: Path, dest: Path, max_bytes: int = DOCS_SHEET_MAX_BYTES) -> Path:
    """``png`` scaled down (area averaging, halving the width until it fits) to a PNG under ``max_bytes``."""
    from .atomic import atomic_write

    img = cv2.imread(str(png))
    if img is None:
        raise OSError(f"{png}: cannot read the sheet")
    scale = min(1.0, 1024 / img.shape[1])
    while True:
        small = cv2.resize(img, (max(1, round(img.shape[1] * scale)), max(1, round(img.shape[0] * scale))),
                           interpolation=cv2.INTER_AREA) if scale < 1 else img
        ok, data = cv2.imencode(".png", small, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        if not ok:
            raise OSError(f"{dest}: PNG encoding failed")
        if len(data) < max_bytes or small.shape[1] < 64:
            break
        scale *= 0.8
    return atomic_write(dest, lambda tmp: tmp.write_bytes(data.tobytes()))


def _default_photo() -> Path | None:
    path = data_dir() / DEFAULT_PHOTO
    if path.is_file():
        return path
    for folder in ("mpii", "coco"):
        found = sorted((data_dir() / "images" / folder).glob("*.jpg"))
        if found:
            return found[0]
    return None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m datagen.demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--clip", type=Path, default=None, help=f"motion file (default: DATA/{DEFAULT_CLIP})")
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)")
    parser.add_argument("--frames", type=int, default=4, help="frames on the contact sheet")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-render", action="store_true",
                        help="skip the rendered datasets and everything after them (no Cycles)")
    parser.add_argument("--num", type=int, default=4, help="rendered samples per preset (default 4)")
    parser.add_argument("--size", type=int, default=160, help="rendered image width = height in pixels (160)")
    parser.add_argument("--no-estimate", action="store_true", help="stop after the renders (no estimators, no .blend)")
    parser.add_argument("--python", default=sys.executable,
                        help="the Python that runs the estimators (default: this one)")
    parser.add_argument("--fisheye-checkpoint", type=Path, default=None,
                        help="estimator B's checkpoint (default: models/fisheye/fisheye_r18.pt)")
    parser.add_argument("--selfocc-checkpoint", type=Path, default=None,
                        help="estimator A's checkpoint (default: models/selfocc/)")
    parser.add_argument("--photo", type=Path, default=None,
                        help=f"real photo for estimator A (default: DATA/{DEFAULT_PHOTO}); 'none' to skip")
    parser.add_argument("--body", default="mannequin", help="body the clip is retargeted onto in demo.blend")
    parser.add_argument("--onto-body", default="mannequin",
                        help="body template each estimate is retargeted onto in demo.blend ('none': skip)")
    parser.add_argument("--device", default="cpu", help="estimator device (cpu or cuda)")
    parser.add_argument("--docs-sheet", type=Path, default=None,
                        help=f"also write a small copy (< {DOCS_SHEET_MAX_BYTES // 1000} kB) of the estimates sheet "
                             "here (e.g. docs/demo_estimates_sheet.png)")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    clip = args.clip or data_dir() / DEFAULT_CLIP
    outputs: dict[str, Any] = {}
    warnings: list[str] = []
    records: list[EstimateRecord] = []
    try:
        outputs.update(run(clip, args.out, args.frames, args.seed))
        if not args.no_render:
            sheets = render_datasets(args.out, args.num, args.seed, args.size)
            outputs.update({f"{k}_sheet": v for k, v in sheets.items()})
            outputs.update({k: args.out / k for k in sheets})
        if not args.no_render and not args.no_estimate:
            skip_photo = args.photo is not None and str(args.photo).lower() == "none"
            photo = None if skip_photo else (args.photo or _default_photo())
            if photo is None and not skip_photo:
                warn(warnings, "no real photo found in DATA/images/{mpii,coco}: estimator A runs on renders only")
            records = run_estimates(args.out, args.python, {"fisheye": args.fisheye_checkpoint,
                                                            "selfocc": args.selfocc_checkpoint},
                                    photo, warnings, args.device)
            onto = None if args.onto_body.lower() == "none" else args.onto_body
            outputs["blend"] = build_blend(args.out, records, clip, warnings, args.body, onto)
            sheet = estimates_sheet(records, args.out / "estimates_sheet.png")
            if sheet is not None:
                outputs["estimates_sheet"] = sheet
                if args.docs_sheet is not None:
                    outputs["docs_sheet"] = small_copy(sheet, args.docs_sheet)
            else:
                warn(warnings, "no estimates: no estimates sheet (see the warnings above)")
    except (mocap.MocapError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    summary = summarise(args.out, outputs, records, warnings, time.perf_counter() - t0)
    print_summary(summary)
    return 0


def summarise(out: Path, outputs: dict[str, Any], records: list[EstimateRecord], warnings: list[str],
              seconds: float) -> dict[str, Any]:
    """The demo's summary (also written to ``out/demo_summary.json``): outputs, estimates, MPJPE, warnings."""
    per: dict[str, list[float]] = {}
    for r in records:
        if r.mpjpe_mm is not None:
            per.setdefault(r.estimator, []).append(r.mpjpe_mm)
    summary = {
        "seconds": seconds,
        "outputs": {k: str(v) for k, v in outputs.items()},
        "estimates": [{"estimator": r.estimator, "image": str(r.image), "estimate": str(r.estimate_path),
                       "sample_id": r.sample_id, "preset": r.preset, "armature": r.armature, "body": r.body,
                       "world_to_camera": np.asarray(r.world_to_camera).tolist(), "mpjpe_mm": r.mpjpe_mm,
                       "centred_mpjpe_mm": r.centred_mpjpe_mm, "seconds": r.extra.get("seconds")}
                      for r in records],
        "mpjpe_mm": {k: float(np.mean(v)) for k, v in per.items()},
        "sheet_rows": [len(r) for r in sheet_rows(records)],
        "warnings": warnings,
    }
    if out.is_dir():
        summary["outputs"]["summary"] = str(out / "demo_summary.json")
        atomic_write_json(out / "demo_summary.json", summary)
    return summary


def print_summary(summary: dict[str, Any]) -> None:
    """Print where everything is, the MPJPE per estimator and the time taken."""
    print("\n== PoseSynth demo: summary ==")
    for key, path in summary["outputs"].items():
        print(f"  {key:28s} {path}")
    for est, mm in summary["mpjpe_mm"].items():
        n = sum(1 for e in summary["estimates"] if e["estimator"] == est and e["mpjpe_mm"] is not None)
        print(f"  MPJPE {ESTIMATOR_NAMES[est]:10s} {mm:7.1f} mm over {n} rendered samples (camera frame)")
    for w in summary["warnings"]:
        print(f"  WARNING: {w}")
    print(f"  took {summary['seconds']:.0f} s")


if __name__ == "__main__":
    sys.exit(main())
