"""MediaPipe 2D front end for estimator A: BlazePose (33 landmarks) -> HumanEva-15.

Uses the legacy ``mediapipe.solutions.pose`` solution (static image mode, model_complexity=1,
i.e. ``pose_landmark_full.tflite`` + ``pose_detection.tflite``, both shipped inside the
mediapipe wheel: it runs offline). mediapipe is imported lazily, on the first call, so that
importing :mod:`pipeline.selfocc` (and anything in ``datagen``) never needs it. One ``Pose``
graph per ``min_detection_confidence`` is built per process and reused.

Mapping of the 33 BlazePose landmarks to HumanEva-15 (``datagen/mocap/skeletons/humaneva15.json``):

* limbs: the BlazePose shoulder/elbow/wrist/hip/knee/ankle of the same side (left = the
  person's left, as in BlazePose, COCO and the synthetic labels);
* ``pelvis`` = midpoint of the two hips (landmarks 23, 24), as the canonical ``pelvis``
  (midpoint of the hips, ``datagen/mocap/skeletons/canonical.json``);
* ``thorax`` = midpoint of the two shoulders (11, 12): HumanEva-15 ``thorax`` is canonical
  ``spine_upper`` = CMU ``Neck`` / ASF ``lowerneck`` start, the base of the neck between the
  shoulders;
* ``head`` = midpoint of the two ears (7, 8). The synthetic labels' ``head`` is the CMU
  ``Head`` joint (ASF ``head`` bone start = end of ``upperneck``): the top of the neck, where
  the skull sits on the spine, at about ear height and on the head's mid-line. The midpoint
  of the ears is at that height and on that line whatever the head's yaw (in profile both ears
  project near it). The nose would sit in front of it and the head top above it.
  The same choice is made for the COCO labels (:mod:`pipeline.selfocc.evaluation.photos`).

Pixels: OpenCV convention of the full input image ((0, 0) = centre of the top-left pixel).
MediaPipe's normalised landmark (x, y) spans the image edges ([0, 1] from the left edge of
the first column to the right edge of the last), so pixel u = x * W - 0.5, v = y * H - 0.5.

Scores: landmark ``visibility`` (MediaPipe's probability that the landmark is visible, in
[0, 1]); a derived joint (pelvis, thorax, head) takes the smaller score of its two landmarks.
"""

from __future__ import annotations

import threading
import warnings
from typing import Any

import numpy as np

from pipeline.selfocc.front_end.types import Detection2D

#: BlazePose landmark indices, per HumanEva-15 joint: one index, or two whose midpoint is used.
BLAZEPOSE_TO_HUMANEVA15: tuple[tuple[int, ...], ...] = (
    (23, 24),  # pelvis = mid-hips
    (11, 12),  # thorax = mid-shoulders
    (7, 8),    # head = mid-ears
    (11,), (13,), (15,),  # l_shoulder, l_elbow, l_wrist
    (12,), (14,), (16,),  # r_shoulder, r_elbow, r_wrist
    (23,), (25,), (27,),  # l_hip, l_knee, l_ankle
    (24,), (26,), (28,),  # r_hip, r_knee, r_ankle
)

#: Margin added on each side of a given box before cropping, as a fraction of the box size.
BOX_MARGIN = 0.25

#: A detection whose mean joint score is below this is flagged ``low_confidence``.
LOW_SCORE = 0.5

_LOCK = threading.Lock()
_POSES: dict[float, Any] = {}


def _pose(min_detection_confidence: float) -> Any:
    """The process-wide ``mediapipe.solutions.pose.Pose`` for this confidence (built lazily)."""
    key = float(min_detection_confidence)
    pose = _POSES.get(key)
    if pose is None:
        try:
            from mediapipe.python.solutions import pose as mp_pose
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError(
                "the MediaPipe front end needs mediapipe==0.10.21 installed with --no-deps "
                "(see requirements/bpy50.in); run scripts/setup.sh"
            ) from exc
        with warnings.catch_warnings():
            # protobuf 6 deprecates FieldDescriptor.label, which mediapipe 0.10.21's solution_base uses
            warnings.filterwarnings("ignore", message=r"label\(\) is deprecated", category=DeprecationWarning)
            pose = mp_pose.Pose(static_image_mode=True, model_complexity=1, enable_segmentation=False,
                                min_detection_confidence=key)
        _POSES[key] = pose
    return pose


def _crop_bounds(box: tuple[float, float, float, float], width: int, height: int,
                 margin: float) -> tuple[int, int, int, int]:
    """Integer pixel bounds [c0, c1) x [r0, r1) of ``box`` grown by ``margin``, clipped to the image."""
    x0, y0, x1, y1 = (float(v) for v in box)
    if not all(np.isfinite([x0, y0, x1, y1])) or x1 <= x0 or y1 <= y0:
        raise ValueError(f"detect_mediapipe: box must be finite (x0, y0, x1, y1) with x1 > x0, y1 > y0, got {box!r}")
    mx, my = margin * (x1 - x0), margin * (y1 - y0)
    c0 = max(0, int(np.floor(x0 - mx)))
    r0 = max(0, int(np.floor(y0 - my)))
    c1 = min(width, int(np.ceil(x1 + mx)) + 1)
    r1 = min(height, int(np.ceil(y1 + my)) + 1)
    if c1 - c0 < 2 or r1 - r0 < 2:
        raise ValueError(f"detect_mediapipe: box {box!r} lies outside the {width}x{height} image")
    return c0, r0, c1, r1


