"""Estimator A's 2D front end: part-detector score maps + pictorial structures (+ self-occlusion).

    detector, pictorial = load_front_end("models/selfocc")     # part_detector.pt, pictorial.npz
    det = detect_2d(rgb, "parts+selfocc", box=(x0, y0, x1, y1), detector=detector, pictorial=pictorial)
    det.joints_2d        # (15, 2) pixels of the full image, HumanEva-15 order
    det.to_dict()

Front ends (:data:`pipeline.selfocc.front_end.types.FRONT_ENDS`):

* ``"parts"``: the :class:`~pipeline.selfocc.front_end.part_detector.PartDetector`'s score maps on a square
  crop around the box, then exact max-sum pictorial-structures inference
  (:func:`pipeline.selfocc.front_end.pictorial.infer` with ``self_occlusion=False``).
* ``"parts+selfocc"``: the same with paper A's self-occlusion step (k = 5, sigma = 0.15).
* ``"mediapipe"``: delegates to ``pipeline.selfocc.front_end.mediapipe_pose.detect_mediapipe(rgb, box=box)``
  (imported only when asked for).

Score maps (:func:`score_maps`) are ``log(max(heatmap, 1e-3))``: the detector is trained towards
unit-peak Gaussians, so a part's map is ~0 at its peak and floors at log(1e-3) = -6.9 far from
any evidence (the floor keeps every cell finite and bounds what one bad part can cost; the
springs of :class:`~pipeline.selfocc.front_end.pictorial.PictorialModel` are Gaussian log-densities in
cells, so the two terms are on the same log scale).

Coordinates (exact, no rounding other than the pictorial inference's integer cells):
map cell c -> crop pixel ``(c + 0.5) * 4 - 0.5`` (the convention of
``pipeline.common.heatmaps.heatmap_targets`` / ``pipeline.common.heatmaps.heatmap_to_pixels``) ->
full-image pixel through the inverse of the crop affine
(:func:`~pipeline.selfocc.front_end.crops.crop_transform`). The pictorial inference returns
integer cells; each part not flagged occluded is then moved a quarter cell towards its higher
heatmap neighbour on each axis (the usual Simple-Baselines sub-cell refinement, 1 crop pixel).
Pixels are in the OpenCV convention ((0, 0) = centre of the top-left pixel) of the full image.

Confidence: ``scores`` are the detector's heatmap values at the chosen cells, clipped to [0, 1].
``low_confidence`` is set, with a ``reason``, when

* the mean part score is below :data:`LOW_CONFIDENCE_THRESHOLD`
  (0.56, measured on ``out/selfocc_test``: the 5th percentile of the per-image mean score of
  the trained detector with ground-truth boxes; see the constant),
* the image under the box is blank (all values within :data:`BLANK_RANGE` grey levels), or
* the box is less than :data:`MIN_BOX_HEIGHT_PX` pixels tall.

The detection is still returned in those cases.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from datagen.dataset.reader import read_image
from pipeline.selfocc.front_end.crops import apply_affine, cells_to_crop, crop_transform, invert_affine, warp_crop
from pipeline.selfocc.front_end.part_detector import PartDetector, load_part_detector
from pipeline.selfocc.front_end.types import FRONT_ENDS, NUM_JOINTS, Detection2D

#: Heatmap floor of the log-score maps.
SCORE_FLOOR = 1e-3
#: Mean part score under which a detection is flagged low-confidence. Measured with
#: ``python -m pipeline.selfocc.part_detector pck --model-dir models/selfocc --data out/selfocc_test``
#: ("threshold" in its output: the 5th percentile of the per-image mean score over the 60 test
#: images with ground-truth boxes, front end "parts"): 0.565 for the model trained on
#: out/selfocc_train (median 0.66, 1st percentile 0.52; a uniform grey image scores 0.12).
#: Re-measure after retraining the detector.
LOW_CONFIDENCE_THRESHOLD = 0.56
#: Boxes shorter than this (full-image pixels) are flagged low-confidence.
MIN_BOX_HEIGHT_PX = 32.0
#: An image region whose values span at most this many grey levels (0..255) is blank.
BLANK_RANGE = 2
#: Paper A's self-occlusion parameters (section 3.1).
SELFOCC_K = 5
SELFOCC_SIGMA = 0.15


def _as_rgb(rgb: np.ndarray | str | Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB from an array or an image file (``read_image``: DatasetError naming the file)."""
    if isinstance(rgb, (str, Path)):
        return read_image(rgb)
    a = np.asarray(rgb)
    if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"detect_2d: expected an (H, W, 3) RGB image, got shape {a.shape}")
    if a.dtype != np.uint8:
        raise ValueError(f"detect_2d: expected a uint8 RGB image, got dtype {a.dtype}")
    return a


