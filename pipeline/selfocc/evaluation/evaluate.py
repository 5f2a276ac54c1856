"""Evaluation of estimator A (paper A): MPJPE of the 3D stage and of the whole image pipeline, and a report.

Settings (each a :class:`SettingResult`; errors in millimetres, OpenCV camera frame):

* ``mocap_gt2d`` — held-out CMU clips (:data:`pipeline.selfocc.stage3d.data.HELD_OUT_CLIPS`) seen from the
  16 training views (level pinhole camera, :data:`pipeline.selfocc.stage3d.data.DEFAULT_CAMERA`, 5 m),
  ground-truth 2D joints as input;
* ``mocap_gt2d_noise`` — the same plus i.i.d. Gaussian pixel noise (``noise_px`` per coordinate):
  a stand-in for detector noise, not a detector;
* ``mocap_gt2d_noviews`` / ``mocap_gt2d_noise_noviews`` — ablation without synthetic views (the
  lift from the input view alone, :meth:`pipeline.selfocc.stage3d.estimator.SelfOcc3D.estimate` with
  ``synthetic_views=False``);
* ``render_gt2d`` — a rendered PoseSynth dataset (e.g. ``out/selfocc_test``), the labels' 2D
  joints as input, lifted with each sample's own camera: its intrinsics and its pose above the
  floor (elevation, roll and the floor-contact distance, :mod:`pipeline.selfocc.stage3d.placement`);
* ``render_gt2d_level`` — the same with the intrinsics only (the paper's level camera and
  bone-length distance: the ablation of the camera pose);
* ``render_<front end>`` — the same images through a 2D front end
  (:func:`pipeline.selfocc.front_end.detect.detect_2d`: ``parts``, ``parts+selfocc``, ``mediapipe``)
  in a box around the labelled joints, then the 3D stage.

Metrics per setting: MPJPE (absolute: camera frame, no alignment) and after rigid alignment
(rotation + translation, Procrustes/Kabsch) — the mean and standard deviation over images, and
per joint; view-classification accuracy (exact and within one class) and error per true view
class; seconds per image of the 3D stage alone and of front end + 3D stage.

The true view class of a rendered sample is the camera's azimuth around the person measured from
the body's front, anticlockwise seen from above (:func:`view_azimuth_deg`, the convention of
:func:`datagen.rigs.external_camera` and the training views), rounded to the 16 classes.

:func:`write_report` writes ``report.md``, ``results.csv``, ``per_view.csv`` and ``per_joint.png``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.common.metrics import procrustes_align
from pipeline.selfocc.stage3d import data
from pipeline.selfocc.stage3d.estimator import SelfOcc3D
from pipeline.selfocc.stage3d.view_classifier import circular_view_error

#: Paper A, Table 2 (HumanEva-I, walking / jogging, subjects S1-S3, mm) and section 4.2's summary.
PAPER_A = {
    "table2_walking_mm": (75.1, 99.8, 93.8),
    "table2_jogging_mm": (79.2, 89.8, 99.4),
    "raw_error_mm": 200.0,
    "aligned_error_mm": 90.0,
    "seconds_per_image": 60.0,
}

Progress = Callable[[str], None]


@dataclass
class SettingResult:
    """Per-image results of one evaluation setting.

    Attributes:
        name: setting id (``mocap_gt2d``, ``render_parts``, ...); description: one line for the report.
        test_set: what was evaluated (clips / dataset folder).
        joint_names: the J joints.
        err: ``(N, J)`` absolute per-joint errors, mm; err_aligned: ``(N, J)`` after rigid alignment, mm.
        view_true, view_pred: ``(N,)`` view classes (true -1 = unknown).
        seconds_3d: ``(N,)`` 3D stage seconds per image; seconds_total: ``(N,)`` front end + 3D stage.
        failures: images without a result (front end found no complete skeleton, 3D stage refused),
            with reasons; low_confidence: images the front end flagged.
        short: a few words naming the 2D input (report tables).
        group: ``(N,)`` str, a group per image (the rendered body kind), or None.
    """

    name: str
    description: str
    test_set: str
    joint_names: list[str]
    err: np.ndarray
    err_aligned: np.ndarray
    view_true: np.ndarray
    view_pred: np.ndarray
    seconds_3d: np.ndarray
    seconds_total: np.ndarray
    n_views: int = data.N_VIEWS
    failures: list[str] = field(default_factory=list)
    low_confidence: int = 0
    short: str = ""
    group: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Images with a result."""
        return len(self.err)

    def summary(self) -> dict[str, Any]:
        """One CSV row: means, standard deviations (over images), view accuracy, timings."""
        img = self.err.mean(axis=1) if self.n else np.zeros(0)
        ali = self.err_aligned.mean(axis=1) if self.n else np.zeros(0)
        known = self.view_true >= 0
        verr = circular_view_error(self.view_pred[known], self.view_true[known], self.n_views) if known.any() else None

        def m(a: np.ndarray) -> float:
            return float(a.mean()) if len(a) else float("nan")

        def sd(a: np.ndarray) -> float:
            return float(a.std()) if len(a) else float("nan")

        return {
            "setting": self.name, "test_set": self.test_set, "n": self.n, "failures": len(self.failures),
            "low_confidence": self.low_confidence,
            "mpjpe_mm": m(img), "mpjpe_std_mm": sd(img), "aligned_mm": m(ali), "aligned_std_mm": sd(ali),
            "view_exact": float(np.mean(verr == 0)) if verr is not None else float("nan"),
            "view_within1": float(np.mean(verr <= 1)) if verr is not None else float("nan"),
            "seconds_3d": m(self.seconds_3d), "seconds_total": m(self.seconds_total),
            "description": self.description,
        }

    def per_group(self) -> list[dict[str, Any]]:
        """Rows per group (body kind of rendered samples): n, MPJPE and aligned MPJPE (mm)."""
        if self.group is None or not self.n:
            return []
        return [{"setting": self.name, "group": str(g), "n": int((self.group == g).sum()),
                 "mpjpe_mm": float(self.err[self.group == g].mean()),
                 "aligned_mm": float(self.err_aligned[self.group == g].mean())} for g in sorted(set(self.group))]

    def per_view(self) -> list[dict[str, Any]]:
        """Rows per true view class: n, MPJPE and aligned MPJPE (mm), share classified exactly / within one."""
        rows = []
        for v in range(self.n_views):
            sel = self.view_true == v
            if not sel.any():
                continue
            e = circular_view_error(self.view_pred[sel], v, self.n_views)
            rows.append({"setting": self.name, "view": v, "azimuth_deg": v * 360.0 / self.n_views,
                         "n": int(sel.sum()), "mpjpe_mm": float(self.err[sel].mean()),
                         "aligned_mm": float(self.err_aligned[sel].mean()),
                         "view_exact": float(np.mean(e == 0)), "view_within1": float(np.mean(e <= 1))})
        return rows


