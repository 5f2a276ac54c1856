"""Sequence files (bpy-free): an estimator's result on a video, what the add-on imports as an animated armature.

Format, one JSON object (``docs/sequence_file.md`` has the full contract)::

    {
      "sequence_version": 1,
      "estimator": "fisheye",               # as in estimate files
      "source": "/abs/clip.mp4",            # the video (or image-sequence pattern); absolute, or
                                            # relative to the sequence file's folder
      "fps": 30.0,                          # frames per second of the source
      "width": 256, "height": 256,          # pixels of every frame
      "frame_count": 300,                   # frames the source holds (frames[] has one entry each)
      "joint_names": [...], "parents": [...],
      "camera": {...},                      # the clip's camera (a datagen.core.cameras spec dict,
                                            # with width/height): what the add-on's camera gets
      "camera_source": "...",               # how it was obtained (given, assumed, median of N predictions)
      "smoothing": {"method": "savgol", "window": 9, "polyorder": 2} | null,
      "frames": [                           # one per source frame, in order
        {"frame": 0, "time_s": 0.0,         # 0-based index into the source, seconds
         "status": "ok",                    # ok | low_confidence | no_person | unreadable | bad_size
         "reason": "",
         ...estimate-file fields (estimate_file.ESTIMATE_FIELDS) when status is ok or low_confidence,
         "joints_2d_smoothed": [[u, v], ...] | null,      # only with smoothing; null in gaps
         "joints_3d_cam_smoothed": [[x, y, z], ...] | null}
      ]
    }

Raw ``joints_2d`` / ``joints_3d_cam`` are the estimator's per-frame values (never altered);
the smoothed ones sit next to them. A frame whose status is not ``ok`` is a **gap**: smoothing
does not cross it and its smoothed values are null (nothing is invented there);
``low_confidence`` frames keep their raw estimate for inspection.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from datagen.core.files import atomic_write_json, load_json
from datagen.dataset.estimate_file import EstimateFileError, validate_estimate

#: Version written into ``sequence_version``.
SEQUENCE_VERSION = 1
#: Top-level fields every sequence file has.
SEQUENCE_FIELDS = ("estimator", "source", "fps", "width", "height", "frame_count", "joint_names", "parents",
                   "camera", "frames")
#: Frame statuses: the first two carry an estimate, the others are gaps without one.
STATUSES = ("ok", "low_confidence", "no_person", "unreadable", "bad_size")
#: Statuses whose frame holds an estimate (joints).
WITH_ESTIMATE = ("ok", "low_confidence")


class SequenceFileError(EstimateFileError):
    """A sequence file is invalid; the message names the file, the frame and the field."""


def _frame_error(path: str | Path | None, k: int, exc: EstimateFileError) -> SequenceFileError:
    return SequenceFileError(f"frame {k}: {str(exc).split(': ', 1)[-1]}", path,
                             f"frames[{k}].{exc.field}" if exc.field else f"frames[{k}]")


def validate_sequence(seq: Any, path: str | Path | None = None) -> dict[str, Any]:
    """Check a sequence dict against the module docstring's format; return a normalised copy.

    Each frame with an estimate is checked as an estimate file (:func:`validate_estimate`) with the
    sequence's joint names and parents. Raises :class:`SequenceFileError` naming ``path``, the frame
    and the field.
    """
    if not isinstance(seq, Mapping):
        raise SequenceFileError(f"a sequence must be a JSON object, got {type(seq).__name__}", path)
    for key in SEQUENCE_FIELDS:
        if key not in seq:
            raise SequenceFileError(f"missing (required fields: {', '.join(SEQUENCE_FIELDS)})", path, key)
    version = seq.get("sequence_version", SEQUENCE_VERSION)
    if version != SEQUENCE_VERSION:
        raise SequenceFileError(f"is {version!r}; this PoseSynth reads version {SEQUENCE_VERSION}", path,
                                "sequence_version")
    out = dict(seq)
    out["sequence_version"] = SEQUENCE_VERSION
    fps = seq["fps"]
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not np.isfinite(fps) or fps <= 0:
        raise SequenceFileError(f"is {fps!r}, expected a positive number (frames per second)", path, "fps")
    for key in ("width", "height", "frame_count"):
        v = seq[key]
        if isinstance(v, bool) or not isinstance(v, int) or v < (0 if key == "frame_count" else 1):
            raise SequenceFileError(f"is {v!r}, expected a positive integer", path, key)
    frames = seq["frames"]
    if not isinstance(frames, list) or len(frames) != seq["frame_count"]:
        raise SequenceFileError(f"must be a list of frame_count = {seq['frame_count']} entries", path, "frames")
    # the shared skeleton and camera: validated once, as an estimate without per-frame data
    names = seq["joint_names"]
    probe = {"estimator": seq["estimator"], "image": None, "joint_names": names,
             "joints_3d_cam": [[0.0, 0.0, 1.0]] * (len(names) if isinstance(names, list) else 0),
             "joints_2d": None, "camera": seq["camera"], "scores": None, "parents": seq["parents"]}
    head = validate_estimate(probe, path)
    out["camera"], out["parents"] = head["camera"], head["parents"]
    if (head["camera"]["width"], head["camera"]["height"]) != (seq["width"], seq["height"]):
        raise SequenceFileError(f"is {head['camera']['width']}x{head['camera']['height']}, the frames "
                                f"{seq['width']}x{seq['height']}", path, "camera")
    clean = []
    for k, f in enumerate(frames):
        if not isinstance(f, Mapping) or f.get("frame") != k:
            raise SequenceFileError(f"frame {k}: must be an object with \"frame\": {k}", path, f"frames[{k}]")
        status = f.get("status")
        if status not in STATUSES:
            raise SequenceFileError(f"frame {k}: status {status!r} is not one of {STATUSES}", path,
                                    f"frames[{k}].status")
        g = dict(f)
        if status in WITH_ESTIMATE:
            try:
                g = validate_estimate({**g, "joint_names": names, "parents": head["parents"]}, path)
            except EstimateFileError as exc:
                raise _frame_error(path, k, exc) from None
            n = len(names)
            for key, shape in (("joints_2d_smoothed", (n, 2)), ("joints_3d_cam_smoothed", (n, 3))):
                if g.get(key) is not None:
                    a = np.asarray(g[key], dtype=np.float64)
                    if a.shape != shape or not np.all(np.isfinite(a)):
                        raise SequenceFileError(f"frame {k}: must be {shape} finite numbers or null", path,
                                                f"frames[{k}].{key}")
            g.pop("parents", None)
            g.pop("joint_names", None)
            g.pop("estimate_version", None)
        clean.append(g)
    out["frames"] = clean
    return out


def read_sequence(path: str | Path) -> dict[str, Any]:
    """Read and validate a sequence file; the dict has ``_path`` (absolute) for resolving ``source``."""
    path = Path(path)

    def fail(kind: str, _path: Path, exc: Exception) -> None:
        if kind == "missing":
            raise SequenceFileError("sequence file not found", path) from None
        if kind == "unreadable":
            raise SequenceFileError(f"cannot read the sequence file: {exc}", path) from None
        assert isinstance(exc, json.JSONDecodeError)
        raise SequenceFileError(f"not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}", path) from None

    out = validate_sequence(load_json(path, fail), path)
    out["_path"] = str(path.resolve())
    return out


def write_sequence(path: str | Path, seq: Mapping[str, Any]) -> Path:
    """Validate ``seq`` and write it to ``path`` atomically (temporary file + rename); return the path."""
    clean = {k: v for k, v in validate_sequence(seq, path).items() if not k.startswith("_")}
    return atomic_write_json(path, clean)


def is_sequence(obj: Mapping[str, Any]) -> bool:
    """Whether a parsed JSON object is a sequence file (has ``frames``) rather than an estimate file."""
    return isinstance(obj, Mapping) and "frames" in obj and "fps" in obj


def source_path(seq: Mapping[str, Any], base_dir: str | Path | None = None) -> Path | None:
    """The source video's path (absolute as given, or relative to ``base_dir`` / the file's folder)."""
    src = seq.get("source")
    if not src:
        return None
    p = Path(src).expanduser()
    if p.is_absolute():
        return p
    if base_dir is None and seq.get("_path"):
        base_dir = Path(seq["_path"]).parent
    return (Path(base_dir) if base_dir is not None else Path.cwd()) / p


def frame_joints(seq: Mapping[str, Any], smoothed: bool = True,
                 include_low_confidence: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The frames to animate and their joints: ``(frame indices (K,), joints (K, J, 3))``, metres, OpenCV camera.

    ``smoothed``: use ``joints_3d_cam_smoothed`` where the file has it (raw otherwise). Gap frames
    are left out; ``low_confidence`` frames too unless ``include_low_confidence`` (then their raw
    joints are used).
    """
    ks, js = [], []
    for f in seq["frames"]:
        status = f["status"]
        if status == "ok" or (include_low_confidence and status == "low_confidence"):
            value = f.get("joints_3d_cam_smoothed") if smoothed and status == "ok" else None
            ks.append(int(f["frame"]))
            js.append(np.asarray(value if value is not None else f["joints_3d_cam"], dtype=np.float64))
    J = len(seq["joint_names"])
    return np.asarray(ks, dtype=np.int64), (np.stack(js) if js else np.zeros((0, J, 3)))


__all__ = [
    "SEQUENCE_FIELDS",
    "SEQUENCE_VERSION",
    "STATUSES",
    "WITH_ESTIMATE",
    "SequenceFileError",
    "frame_joints",
    "is_sequence",
    "read_sequence",
    "source_path",
    "validate_sequence",
    "write_sequence",
]