def whole_image_box(rgb: np.ndarray) -> tuple[float, float, float, float]:
    """The box of the whole image, (-0.5, -0.5, W - 0.5, H - 0.5) (pixel edges, OpenCV convention)."""
    H, W = rgb.shape[:2]
    return -0.5, -0.5, W - 0.5, H - 0.5


def _crop_of(detector: PartDetector, rgb: np.ndarray,
             box: Sequence[float] | None) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float, float]]:
    c = detector.config
    if box is None:
        b = whole_image_box(rgb)
        M = crop_transform(b, c.input_size, 0.0)  # the whole image, no margin
    else:
        b = tuple(float(v) for v in box)  # type: ignore[assignment]
        M = crop_transform(b, c.input_size, c.margin)
        H, W = rgb.shape[:2]
        if b[2] <= -0.5 or b[0] >= W - 0.5 or b[3] <= -0.5 or b[1] >= H - 0.5:
            raise ValueError(f"detect_2d: box {b} does not overlap the {W}x{H} image")
    return warp_crop(rgb, M, c.input_size), M, b  # type: ignore[return-value]


def _heatmaps(detector: PartDetector, rgb: np.ndarray,
              box: Sequence[float] | None) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float, float]]:
    crop, M, b = _crop_of(detector, rgb, box)
    return detector.heatmaps(crop)[0].astype(np.float64), M, b