def landmarks_to_humaneva15(xy: np.ndarray, visibility: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Map 33 BlazePose landmarks (pixels, (33, 2)) and visibilities ((33,)) to HumanEva-15.

    Returns (joints (15, 2) pixels, scores (15,) in [0, 1]); see the module docstring.
    """
    xy = np.asarray(xy, dtype=np.float64)
    visibility = np.clip(np.asarray(visibility, dtype=np.float64), 0.0, 1.0)
    if xy.shape != (33, 2) or visibility.shape != (33,):
        raise ValueError(f"landmarks_to_humaneva15: want (33, 2) and (33,), got {xy.shape} and {visibility.shape}")
    joints = np.array([xy[list(ids)].mean(axis=0) for ids in BLAZEPOSE_TO_HUMANEVA15])
    scores = np.array([visibility[list(ids)].min() for ids in BLAZEPOSE_TO_HUMANEVA15])
    return joints, scores


def detect_mediapipe(rgb: np.ndarray, box: tuple[float, float, float, float] | None = None,
                     min_detection_confidence: float = 0.5, margin: float = BOX_MARGIN) -> Detection2D | None:
    """Detect one person's 2D pose with MediaPipe BlazePose and return it in HumanEva-15.

    Args:
        rgb: (H, W, 3) uint8 RGB image (not BGR).
        box: optional person box (x0, y0, x1, y1), pixels of ``rgb`` (OpenCV convention). When
            given, the image is cropped to the box grown by ``margin`` of its size on each side
            (clipped to the image) and the result is mapped back to full-image pixels.
        min_detection_confidence: MediaPipe's person detector threshold.
        margin: crop margin, fraction of the box width/height per side.

    Returns:
        A :class:`Detection2D` (``front_end="mediapipe"``, ``occluded`` all False), or ``None``
        when MediaPipe finds no person. ``low_confidence`` is set when the mean joint score is
        below :data:`LOW_SCORE` or, with a box, when fewer than half the joints fall inside the
        given box. In that last case (MediaPipe followed someone else standing in the margin) the
        crop is retried without margin and the result with more joints inside the box is kept.
    """
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"detect_mediapipe: rgb must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    height, width = rgb.shape[:2]
    if box is None:
        found = _run(rgb, (0, 0, width, height), min_detection_confidence)
        if found is None:
            return None
        joints, scores = found
        out_box = (float(joints[:, 0].min()), float(joints[:, 1].min()),
                   float(joints[:, 0].max()), float(joints[:, 1].max()))
        inside_frac = 1.0
    else:
        out_box = tuple(float(v) for v in box)
        found = _run(rgb, _crop_bounds(box, width, height, margin), min_detection_confidence)
        inside_frac = _inside(found[0], out_box) if found is not None else 0.0
        if inside_frac < 0.5 and margin > 0:
            # MediaPipe followed someone else in the margin (crowded photo): retry on the box alone
            retry = _run(rgb, _crop_bounds(box, width, height, 0.0), min_detection_confidence)
            if retry is not None and (found is None or _inside(retry[0], out_box) > inside_frac):
                found, inside_frac = retry, _inside(retry[0], out_box)
        if found is None:
            return None
        joints, scores = found

    reasons = []
    if float(scores.mean()) < LOW_SCORE:
        reasons.append(f"mean landmark visibility {scores.mean():.2f} < {LOW_SCORE}")
    if inside_frac < 0.5:
        reasons.append(f"only {round(15 * inside_frac)}/15 joints inside the given box")
    return Detection2D(joints_2d=joints, scores=scores, box=out_box, front_end="mediapipe",
                       occluded=np.zeros(15, dtype=bool), low_confidence=bool(reasons), reason="; ".join(reasons))


def _inside(joints: np.ndarray, box: tuple[float, ...]) -> float:
    """Fraction of the joints inside ``box`` (x0, y0, x1, y1)."""
    x0, y0, x1, y1 = box
    ok = (joints[:, 0] >= x0) & (joints[:, 0] <= x1) & (joints[:, 1] >= y0) & (joints[:, 1] <= y1)
    return float(ok.mean())


def _run(rgb: np.ndarray, bounds: tuple[int, int, int, int],
         min_detection_confidence: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Run BlazePose on ``rgb[r0:r1, c0:c1]``; HumanEva-15 joints in full-image pixels and scores."""
    c0, r0, c1, r1 = bounds
    crop = np.ascontiguousarray(rgb[r0:r1, c0:c1])
    with _LOCK:
        result = _pose(min_detection_confidence).process(crop)
    if result.pose_landmarks is None:
        return None
    lms = result.pose_landmarks.landmark
    ch, cw = crop.shape[:2]
    xy = np.array([[lm.x * cw - 0.5 + c0, lm.y * ch - 0.5 + r0] for lm in lms], dtype=np.float64)
    vis = np.array([lm.visibility for lm in lms], dtype=np.float64)
    return landmarks_to_humaneva15(xy, vis)
