"""Real COCO and MPII photos with 2D keypoints, mapped to HumanEva-15, and PCK evaluation.

Readers (files in the shared data directory, read through :func:`datagen.paths.data_path`):

* :func:`load_coco` - COCO person keypoints (17 joints, ``images/coco/test_coco.json``);
* :func:`load_mpii` - MPII Human Pose in mmpose's json (16 joints, ``images/mpii/test_mpii.json``);
* :func:`load_lspet` - LSP-extended (14 joints, ``images/lspet/joints.mat``: the photos present of
  ``im00001.jpg`` ... ``im10000.jpg``).

Each returns :class:`PhotoPerson` records in HumanEva-15 order (``datagen/mocap/skeletons/humaneva15.json``).
Pixels are in the OpenCV convention ((0, 0) = centre of the top-left pixel):

* COCO keypoints are integer pixel indices (already that convention); COCO boxes
  ``[x, y, w, h]`` are continuous (edge) coordinates, so the box is
  ``(x - 0.5, y - 0.5, x + w - 0.5, y + h - 0.5)``.
* MPII (MATLAB) coordinates are 1-based: joints and centre get ``- 1``. The box is the square
  of side ``scale * 200`` px (MPII's scale = person height / 200 px) about the centre.
* LSP-extended (MATLAB) coordinates are 1-based too (``- 1``); a joint counts as labelled where its
  visibility flag is 1 (the others hold placeholders). LSP has no person box: the box is that of the
  labelled joints (head top included), padded as the renders' boxes are
  (:func:`~pipeline.selfocc.front_end.crops.box_from_joints`).

Derived joints (a derived joint is labelled only when both of its sources are labelled):

* COCO: pelvis = mid-hips, thorax = mid-shoulders, head = mid-ears (the same choice as the
  MediaPipe front end; see :mod:`pipeline.selfocc.front_end.mediapipe_pose` for why mid-ears matches
  the CMU ``Head`` joint of the synthetic labels).
* LSP-extended: pelvis = mid-hips, thorax = mid-shoulders (as COCO: LSP's ``neck`` lies above the
  shoulders), head = midpoint of neck and head_top (as MPII).
* MPII: pelvis and thorax are MPII's own joints 6 and 7; head = midpoint of upper_neck (8) and
  head_top (9): MPII's upper_neck is the top of the neck under the chin and head_top the crown,
  so their midpoint lies at about ear height on the head's axis, like the CMU ``Head`` joint.

Normalisation lengths (pixels): ``norm_length`` = torso length |thorax - pelvis| (PCK@0.2
torso; NaN when either is unlabelled) and, for MPII, ``head_length`` = |head_top - upper_neck|
(PCKh@0.5 with this head segment; the official MPII PCKh uses 0.6 x the head-box diagonal, which
this json does not hold). COCO has no head segment: ``head_length`` is NaN.

PCK@0.2 here is always the torso (thorax-pelvis) variant; the LSP literature's PCK@0.2 normalises by
the torso diagonal (a shoulder to the opposite hip), a slightly longer length.

Run ``python -m pipeline.selfocc.photos --front-end mediapipe`` for the PCK table.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from datagen.core.files import read_json
from datagen.core.paths import data_path
from pipeline.common.metrics import HUMANEVA15, group_pck
from pipeline.selfocc.front_end.crops import box_from_coco, box_from_joints, box_from_mpii
from pipeline.selfocc.front_end.types import Detection2D

#: A person is kept only with at least this many labelled HumanEva-15 joints.
MIN_LABELLED = 8

#: COCO keypoint names, in COCO order.
COCO17 = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip",
    "left_knee", "right_knee", "left_ankle", "right_ankle",
)

#: MPII joint names, in MPII order.
MPII16 = (
    "r_ankle", "r_knee", "r_hip", "l_hip", "l_knee", "l_ankle", "pelvis", "thorax",
    "upper_neck", "head_top", "r_wrist", "r_elbow", "r_shoulder", "l_shoulder", "l_elbow", "l_wrist",
)

#: LSP joint names, in LSP order (``joints.mat`` rows).
LSP14 = (
    "r_ankle", "r_knee", "r_hip", "l_hip", "l_knee", "l_ankle", "r_wrist", "r_elbow", "r_shoulder",
    "l_shoulder", "l_elbow", "l_wrist", "neck", "head_top",
)

#: HumanEva-15 joint -> LSP source joints (midpoint when two).
LSP_TO_HUMANEVA15: dict[str, tuple[str, ...]] = {
    "pelvis": ("l_hip", "r_hip"), "thorax": ("l_shoulder", "r_shoulder"), "head": ("neck", "head_top"),
    **{name: (name,) for name in ("l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow", "r_wrist",
                                  "l_hip", "l_knee", "l_ankle", "r_hip", "r_knee", "r_ankle")},
}

#: HumanEva-15 joint -> COCO source keypoints (midpoint when two).
COCO_TO_HUMANEVA15: dict[str, tuple[str, ...]] = {
    "pelvis": ("left_hip", "right_hip"),
    "thorax": ("left_shoulder", "right_shoulder"),
    "head": ("left_ear", "right_ear"),
    "l_shoulder": ("left_shoulder",), "l_elbow": ("left_elbow",), "l_wrist": ("left_wrist",),
    "r_shoulder": ("right_shoulder",), "r_elbow": ("right_elbow",), "r_wrist": ("right_wrist",),
    "l_hip": ("left_hip",), "l_knee": ("left_knee",), "l_ankle": ("left_ankle",),
    "r_hip": ("right_hip",), "r_knee": ("right_knee",), "r_ankle": ("right_ankle",),
}

#: HumanEva-15 joint -> MPII source joints (midpoint when two).
MPII_TO_HUMANEVA15: dict[str, tuple[str, ...]] = {
    "pelvis": ("pelvis",), "thorax": ("thorax",), "head": ("upper_neck", "head_top"),
    "l_shoulder": ("l_shoulder",), "l_elbow": ("l_elbow",), "l_wrist": ("l_wrist",),
    "r_shoulder": ("r_shoulder",), "r_elbow": ("r_elbow",), "r_wrist": ("r_wrist",),
    "l_hip": ("l_hip",), "l_knee": ("l_knee",), "l_ankle": ("l_ankle",),
    "r_hip": ("r_hip",), "r_knee": ("r_knee",), "r_ankle": ("r_ankle",),
}


@dataclass
class PhotoPerson:
    """One annotated person of a real photo, in HumanEva-15.

    Attributes:
        image_path: the photo.
        box: (x0, y0, x1, y1) person box, pixels (OpenCV convention), not clipped to the image.
        joints_2d: (15, 2) float64 pixels; NaN where unlabelled.
        visible: (15,) bool, True where the joint is labelled (COCO v > 0, MPII joints_vis = 1;
            for a derived joint, both sources labelled). Labelled-but-occluded joints count.
        source: ``"coco"``, ``"mpii"`` or ``"lspet"``.
        norm_length: torso length |thorax - pelvis|, pixels (NaN when not labelled).
        head_length: head segment |head_top - upper_neck|, pixels (MPII; NaN for COCO).
        person_id: the annotation id (COCO), the index in the json (MPII) or the image number (LSP).
    """

    image_path: Path
    box: tuple[float, float, float, float]
    joints_2d: np.ndarray
    visible: np.ndarray
    source: str
    norm_length: float
    head_length: float
    person_id: int = -1


def _map_joints(src_xy: np.ndarray, src_lab: np.ndarray, src_names: Sequence[str],
                mapping: dict[str, tuple[str, ...]]) -> tuple[np.ndarray, np.ndarray]:
    index = {n: i for i, n in enumerate(src_names)}
    joints = np.full((len(HUMANEVA15), 2), np.nan)
    visible = np.zeros(len(HUMANEVA15), dtype=bool)
    for j, name in enumerate(HUMANEVA15):
        ids = [index[s] for s in mapping[name]]
        if all(src_lab[i] for i in ids):
            joints[j] = src_xy[ids].mean(axis=0)
            visible[j] = True
    return joints, visible


def _torso(joints: np.ndarray, visible: np.ndarray) -> float:
    p, t = HUMANEVA15.index("pelvis"), HUMANEVA15.index("thorax")
    if not (visible[p] and visible[t]):
        return math.nan
    return float(np.linalg.norm(joints[t] - joints[p]))


def load_coco(path: str | Path | None = None, min_labelled: int = MIN_LABELLED,
              skipped: list[dict[str, Any]] | None = None) -> list[PhotoPerson]:
    """Read COCO person keypoints and map them to HumanEva-15.

    Args:
        path: COCO keypoints json (default ``data_path("images/coco/test_coco.json")``); images
            are looked up next to it by ``file_name``.
        min_labelled: persons with fewer labelled HumanEva-15 joints are skipped.
        skipped: if given, a record ``{"source", "person_id", "labelled", "reason"}`` is appended
            for each skipped person.

    Returns:
        The kept persons, in annotation order.
    """
    path = Path(path) if path is not None else data_path("images/coco/test_coco.json")
    data = read_json(path, ValueError)
    for key in ("images", "annotations", "categories"):
        if key not in data:
            raise ValueError(f"{path}: COCO json has no {key!r} field")
    person_cats = [c for c in data["categories"] if c.get("name") == "person"]
    if not person_cats or list(person_cats[0].get("keypoints", [])) != list(COCO17):
        raise ValueError(f"{path}: categories[person].keypoints is not the COCO 17-keypoint list")
    cat_id = person_cats[0]["id"]
    images = {im["id"]: im for im in data["images"]}
    out: list[PhotoPerson] = []
    for k, ann in enumerate(data["annotations"]):
        if ann.get("category_id", cat_id) != cat_id:
            continue
        where = f"{path}: annotations[{k}] (id {ann.get('id')})"
        kp = np.asarray(ann.get("keypoints", []), dtype=np.float64)
        if kp.shape != (51,):
            raise ValueError(f"{where}: 'keypoints' must hold 17 x (x, y, v) = 51 numbers, got {kp.size}")
        if ann.get("image_id") not in images:
            raise ValueError(f"{where}: image_id {ann.get('image_id')} is not in 'images'")
        bbox = ann.get("bbox")
        if bbox is None or len(bbox) != 4:
            raise ValueError(f"{where}: 'bbox' must be [x, y, w, h]")
        kp = kp.reshape(17, 3)
        joints, visible = _map_joints(kp[:, :2], kp[:, 2] > 0, COCO17, COCO_TO_HUMANEVA15)
        if ann.get("iscrowd", 0) or int(visible.sum()) < min_labelled:
            if skipped is not None:
                skipped.append({"source": "coco", "person_id": int(ann.get("id", k)), "labelled": int(visible.sum()),
                                "reason": "iscrowd" if ann.get("iscrowd", 0) else f"< {min_labelled} labelled joints"})
            continue
        out.append(PhotoPerson(
            image_path=path.parent / images[ann["image_id"]]["file_name"],
            box=box_from_coco(bbox),
            joints_2d=joints, visible=visible, source="coco",
            norm_length=_torso(joints, visible), head_length=math.nan, person_id=int(ann.get("id", k)),
        ))
    return out


def load_mpii(path: str | Path | None = None, min_labelled: int = MIN_LABELLED,
              skipped: list[dict[str, Any]] | None = None) -> list[PhotoPerson]:
    """Read MPII annotations (mmpose json: image, joints, joints_vis, center, scale) in HumanEva-15.

    Arguments and return as for :func:`load_coco` (default path
    ``data_path("images/mpii/test_mpii.json")``).
    """
    path = Path(path) if path is not None else data_path("images/mpii/test_mpii.json")
    data = read_json(path, ValueError)
    if not isinstance(data, list):
        raise ValueError(f"{path}: MPII json must be a list of person records")
    out: list[PhotoPerson] = []
    for k, rec in enumerate(data):
        where = f"{path}: [{k}]"
        for key in ("image", "joints", "joints_vis", "center", "scale"):
            if key not in rec:
                raise ValueError(f"{where}: missing field {key!r}")
        xy = np.asarray(rec["joints"], dtype=np.float64)
        vis = np.asarray(rec["joints_vis"], dtype=np.float64)
        if xy.shape != (16, 2) or vis.shape != (16,):
            raise ValueError(f"{where}: 'joints' must be 16 x 2 and 'joints_vis' 16, got {xy.shape}, {vis.shape}")
        labelled = vis > 0
        xy = xy - 1.0  # MATLAB 1-based -> OpenCV pixel centres
        joints, visible = _map_joints(xy, labelled, MPII16, MPII_TO_HUMANEVA15)
        if int(visible.sum()) < min_labelled:
            if skipped is not None:
                skipped.append({"source": "mpii", "person_id": k, "labelled": int(visible.sum()),
                                "reason": f"< {min_labelled} labelled joints"})
            continue
        center = [float(v) - 1.0 for v in rec["center"]]  # MATLAB 1-based -> OpenCV pixel centres
        if not float(rec["scale"]) > 0:
            raise ValueError(f"{where}: 'scale' must be positive, got {rec['scale']}")
        neck, top = MPII16.index("upper_neck"), MPII16.index("head_top")
        head_length = float(np.linalg.norm(xy[top] - xy[neck])) if labelled[neck] and labelled[top] else math.nan
        out.append(PhotoPerson(
            image_path=path.parent / rec["image"], box=box_from_mpii(center, float(rec["scale"])),
            joints_2d=joints, visible=visible, source="mpii",
            norm_length=_torso(joints, visible), head_length=head_length, person_id=k,
        ))
    return out


def load_lspet(path: str | Path | None = None, min_labelled: int = MIN_LABELLED,
               skipped: list[dict[str, Any]] | None = None) -> list[PhotoPerson]:
    """Read LSP-extended ``joints.mat`` (``joints``: 14 x 3 x N, rows x, y, visible) in HumanEva-15.

    Image ``k`` (1-based) is ``imKKKKK.jpg`` next to the file; columns whose image is absent are left
    out (not reported as skipped). Arguments and return as for :func:`load_coco` (default path
    ``data_path("images/lspet/joints.mat")``); one person per photo, in image order.
    """
    from scipy.io import loadmat
    from scipy.io.matlab import MatReadError

    path = Path(path) if path is not None else data_path("images/lspet/joints.mat")
    try:
        mat = loadmat(str(path))
    except (OSError, ValueError, MatReadError) as exc:
        raise ValueError(f"{path}: not a readable MATLAB file: {exc}") from None
    joints = mat.get("joints")
    if joints is None:
        raise ValueError(f"{path}: no 'joints' variable")
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[:2] != (14, 3):
        raise ValueError(f"{path}: 'joints' must be 14 x 3 x N (x, y, visible per LSP joint), got {joints.shape}")
    out: list[PhotoPerson] = []
    for k in range(joints.shape[2]):
        image = path.parent / f"im{k + 1:05d}.jpg"
        if not image.is_file():
            continue
        xy, labelled = joints[:, :2, k] - 1.0, joints[:, 2, k] > 0.5  # MATLAB 1-based -> OpenCV pixel centres
        mapped, visible = _map_joints(xy, labelled, LSP14, LSP_TO_HUMANEVA15)
        if int(visible.sum()) < min_labelled:
            if skipped is not None:
                skipped.append({"source": "lspet", "person_id": k + 1, "labelled": int(visible.sum()),
                                "reason": f"< {min_labelled} labelled joints"})
            continue
        out.append(PhotoPerson(
            image_path=image, box=box_from_joints(xy, labelled), joints_2d=mapped, visible=visible,
            source="lspet", norm_length=_torso(mapped, visible), head_length=math.nan, person_id=k + 1,
        ))
    return out


def _finite_or_none(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def read_rgb(path: str | Path) -> np.ndarray:
    """Read a photo as (H, W, 3) uint8 RGB."""
    import cv2

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise FileNotFoundError(f"{path}: cannot read the image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


Detector = Callable[[np.ndarray, tuple], "Detection2D | None"]


def evaluate_photos(detector: Detector, persons: Sequence[PhotoPerson]) -> dict[str, Any]:
    """Run ``detector(rgb, box)`` on every person and collect what PCK needs.

    Args:
        detector: called with the (H, W, 3) uint8 RGB photo and the person's box
            (x0, y0, x1, y1) pixels; returns a :class:`Detection2D` (joints in full-image
            pixels) or ``None`` (no person: all 15 joints are misses).
        persons: from :func:`load_coco` / :func:`load_mpii`.

    Returns:
        ``{"pred": (N, 15, 2) (NaN where none), "gt": (N, 15, 2), "visible": (N, 15),
        "norm": (N,) torso lengths, "head_norm": (N,) head segments, "source": [N],
        "seconds": total detector time, "records": [per person: image, person_id, source, box,
        detected, low_confidence, reason, norm_length, head_length, errors_px (15, NaN where not
        scored), detection (Detection2D.to_dict() or None)]}``.
    """
    n = len(persons)
    pred = np.full((n, 15, 2), np.nan)
    gt = np.full((n, 15, 2), np.nan)
    visible = np.zeros((n, 15), dtype=bool)
    norm = np.full(n, np.nan)
    head_norm = np.full(n, np.nan)
    records: list[dict[str, Any]] = []
    images: dict[Path, np.ndarray] = {}
    seconds = 0.0
    for i, p in enumerate(persons):
        if p.image_path not in images:
            images = {p.image_path: read_rgb(p.image_path)}  # persons come grouped by image
        rgb = images[p.image_path]
        t0 = time.perf_counter()
        det = detector(rgb, p.box)
        seconds += time.perf_counter() - t0
        gt[i], visible[i], norm[i], head_norm[i] = p.joints_2d, p.visible, p.norm_length, p.head_length
        if det is not None:
            pred[i] = det.joints_2d
        err = np.where(p.visible, np.linalg.norm(pred[i] - gt[i], axis=1), np.nan)
        records.append({
            "image": str(p.image_path), "person_id": p.person_id, "source": p.source, "box": list(p.box),
            "detected": det is not None, "low_confidence": bool(det.low_confidence) if det else None,
            "reason": det.reason if det else "no person found", "norm_length": _finite_or_none(p.norm_length),
            "head_length": _finite_or_none(p.head_length),
            "errors_px": [None if not np.isfinite(e) else float(e) for e in err],
            "detection": det.to_dict() if det else None,
        })
    return {"pred": pred, "gt": gt, "visible": visible, "norm": norm, "head_norm": head_norm,
            "source": [p.source for p in persons], "seconds": seconds, "records": records}


def pck_rows(result: dict[str, Any], label: str) -> dict[str, dict[str, Any]]:
    """Table rows for one :func:`evaluate_photos` result: LSPET, COCO and MPII PCK@0.2 torso, MPII PCKh@0.5."""
    rows: dict[str, dict[str, Any]] = {}
    src = np.asarray(result["source"])
    for name in ("lspet", "coco", "mpii"):
        sel = src == name
        if not sel.any():
            continue
        args = (result["pred"][sel], result["gt"][sel], result["visible"][sel])
        rows[f"{label} {name.upper()} PCK@0.2 torso"] = group_pck(*args, result["norm"][sel], 0.2)
        if name == "mpii":
            rows[f"{label} MPII PCKh@0.5"] = group_pck(*args, result["head_norm"][sel], 0.5)
    return rows


def _front_end(name: str, model_dir: Path) -> Detector:
    """The detector callable of a front end (``parts`` / ``parts+selfocc`` load ``model_dir``)."""
    if name == "mediapipe":
        from pipeline.selfocc.front_end.mediapipe_pose import detect_mediapipe

        return detect_mediapipe
    if name in ("parts", "parts+selfocc"):
        from pipeline.selfocc.front_end.detect import detect_2d, load_front_end

        part_detector, pictorial = load_front_end(model_dir)
        return lambda rgb, box: detect_2d(rgb, name, box=box, detector=part_detector, pictorial=pictorial)
    raise SystemExit(f"unknown --front-end {name!r} (available: mediapipe, parts, parts+selfocc)")