def score_maps(detector: PartDetector, rgb: np.ndarray | str | Path,
               box: Sequence[float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Log-score maps of the 15 parts and the crop affine.

    Args:
        detector: a trained part detector.
        rgb: (H, W, 3) uint8 RGB image or an image file.
        box: person box (x0, y0, x1, y1), full-image pixels; None = the whole image (no margin).

    Returns:
        ``(maps, affine)``: (15, 32, 32) float64 ``log(max(heatmap, 1e-3))`` (cell [j, y, x]),
        and the 2x3 affine mapping full-image pixels to crop pixels.
    """
    hm, M, _ = _heatmaps(detector, _as_rgb(rgb), box)
    return np.log(np.maximum(hm, SCORE_FLOOR)), M


def _refine(hm: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Quarter-cell shift of integer cells (J, 2) towards the higher neighbour of each heatmap (J, h, w)."""
    J, h, w = hm.shape
    out = cells.astype(np.float64).copy()
    for j in range(J):
        x, y = int(cells[j, 0]), int(cells[j, 1])
        if 0 < x < w - 1:
            out[j, 0] += 0.25 * np.sign(hm[j, y, x + 1] - hm[j, y, x - 1])
        if 0 < y < h - 1:
            out[j, 1] += 0.25 * np.sign(hm[j, y + 1, x] - hm[j, y - 1, x])
    return out


def detect_2d(rgb: np.ndarray | str | Path, front_end: str, box: Sequence[float] | None = None,
              detector: PartDetector | None = None, pictorial: Any = None,
              threshold: float = LOW_CONFIDENCE_THRESHOLD, unary_weight: float = 1.0,
              double_count: bool = False) -> Detection2D:
    """One person's 2D pose (HumanEva-15) with the chosen front end.

    Args:
        rgb: (H, W, 3) uint8 RGB image, or an image file (unreadable -> ``DatasetError`` naming it).
        front_end: ``"parts"``, ``"parts+selfocc"`` or ``"mediapipe"``.
        box: person box (x0, y0, x1, y1) in full-image pixels (a COCO box via
            ``part_detector.box_from_coco``, MPII centre/scale via ``box_from_mpii``, a rendered
            sample's joints via ``box_from_joints``); None = the whole image.
        detector, pictorial: from :func:`load_front_end` (needed by the ``parts`` front ends).
        threshold: mean part score under which the result is flagged ``low_confidence``.
        unary_weight: factor on the log-score maps relative to the springs in the pictorial
            inference (1: both are log-likelihoods).
        double_count: make the part scores deliberately weak in paper A's way (:func:`double_counted`:
            a left part fires on the right limb as strongly as on its own, and blurred), the setting
            in which its self-occlusion step is meant to help (an ablation, not for use).

    Returns:
        :class:`~pipeline.selfocc.front_end.types.Detection2D` in full-image pixels.
    """
    if front_end not in FRONT_ENDS:
        raise ValueError(f"detect_2d: front_end={front_end!r} must be one of {FRONT_ENDS}")
    if front_end == "mediapipe":
        from pipeline.selfocc.front_end.mediapipe_pose import detect_mediapipe

        return detect_mediapipe(rgb, box=box)
    if detector is None or pictorial is None:
        raise ValueError(f"detect_2d: front end {front_end!r} needs the part detector and the pictorial model "
                         "(detector, pictorial = load_front_end(model_dir))")
    from pipeline.selfocc.front_end.pictorial import infer

    image = _as_rgb(rgb)
    hm, M, b = _heatmaps(detector, image, box)
    if double_count:
        hm = double_counted(hm)
    maps = np.log(np.maximum(hm, SCORE_FLOOR))
    res = infer(maps, pictorial, self_occlusion=front_end == "parts+selfocc", k=SELFOCC_K, sigma=SELFOCC_SIGMA,
                unary_weight=unary_weight)
    cells = np.asarray(res.joints, dtype=np.float64)
    ij = cells.astype(np.int64)
    scores = np.clip(hm[np.arange(NUM_JOINTS), ij[:, 1], ij[:, 0]], 0.0, 1.0)
    occluded = np.asarray(res.occluded, dtype=bool)
    refined = np.where(occluded[:, None], cells, _refine(hm, ij))
    joints = apply_affine(invert_affine(M), cells_to_crop(refined, detector.config))
    reasons = []
    mean_score = float(scores.mean())
    if mean_score < threshold:
        reasons.append(f"mean part score {mean_score:.3f} < {threshold:.3f}")
    H, W = image.shape[:2]
    x0, y0 = max(0, int(np.floor(b[0] + 0.5))), max(0, int(np.floor(b[1] + 0.5)))
    x1, y1 = min(W, int(np.ceil(b[2] + 0.5))), min(H, int(np.ceil(b[3] + 0.5)))
    region = image[y0:max(y1, y0 + 1), x0:max(x1, x0 + 1)]
    if region.size and int(region.max()) - int(region.min()) <= BLANK_RANGE:
        reasons.append("blank image (no contrast under the box)")
    if b[3] - b[1] < MIN_BOX_HEIGHT_PX:
        reasons.append(f"box is {b[3] - b[1]:.1f} px tall (< {MIN_BOX_HEIGHT_PX:.0f} px)")
    return Detection2D(joints_2d=joints, scores=scores, box=b, front_end=front_end, occluded=occluded,
                       low_confidence=bool(reasons), reason="; ".join(reasons))


#: Blur (heatmap cells) of :func:`double_counted`'s weak scores.
DOUBLE_COUNT_SIGMA = 1.5


def double_counted(heatmaps: np.ndarray, sigma: float = DOUBLE_COUNT_SIGMA) -> np.ndarray:
    """Weak, double-counting part scores from the part detector's (15, h, w) heatmaps: each left/right
    part's map is the maximum of its own and its mirror part's (a detector that cannot tell the left
    limb from the right, like paper A's HOG part templates, scores both limbs alike), then Gaussian
    blurred by ``sigma`` cells (coarser localisation). Centre parts (head, neck, pelvis) are only
    blurred."""
    import cv2

    from datagen.mocap import load_target
    from pipeline.common.mirror import mirror_permutation
    from pipeline.selfocc.front_end.part_detector import JOINT_SET

    hm = np.asarray(heatmaps, dtype=np.float32)
    both = np.maximum(hm, hm[mirror_permutation(list(load_target(JOINT_SET).joint_names))])
    return np.stack([cv2.GaussianBlur(m, (0, 0), sigma) for m in both])


def load_front_end(model_dir: str | Path) -> tuple[PartDetector, Any]:
    """(detector, pictorial model) from ``model_dir/part_detector.pt`` (+ .json) and ``model_dir/pictorial.npz``.

    Raises ``PartDetectorCheckpointError`` for a bad detector file and ValueError naming
    ``pictorial.npz`` when it is missing or unreadable.
    """
    from pipeline.selfocc.front_end.pictorial_model import PictorialModel

    d = Path(model_dir)
    detector = load_part_detector(d / "part_detector.pt")
    npz = d / "pictorial.npz"
    if not npz.is_file():
        raise ValueError(f"{npz}: pictorial model not found (train_part_detector writes it next to the detector)")
    try:
        with np.load(npz, allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
        model = PictorialModel.from_arrays(arrays)
    except (OSError, ValueError, KeyError, EOFError) as exc:
        raise ValueError(f"{npz}: not a readable pictorial model: {exc}") from None
    if model.n_joints != detector.config.num_joints:
        raise ValueError(f"{npz}: {model.n_joints} joints, the detector has {detector.config.num_joints}")
    return detector, model


__all__ = [
    "BLANK_RANGE", "LOW_CONFIDENCE_THRESHOLD", "MIN_BOX_HEIGHT_PX", "SCORE_FLOOR", "detect_2d", "load_front_end",
    "score_maps", "whole_image_box"
]
