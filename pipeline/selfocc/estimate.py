"""Estimator A on one image: camera, 2D joints (given or detected) -> the estimate dict.

Used by ``python -m pipeline estimate --estimator selfocc`` (:mod:`pipeline.cli.selfocc`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from datagen.core.files import read_json
from pipeline.selfocc.stage3d.estimator import SelfOcc3D

#: Horizontal field of view (degrees) of the camera assumed when ``estimate`` gets no ``--camera``.
DEFAULT_HFOV_DEG = 55.0
#: A person whose 2D joints span fewer pixels than this (height) is flagged low-confidence.
MIN_PERSON_PX = 32.0
#: Joints with a score at or below this are flagged (``--joints-2d`` score 0 = not seen).
MIN_JOINT_SCORE = 0.0


class CliError(ValueError):
    """Bad command-line input; printed as one ``error:`` line, exit code 2."""


def default_camera(width: int, height: int, hfov_deg: float = DEFAULT_HFOV_DEG) -> dict[str, Any]:
    """The assumed pinhole camera of a ``width x height`` image: ``fx = fy = (W / 2) / tan(hfov / 2)``, centred.

    The principal point is the image centre ``((W - 1) / 2, (H - 1) / 2)`` (OpenCV pixel convention).
    """
    f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return {"model": "pinhole", "fx": f, "fy": f, "cx": (width - 1) / 2.0, "cy": (height - 1) / 2.0,
            "width": int(width), "height": int(height)}


def _read_camera(path: Path, width: int, height: int) -> dict[str, Any]:
    from datagen.core.cameras import CameraModelError, from_dict

    spec = read_json(path, CliError, "JSON camera spec (--camera)")
    if not isinstance(spec, dict):
        raise CliError(f"--camera {path}: must be a JSON object (a datagen.cameras spec)")
    spec = dict(spec)
    if isinstance(spec.get("camera"), dict):  # a label or an estimate file: take its camera
        spec = dict(spec["camera"])
    spec.setdefault("width", width)
    spec.setdefault("height", height)
    try:
        cam = from_dict(spec)
    except CameraModelError as exc:
        raise CliError(f"--camera {path}: {exc}") from None
    if cam.model != "pinhole":
        raise CliError(f"--camera {path}: field 'model' is {cam.model!r}; estimator A needs a pinhole camera")
    if (cam.width, cam.height) != (width, height):
        raise CliError(f"--camera {path}: fields 'width'/'height' are {cam.width}x{cam.height}, the image is "
                       f"{width}x{height}")
    out = cam.to_dict()
    for key in ("rig", "world_to_camera"):
        if spec.get(key) is not None:
            out[key] = spec[key]
    return out


def read_joints_2d(path: Path, joint_names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """``(J, 2)`` pixels (NaN = missing) and ``(J,)`` scores (1 when not given) from a ``--joints-2d`` JSON.

    Accepted: ``{"joints_2d": [[u, v] | null, ...], "scores": [...], "joint_names": [...]}`` (an
    estimate or a label works), or a bare ``[[u, v], ...]`` list in ``joint_names`` order.
    """
    obj = read_json(path, CliError, "JSON (--joints-2d)")
    if isinstance(obj, list):
        obj = {"joints_2d": obj}
    if not isinstance(obj, dict) or "joints_2d" not in obj:
        raise CliError(f"--joints-2d {path}: field 'joints_2d' missing")
    rows = obj["joints_2d"]
    names = obj.get("joint_names") or list(joint_names)
    if not isinstance(rows, list) or not isinstance(names, list) or len(rows) != len(names):
        raise CliError(f"--joints-2d {path}: field 'joints_2d' must be a list with one [u, v] per joint name "
                       f"({len(joint_names)} HumanEva-15 joints when 'joint_names' is absent)")
    scores_in = obj.get("scores")
    if scores_in is not None and (not isinstance(scores_in, list) or len(scores_in) != len(rows)):
        raise CliError(f"--joints-2d {path}: field 'scores' must have one value per joint")
    index = {str(n): i for i, n in enumerate(names)}
    missing_names = [n for n in joint_names if n not in index]
    if missing_names:
        raise CliError(f"--joints-2d {path}: field 'joint_names' lacks {missing_names}")
    pix = np.full((len(joint_names), 2), np.nan)
    scores = np.ones(len(joint_names))
    for j, name in enumerate(joint_names):
        r = rows[index[name]]
        if r is not None:
            try:
                uv = [float("nan") if v is None else float(v) for v in r]
            except (TypeError, ValueError):
                raise CliError(f"--joints-2d {path}: field 'joints_2d' entry for {name!r} is {r!r}, expected "
                               "[u, v] numbers or null") from None
            if len(uv) != 2:
                raise CliError(f"--joints-2d {path}: field 'joints_2d' entry for {name!r} has {len(uv)} values")
            pix[j] = uv
        if scores_in is not None:
            s = scores_in[index[name]]
            try:
                scores[j] = float("nan") if s is None else float(s)
            except (TypeError, ValueError):
                raise CliError(f"--joints-2d {path}: field 'scores' entry for {name!r} is {s!r}") from None
    return pix, scores


def estimate_dict(model: SelfOcc3D, rgb_shape: tuple[int, int], pixels: np.ndarray, scores: np.ndarray,
                  camera: dict[str, Any], camera_assumed: bool, front_end: str, image: str | None,
                  occluded: np.ndarray | None = None, reasons: Sequence[str] = (),
                  box: Sequence[float] | None = None, seconds_2d: float = 0.0) -> dict[str, Any]:
    """Lift ``pixels (15, 2)`` with the 3D stage and build the estimate-file dict (module docstring).

    Raises CliError for missing joints (NaN) or a 2D pose the 3D stage cannot lift; joints with a
    score <= :data:`MIN_JOINT_SCORE` and a person under :data:`MIN_PERSON_PX` pixels tall are
    lifted and flagged ``low_confidence`` with a ``reason``.
    """
    names = list(model.joint_names_)
    pixels = np.asarray(pixels, dtype=np.float64)
    scores = np.asarray(scores, dtype=np.float64)
    missing = [names[j] for j in range(len(names)) if not np.all(np.isfinite(pixels[j]))]
    if missing:
        raise CliError(f"2D joints {missing} are missing (null/NaN) in the {front_end} input; the 3D stage needs "
                       f"all {len(names)} joints")
    reasons = list(reasons)
    unseen = [names[j] for j in range(len(names)) if not (np.isfinite(scores[j]) and scores[j] > MIN_JOINT_SCORE)]
    if unseen:
        reasons.append(f"joints {unseen} have score 0 (not seen); their 2D positions are guesses")
    height = float(np.ptp(pixels[:, 1]))
    span = float(np.ptp(pixels, axis=0).max())
    if span < MIN_PERSON_PX:
        reasons.append(f"person is only {span:.1f} px tall/wide (< {MIN_PERSON_PX:.0f} px)")
    t0 = time.perf_counter()
    try:
        with np.errstate(all="ignore"):
            est = model.estimate(pixels, camera)
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        raise CliError(f"the 3D stage cannot lift these 2D joints: {exc}") from None
    t1 = time.perf_counter()
    j3 = np.asarray(est.joints_3d_cam, dtype=np.float64)
    if not np.all(np.isfinite(j3)):
        raise CliError("the 3D stage gave non-finite joints for these 2D joints (degenerate skeleton)")
    if np.any(j3[:, 2] <= 0):
        reasons.append("some 3D joints are behind the camera")
    W, H = rgb_shape[1], rgb_shape[0]
    cam = dict(camera)
    cam["width"], cam["height"] = int(W), int(H)
    n = model.n_views_
    out = est.to_estimate(image)
    out.update({
        "joints_2d": pixels.tolist(),
        "camera": cam,
        "scores": [float(s) if np.isfinite(s) else 0.0 for s in np.clip(scores, 0.0, 1.0)],
        "view": {"class": int(est.view), "azimuth_deg": 360.0 * est.view / n,
                 "posterior": [float(p) for p in est.view_posterior]},
        "occluded": [bool(o) for o in (occluded if occluded is not None else np.zeros(len(names), bool))],
        "front_end": front_end,
        "low_confidence": bool(reasons),
        "reason": "; ".join(reasons),
        "camera_assumed": bool(camera_assumed),
        "box": None if box is None else [float(v) for v in box],
        "person_height_px": height,
        "seconds": {"front_end": round(seconds_2d, 4), "stage3d": round(t1 - t0, 4),
                    **{f"stage3d_{k}": round(v, 4) for k, v in est.seconds.items()}},
    })
    return out


#: The 3D stage of the worker processes of :class:`LiftPool` (inherited through fork).
_POOL_MODEL: SelfOcc3D | None = None


def _lift_job(args: tuple[Any, ...]) -> dict[str, Any] | str:
    """:func:`estimate_dict` in a worker process; the reason (str) instead of a CliError."""
    assert _POOL_MODEL is not None
    try:
        return estimate_dict(_POOL_MODEL, *args)
    except CliError as exc:
        return str(exc)


class LiftPool:
    """The 3D stage (:func:`estimate_dict`, ~0.2 s a frame, almost all of it the TGP cascade) in ``workers``
    forked processes, so that the lifting of one frame runs while the front end detects the next.

    ``submit(args)`` takes :func:`estimate_dict`'s arguments after ``model``; its result's ``get()``
    is the estimate dict or the reason (str) the frame could not be lifted. The workers are started
    at construction (before MediaPipe starts its threads). ``workers <= 1`` lifts in this process.
    """

    def __init__(self, model: SelfOcc3D, workers: int) -> None:
        global _POOL_MODEL
        self.model = model
        self.pool = None
        if workers > 1:
            import multiprocessing

            _POOL_MODEL = model
            self.pool = multiprocessing.get_context("fork").Pool(int(workers))

    def submit(self, args: tuple[Any, ...]) -> Any:
        """Lift one frame (asynchronously with workers); ``.get()`` gives the estimate dict or a reason."""
        if self.pool is not None:
            return self.pool.apply_async(_lift_job, (args,))

        class _Done:
            def __init__(self, value: Any) -> None:
                self.value = value

            def get(self) -> Any:
                return self.value

        try:
            return _Done(estimate_dict(self.model, *args))
        except CliError as exc:
            return _Done(str(exc))

    def close(self) -> None:
        """Stop the workers (every batch has collected its results by then; after an error nothing is pending
        that is worth waiting for)."""
        if self.pool is not None:
            self.pool.terminate()
            self.pool.join()
            self.pool = None


__all__ = [
    "DEFAULT_HFOV_DEG", "LiftPool", "default_camera", "estimate_dict", "read_joints_2d"
]