def _errors(pred: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint errors (mm) absolute and after rigid alignment, of one pose (metres in)."""
    e = np.linalg.norm(pred - gt, axis=1) * 1000.0
    ea = np.linalg.norm(procrustes_align(pred, gt) - gt, axis=1) * 1000.0
    return e, ea


def _result(name: str, description: str, test_set: str, joint_names: list[str], rows: list[tuple],
            failures: list[str], low: int = 0, n_views: int = data.N_VIEWS, short: str = "") -> SettingResult:
    J = len(joint_names)
    group = None
    if rows and len(rows[0]) == 7:
        group = np.asarray([r[6] for r in rows], dtype=str)
        rows = [r[:6] for r in rows]
    if rows:
        e, ea, vt, vp, s3, st = zip(*rows, strict=True)
    else:
        e = ea = (np.zeros((0, J)),)
        vt = vp = s3 = st = ()
    return SettingResult(name=name, description=description, test_set=test_set, joint_names=list(joint_names),
                         err=np.reshape(np.asarray(e, dtype=np.float64), (-1, J)),
                         err_aligned=np.reshape(np.asarray(ea, dtype=np.float64), (-1, J)),
                         view_true=np.asarray(vt, dtype=np.int64), view_pred=np.asarray(vp, dtype=np.int64),
                         seconds_3d=np.asarray(s3, dtype=np.float64), seconds_total=np.asarray(st, dtype=np.float64),
                         n_views=n_views, failures=list(failures), low_confidence=low, short=short or description,
                         group=group)


# --------------------------------------------------------------------------- held-out mocap


def heldout_view_set(model: SelfOcc3D, frames_per_clip: int = 5, seed: int = 1,
                     clips: Sequence[str] = data.HELD_OUT_CLIPS) -> data.ViewSet:
    """The held-out clips in the 16 views, normalised with the model's base skeletons."""
    all_clips = data.discover_clips()
    _, test = data.split_clips(all_clips, clips)
    return data.build_view_set(test, frames_per_clip, seed=seed, base=model.base_, global_base=model.global_base_)


def evaluate_mocap(model: SelfOcc3D, test: data.ViewSet, name: str, description: str, noise_px: float = 0.0,
                   synthetic_views: bool = True, views: Sequence[int] | None = None, seed: int = 0,
                   progress: Progress | None = None, short: str = "") -> SettingResult:
    """Ground-truth 2D of a view set (plus Gaussian noise of ``noise_px`` pixels per coordinate) through the 3D stage.

    The noise of image ``(v, i)`` is drawn from a generator seeded by ``(seed, v, i)``, so every
    setting with the same ``noise_px`` sees the same noisy inputs.
    """
    views = list(range(test.n_views)) if views is None else [int(v) for v in views]
    rows, failures = [], []
    clips = sorted(set(test.clip_ids.tolist()))
    for k, v in enumerate(views):
        for i in range(test.n_poses):
            px = test.pixels[v, i]
            if noise_px > 0:
                px = px + np.random.default_rng([seed, v, i]).normal(0.0, noise_px, px.shape)
            t0 = time.perf_counter()
            try:
                est = model.estimate(px, test.camera, synthetic_views=synthetic_views)
            except (ValueError, np.linalg.LinAlgError) as exc:
                failures.append(f"view {v} pose {i}: {exc}")
                continue
            dt = time.perf_counter() - t0
            e, ea = _errors(est.joints_3d_cam, test.joints_cam[v, i])
            rows.append((e, ea, v, est.view, est.seconds["total"], dt))
        if progress is not None:
            progress(f"  {name}: view {v} done ({k + 1}/{len(views)})")
    return _result(name, description, f"held-out CMU clips {', '.join(clips)} ({test.n_poses} poses x "
                   f"{len(views)} views)", test.joint_names, rows, failures, n_views=test.n_views, short=short)


# --------------------------------------------------------------------------- rendered datasets


def view_azimuth_deg(joints_world: np.ndarray, world_to_camera: np.ndarray, joint_names: Sequence[str]) -> float:
    """Camera azimuth around the person (degrees in [0, 360)): 0 = in front, 90 = at the person's left.

    Measured about world Z (up) from the body's facing (:func:`datagen.rigs.body_facing` of the
    hips) to the horizontal direction from the pelvis to the camera centre, anticlockwise seen
    from above (the convention of :func:`datagen.rigs.external_camera`).
    """
    from datagen.dataset.rigs import body_facing

    names = list(joint_names)
    J = np.asarray(joints_world, dtype=np.float64)
    T = np.asarray(world_to_camera, dtype=np.float64)
    centre = -T[:3, :3].T @ T[:3, 3]
    f = body_facing(J[names.index("l_hip")], J[names.index("r_hip")])
    d = centre - J[names.index("pelvis")]
    d[2] = 0.0
    ang = math.degrees(math.atan2(f[0] * d[1] - f[1] * d[0], float(f @ d)))
    return ang % 360.0


def view_class_of_azimuth(azimuth_deg: float, n_views: int = data.N_VIEWS) -> int:
    """Nearest view class of an azimuth (degrees)."""
    return round(azimuth_deg / (360.0 / n_views)) % n_views


def padded_box(joints_2d: np.ndarray, width: int, height: int, pad: float = 0.2) -> tuple[float, float, float, float]:
    """Bounding box of 2D joints (pixels) grown by ``pad`` times its larger side on every side, clipped to the image."""
    p = np.asarray(joints_2d, dtype=np.float64)
    lo, hi = p.min(axis=0), p.max(axis=0)
    g = pad * float(max(hi - lo))
    return (max(-0.5, lo[0] - g), max(-0.5, lo[1] - g), min(width - 0.5, hi[0] + g), min(height - 0.5, hi[1] + g))


def _pinhole_of(sample: dict[str, Any]) -> dict[str, Any]:
    fx, fy, cx, cy = (float(v) for v in sample["intrinsics"][:4])
    W, H = (int(v) for v in sample["image_size"])
    return {"model": "pinhole", "fx": fx, "fy": fy, "cx": cx, "cy": cy, "width": W, "height": H}


def _front_end_runners(front_ends: Sequence[str], front_end_dir: str | Path | None, notes: list[str],
                      ) -> dict[str, Callable[[np.ndarray, tuple[float, float, float, float]], Any]]:
    """``front end -> detect(rgb, box)`` for the front ends that load here; a note for each one skipped."""
    runners: dict[str, Callable[[np.ndarray, tuple[float, float, float, float]], Any]] = {}
    if front_ends:
        try:
            from pipeline.selfocc.front_end import detect as frontend
        except ImportError as exc:
            notes.append(f"front ends {list(front_ends)} skipped: "
                         f"pipeline.selfocc.front_end.detect is not available ({exc})")
            frontend = None
        if frontend is not None:
            loaded: tuple[Any, Any] | None = None
            for fe in front_ends:
                if fe == "mediapipe":
                    try:
                        import mediapipe  # noqa: F401
                    except ImportError:
                        notes.append("front end 'mediapipe' skipped: mediapipe is not installed in this environment")
                        continue
                    runners[fe] = lambda rgb, box, fe=fe: frontend.detect_2d(rgb, fe, box=box)
                    continue
                if loaded is None:
                    try:
                        loaded = frontend.load_front_end(front_end_dir)
                    except (FileNotFoundError, ValueError, OSError) as exc:
                        notes.append(f"front ends 'parts', 'parts+selfocc' skipped: {exc}")
                        loaded = (None, None)
                if loaded[0] is None:
                    continue
                det, pic = loaded
                runners[fe] = lambda rgb, box, fe=fe, det=det, pic=pic: frontend.detect_2d(
                    rgb, fe, box=box, detector=det, pictorial=pic)
    return runners


def _evaluate_setting(setting: str, runners: dict[str, Callable[..., Any]], model: SelfOcc3D, s: dict[str, Any],
                      rgb: np.ndarray | None, box: tuple[float, float, float, float], gt2d: np.ndarray,
                      gt: np.ndarray, cam: dict[str, Any], fails: dict[str, list[str]], low: dict[str, int],
                      ) -> tuple[np.ndarray, np.ndarray, int, float, float] | None:
    """Sample ``s`` in one setting: ``(errors, aligned errors, estimated view, s 3D, s total)``; None (and
    a line in ``fails``) when the front end or the 3D stage gives no result."""
    t0 = time.perf_counter()
    if setting in ("gt2d", "gt2d_level"):
        px = gt2d
    else:
        try:
            det = runners[setting](rgb, box)
        except (ValueError, RuntimeError) as exc:
            fails[setting].append(f"{s['id']}: front end failed: {exc}")
            return None
        if det is None:
            fails[setting].append(f"{s['id']}: front end found no person")
            return None
        px = np.asarray(det.joints_2d, dtype=np.float64)
        low[setting] += int(bool(det.low_confidence))
        if not np.all(np.isfinite(px)):
            fails[setting].append(f"{s['id']}: {int((~np.isfinite(px).all(axis=1)).sum())} joints not "
                                  f"placed ({det.reason})")
            return None
    t1 = time.perf_counter()
    try:
        est = model.estimate(px, cam, camera_pose=setting != "gt2d_level")
    except (ValueError, np.linalg.LinAlgError) as exc:
        fails[setting].append(f"{s['id']}: 3D stage: {exc}")
        return None
    t2 = time.perf_counter()
    e, ea = _errors(est.joints_3d_cam, gt)
    return e, ea, est.view, t2 - t1, t2 - t0


def _body_length_notes(body_lengths: dict[str, list[np.ndarray]], names: list[str], model: SelfOcc3D,
                       ) -> list[str]:
    """Per rendered body: its three bone lengths that differ most from the 3D model's CMU mean."""
    notes: list[str] = []
    for body, ls in sorted(body_lengths.items()):
        mean = np.mean(ls, axis=0)
        rel = mean / model.model_lengths_
        worst = np.argsort(-np.abs(np.log(rel)))[:3]
        diffs = ", ".join(f"{names[model.bones_[k, 0]]}-{names[model.bones_[k, 1]]} {mean[k]:.3f} m vs "
                          f"{model.model_lengths_[k]:.3f} m" for k in worst)
        notes.append(f"body '{body}' ({len(ls)} samples): largest bone-length differences from the 3D model's "
                     f"CMU mean: {diffs}")
    return notes


def evaluate_dataset(model: SelfOcc3D, root: str | Path, front_ends: Sequence[str] = (),
                     front_end_dir: str | Path | None = None, max_samples: int | None = None,
                     progress: Progress | None = None) -> tuple[list[SettingResult], list[str]]:
    """The rendered dataset at ``root`` with ground-truth 2D and through each front end; also notes.

    Only pinhole samples are used (the 3D stage needs a pinhole camera). The ground truth is the
    label's 3D joints in the camera frame mapped to HumanEva-15 by :class:`pipeline.common.dataset.PoseDataset`.
    ``front_end_dir``: folder with the part detector and pictorial model
    (:func:`pipeline.selfocc.front_end.detect.load_front_end`). Returns the results and notes (front
    ends skipped and why).
    """
    from pipeline.common.dataset import PoseDataset

    ds = PoseDataset(root, joint_set=data.JOINT_SET, load_images=bool(front_ends))
    if list(ds.joint_names) != list(model.joint_names_):
        raise ValueError(f"{root}: joint set {ds.joint_names} differs from the model's {model.joint_names_}")
    notes: list[str] = []
    runners = _front_end_runners(front_ends, front_end_dir, notes)
    settings = ["gt2d", "gt2d_level", *runners]
    rows: dict[str, list[tuple]] = {s: [] for s in settings}
    fails: dict[str, list[str]] = {s: [] for s in settings}
    low = dict.fromkeys(settings, 0)
    n = len(ds) if max_samples is None else min(len(ds), max_samples)
    used = 0
    body_lengths: dict[str, list[np.ndarray]] = {}
    for idx in range(n):
        s = ds[idx]
        if s["camera_model"] != "pinhole":
            continue
        used += 1
        label = ds.label(idx)
        gt = s["joints_3d_cam"].numpy().astype(np.float64)
        T = np.asarray(label["camera"]["world_to_camera"], dtype=np.float64)
        world = (gt - T[:3, 3]) @ T[:3, :3]  # camera -> world
        vtrue = view_class_of_azimuth(view_azimuth_deg(world, T, ds.joint_names), model.n_views_)
        body = str((label.get("body") or {}).get("kind", "?"))
        b = model.bones_
        body_lengths.setdefault(body, []).append(np.linalg.norm(gt[b[:, 1]] - gt[b[:, 0]], axis=1))
        cam = {**_pinhole_of(s), "world_to_camera": T.tolist()}  # the label's camera: intrinsics and pose
        gt2d = s["joints_2d"].numpy().astype(np.float64)
        W, H = cam["width"], cam["height"]
        rgb = None
        if runners:
            rgb = (s["image"].numpy().transpose(1, 2, 0) * 255.0).round().clip(0, 255).astype(np.uint8)
        box = padded_box(gt2d, W, H)
        if runners:
            from pipeline.selfocc.front_end.crops import box_from_joints

            box = box_from_joints(gt2d)  # the padding the part detector was trained with
        for setting in settings:
            res = _evaluate_setting(setting, runners, model, s, rgb, box, gt2d, gt, cam, fails, low)
            if res is not None:
                e, ea, view, t3d, t_total = res
                rows[setting].append((e, ea, vtrue, view, t3d, t_total, body))
        if progress is not None and (used % 10 == 0):
            progress(f"  {root}: {used} samples")
    notes += _body_length_notes(body_lengths, list(ds.joint_names), model)
    name = Path(root).name
    out = []
    for setting in settings:
        desc = {"gt2d": "rendered images, labelled 2D joints (ground truth) as input, the label's camera "
                        "(intrinsics and pose)",
                "gt2d_level": "rendered images, labelled 2D joints, the label's intrinsics only (level camera, "
                              "bone-length distance: the paper's 3D stage)"}.get(
            setting, f"rendered images, 2D from front end '{setting}' (box: labelled joints' bbox, padded as in "
                     "training, part_detector.box_from_joints), the label's camera")
        short = {"gt2d": "labelled 2D (ground truth)", "gt2d_level": "labelled 2D, level camera"}.get(
            setting, f"front end {setting}")
        out.append(_result(f"render_{setting}", desc, f"{name} ({used} pinhole renders of held-out clips)",
                           list(ds.joint_names), rows[setting], fails[setting], low[setting], model.n_views_, short))
    return out, notes


__all__ = [
    "PAPER_A", "SettingResult", "evaluate_dataset", "evaluate_mocap", "heldout_view_set", "padded_box",
    "view_azimuth_deg", "view_class_of_azimuth"
]
