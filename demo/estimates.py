"""Demo steps 3 and 4: the estimators on the renders and a photo (out of process), and ``demo.blend``."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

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
    """The label of sample ``index`` in the estimate's joint set (pipeline.common.dataset.PoseDataset does the mapping):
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

    Each estimator runs as ``python -m pipeline estimate ...`` (:func:`datagen.dataset.estimators.run_estimator`);
    estimates go to ``out/estimates``. A missing checkpoint or estimator is a warning and skips that step.
    """
    from datagen.core.paths import REPO_ROOT
    from datagen.dataset.estimate_file import EstimateFileError
    from datagen.dataset.estimators import EstimatorError, check_estimator, run_estimator
    from datagen.dataset.layout import label_path
    from datagen.dataset.reader import existing_ids, read_label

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
                if any(r.estimator == estimator for r in records):  # it ran before: this image's failure
                    warn(warnings, f"{who} on {image}: {exc}; going on with the next image")
                    continue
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


def run_video_estimate(out: Path, python: str, video: Path, checkpoint: Path | None, warnings: list[str],
                       device: str = "cpu", timeout: float = 900.0) -> Path | None:
    """Estimator B on the rendered ``video`` (``python -m pipeline estimate --estimator fisheye --image
    clip.mp4``): the sequence file ``out/estimates/clip.sequence.json``, or None (a warning) when it
    cannot run."""
    from datagen.core.paths import REPO_ROOT
    from datagen.dataset.estimate_file import EstimateFileError
    from datagen.dataset.estimators import EstimatorError, check_estimator, run_estimator

    who = f"estimator {ESTIMATOR_NAMES['fisheye']} on the video"
    ckpt, problem = checkpoint_problem("fisheye", checkpoint)
    try:
        if problem is None:
            check_estimator(python, "fisheye", search_path=REPO_ROOT)
            t0 = time.perf_counter()
            seq = run_estimator(python, "fisheye", video, out / "estimates" / "clip.sequence.json", device,
                                checkpoint=ckpt, search_path=REPO_ROOT, timeout=timeout)
            print(f"estimate {ESTIMATOR_NAMES['fisheye']} on {video.name} ({seq['frame_count']} frames) in "
                  f"{time.perf_counter() - t0:.1f} s -> {seq['_path']}", flush=True)
            return Path(seq["_path"])
    except (EstimatorError, EstimateFileError) as exc:
        problem = str(exc)
    warn(warnings, f"{who} skipped: {problem}")
    return None


def build_blend(out: Path, records: list[EstimateRecord], clip: Path, warnings: list[str], body: str = "mannequin",
                onto_body: str | None = "mannequin", sequences: list[Path] | None = None) -> Path:
    """One Blender scene: ``clip`` retargeted onto a ``body``, every estimate imported under its camera
    (image as background) and, with ``onto_body``, a body of that kind posed like it; saved atomically
    as ``out/demo.blend`` (by :func:`datagen.blender.demo_scene.build_demo_blend`: it imports bpy); every
    sequence file of ``sequences`` is an animated armature in the scene "PoseSynth video"."""
    from datagen.blender.demo_scene import build_demo_blend

    return build_demo_blend(out, records, clip, lambda message: warn(warnings, message), ESTIMATOR_NAMES, body,
                            onto_body, sequences or [])
