"""Estimate files (bpy-free): what an estimator writes and the add-on imports as an armature.

Format (DESIGN.md "Estimate file"), one JSON object::

    {
      "estimate_version": 1,              # written by write_estimate (optional when reading)
      "estimator": "selfocc",             # non-empty string ("ground_truth" for labels, see below)
      "image": "images/00000000.png",     # the input image: absolute, or relative to the estimate
                                          # file's folder; null when there is none
      "joint_names": ["pelvis", ...],     # J unique names
      "joints_2d": [[u, v], ...],         # J x 2 pixels (OpenCV: (0, 0) = centre of the top-left
                                          # pixel), or null
      "joints_3d_cam": [[x, y, z], ...],  # J x 3 metres, OpenCV camera frame of the input image
                                          # (x right, y down, z forward)
      "camera": {...},                    # a datagen.core.cameras spec dict with width and height,
                                          # optionally "world_to_camera" (4x4 rigid, OpenCV) and "rig"
      "scores": [s, ...],                 # J finite confidences (estimator defined; 1 = sure), or null
      "parents": [-1, 0, ...]             # optional: J parent indices (-1 = root); needed for joint
                                          # sets that are not one of the known skeletons
    }

Other keys are allowed and kept (like labels, extra fields are welcome).

Skeletons: without ``parents``, the hierarchy comes from the known joint sets — the
canonical set (:func:`datagen.mocap.canonical_parents`) and every target set in
``datagen/mocap/skeletons/*.json`` (``xr_egopose16``, ``humaneva15``, ...). A subset of a known
set (any order) works too: each joint's parent is its nearest ancestor that is present.

:func:`estimate_from_label` turns a dataset label into an estimate (estimator
``"ground_truth"``), which makes round trips dataset -> estimate -> Blender testable.
:func:`run_estimator` runs an estimator out of process (``python -m pipeline estimate``, an
argument list, no shell) in another Python environment and reads its estimate back.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from datagen.core.cameras import CameraModel, CameraModelError, from_dict
from datagen.core.files import atomic_write_json, load_json

#: Version written into ``estimate_version``.
ESTIMATE_VERSION = 1
#: The contract fields (DESIGN.md), all required; ``image``, ``joints_2d`` and ``scores`` may be null.
ESTIMATE_FIELDS = ("estimator", "image", "joint_names", "joints_2d", "joints_3d_cam", "camera", "scores")
#: Estimator name of estimates made from dataset labels.
GROUND_TRUTH = "ground_truth"
#: Largest deviation of world_to_camera's rotation from orthonormal that is accepted.
RIGID_TOLERANCE = 1e-6


class EstimateFileError(ValueError):
    """An estimate file (or dict) is invalid; the message names the file and the field.

    Attributes:
        path: the file (or ``"<estimate>"`` for a dict without one).
        field: the offending field (dotted for nested ones, e.g. ``camera.world_to_camera``), or None.
    """

    def __init__(self, message: str, path: str | Path | None = None, field: str | None = None) -> None:
        self.path = str(path) if path is not None else "<estimate>"
        self.field = field
        where = f"{self.path}: field {field!r}: " if field else f"{self.path}: "
        super().__init__(where + message)


# --------------------------------------------------------------------------- skeletons


@lru_cache(maxsize=1)
def known_skeletons() -> dict[str, tuple[tuple[str, ...], tuple[int, ...]]]:
    """The known joint sets: ``{name: (joint names, parent indices)}`` (-1 = root).

    ``canonical`` first, then every target set of ``datagen/mocap/skeletons`` (and
    ``$POSESYNTH_SKELETON_DIR``) in name order.
    """
    from datagen import mocap

    out: dict[str, tuple[tuple[str, ...], tuple[int, ...]]] = {
        "canonical": (tuple(mocap.canonical_joints()), tuple(mocap.canonical_parents()))}
    for name in sorted(mocap.list_mappings(kind="target")):
        target = mocap.load_target(name)
        out[target.name] = (tuple(target.joint_names), tuple(target.parents))
    return out


def skeleton_parents(joint_names: Sequence[str], path: str | Path | None = None) -> list[int]:
    """Parent index of each of ``joint_names`` (-1 for roots) from the known joint sets.

    An exact set (any order) is preferred; otherwise the first known set (canonical first) that
    contains every name, where each joint's parent is its nearest present ancestor. Raises
    EstimateFileError (field ``joint_names``) when no known set contains them all.
    """
    names = list(joint_names)
    wanted = set(names)
    sets = known_skeletons()
    exact = [k for k, (n, _) in sets.items() if set(n) == wanted]
    containing = [k for k, (n, _) in sets.items() if wanted <= set(n)]
    choice = (exact or containing or [None])[0]
    if choice is None:
        best = min(sets, key=lambda k: len(wanted - set(sets[k][0])))
        unknown = sorted(wanted - set(sets[best][0]))
        raise EstimateFileError(
            f"joints {unknown} are not in any known skeleton ({', '.join(sets)}); give a 'parents' list "
            f"(one parent index per joint, -1 for the root) in the estimate file", path, "joint_names")
    known_names, known_parents = sets[choice]
    index = {n: i for i, n in enumerate(known_names)}
    position = {n: i for i, n in enumerate(names)}
    parents = []
    for name in names:
        p = known_parents[index[name]]
        while p >= 0 and known_names[p] not in position:
            p = known_parents[p]
        parents.append(position[known_names[p]] if p >= 0 else -1)
    return parents


def _check_parents(parents: Any, n: int, path: str | Path | None) -> list[int]:
    if (not isinstance(parents, list) or len(parents) != n
            or not all(isinstance(p, int) and not isinstance(p, bool) and -1 <= p < n for p in parents)):
        raise EstimateFileError(f"must be a list of {n} integers in [-1, {n - 1}] (-1 = root)", path, "parents")
    for start in range(n):  # every chain must reach a root
        seen, j = set(), start
        while j >= 0:
            if j in seen:
                raise EstimateFileError(f"joint {start} is on a cycle", path, "parents")
            seen.add(j)
            j = parents[j]
    return list(parents)


# --------------------------------------------------------------------------- validation


def _matrix(value: Any, shape: tuple[int, ...], path: str | Path | None, field: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise EstimateFileError(f"must be a {' x '.join(map(str, shape))} list of numbers", path, field) from None
    if isinstance(value, (str, bytes)) or a.shape != shape:
        per_joint = "" if field.startswith("camera.") else " (one entry per joint name)"
        raise EstimateFileError(f"has shape {a.shape}, expected {shape}{per_joint}", path, field)
    if not np.all(np.isfinite(a)):
        raise EstimateFileError("holds NaN or infinite values", path, field)
    return a


def _check_rigid(T: np.ndarray, path: str | Path | None) -> None:
    field = "camera.world_to_camera"
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-12):
        raise EstimateFileError(f"last row is {T[3].tolist()}, expected [0, 0, 0, 1]", path, field)
    R = T[:3, :3]
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    if err > RIGID_TOLERANCE or np.linalg.det(R) <= 0:
        raise EstimateFileError(f"the rotation part is not a proper rotation (orthonormality error {err:.2e}, "
                                f"det {np.linalg.det(R):.6f}); world_to_camera must be rigid (OpenCV)", path, field)


def validate_estimate(est: Any, path: str | Path | None = None) -> dict[str, Any]:
    """Check an estimate dict against the format of the module docstring; return a normalised copy.

    The copy has plain lists of floats, ``parents`` filled in (from the known skeletons when
    absent) and ``estimate_version``. Raises EstimateFileError naming ``path`` and the field.
    """
    if not isinstance(est, Mapping):
        raise EstimateFileError(f"an estimate must be a JSON object, got {type(est).__name__}", path)
    for key in ESTIMATE_FIELDS:
        if key not in est:
            raise EstimateFileError(f"missing (required fields: {', '.join(ESTIMATE_FIELDS)})", path, key)
    out = dict(est)
    version = out.get("estimate_version", ESTIMATE_VERSION)
    if version != ESTIMATE_VERSION:
        raise EstimateFileError(f"is {version!r}; this PoseSynth reads version {ESTIMATE_VERSION}", path,
                                "estimate_version")
    out["estimate_version"] = ESTIMATE_VERSION
    if not isinstance(est["estimator"], str) or not est["estimator"].strip():
        raise EstimateFileError(f"is {est['estimator']!r}, expected a non-empty string", path, "estimator")
    image = est["image"]
    if image is not None and (not isinstance(image, str) or not image):
        raise EstimateFileError(f"is {image!r}, expected a path string or null", path, "image")
    names = est["joint_names"]
    if (not isinstance(names, list) or not names
            or not all(isinstance(s, str) and s for s in names)):
        raise EstimateFileError("must be a non-empty list of non-empty strings", path, "joint_names")
    dup = sorted({s for s in names if names.count(s) > 1})
    if dup:
        raise EstimateFileError(f"duplicate names {dup}", path, "joint_names")
    n = len(names)
    out["joints_3d_cam"] = _matrix(est["joints_3d_cam"], (n, 3), path, "joints_3d_cam").tolist()
    if est["joints_2d"] is not None:
        out["joints_2d"] = _matrix(est["joints_2d"], (n, 2), path, "joints_2d").tolist()
    if est["scores"] is not None:
        out["scores"] = _matrix(est["scores"], (n,), path, "scores").tolist()
    out["camera"] = _validate_camera(est["camera"], path)
    if "parents" in est and est["parents"] is not None:
        out["parents"] = _check_parents(est["parents"], n, path)
    else:
        out["parents"] = skeleton_parents(names, path)
    return out


def _validate_camera(cam: Any, path: str | Path | None) -> dict[str, Any]:
    if not isinstance(cam, Mapping):
        raise EstimateFileError("must be an object (a datagen.core.cameras spec dict)", path, "camera")
    cam = dict(cam)
    for key in ("width", "height"):
        v = cam.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
            raise EstimateFileError(f"is {v!r}, expected a positive integer (pixels of the input image)", path,
                                    f"camera.{key}")
    try:
        from_dict(cam)
    except CameraModelError as exc:
        raise EstimateFileError(str(exc), path, "camera") from None
    if cam.get("world_to_camera") is not None:
        T = _matrix(cam["world_to_camera"], (4, 4), path, "camera.world_to_camera")
        _check_rigid(T, path)
        cam["world_to_camera"] = T.tolist()
    return cam


# --------------------------------------------------------------------------- I/O


def read_estimate(path: str | Path) -> dict[str, Any]:
    """Read and validate an estimate file (see :func:`validate_estimate`).

    The returned dict has ``_path`` (the file, absolute) for resolving a relative ``image``;
    EstimateFileError names the file and the field.
    """
    path = Path(path)

    def fail(kind: str, _path: Path, exc: Exception) -> None:
        if kind == "missing":
            raise EstimateFileError("estimate file not found", path) from None
        if kind == "unreadable":
            raise EstimateFileError(f"cannot read the estimate file: {exc}", path) from None
        assert isinstance(exc, json.JSONDecodeError)
        raise EstimateFileError(f"not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}", path) from None

    data = load_json(path, fail)
    out = validate_estimate(data, path)
    out["_path"] = str(path.resolve())
    return out


def write_estimate(path: str | Path, est: Mapping[str, Any]) -> Path:
    """Validate ``est`` and write it to ``path`` atomically (temporary file + rename); return the path."""
    clean = {k: v for k, v in validate_estimate(est, path).items() if not k.startswith("_")}
    return atomic_write_json(path, clean)


def load(source: str | Path | Mapping[str, Any]) -> dict[str, Any]:
    """An estimate from a file path or a dict, validated (a dict keeps its ``_path`` if it has one)."""
    if isinstance(source, Mapping):
        out = validate_estimate(source, source.get("_path"))
        if source.get("_path"):
            out["_path"] = source["_path"]
        return out
    return read_estimate(source)


# --------------------------------------------------------------------------- accessors


def joints_3d_cam(est: Mapping[str, Any]) -> np.ndarray:
    """(J, 3) joints, metres, OpenCV camera frame."""
    return np.asarray(est["joints_3d_cam"], dtype=np.float64)


def camera_model(est: Mapping[str, Any]) -> CameraModel:
    """The estimate's camera as a :class:`datagen.core.cameras.CameraModel`."""
    return from_dict(dict(est["camera"]))


def world_to_camera(est: Mapping[str, Any]) -> np.ndarray | None:
    """The 4x4 OpenCV world-to-camera of the estimate's camera, or None when it has none."""
    T = est["camera"].get("world_to_camera")
    return None if T is None else np.asarray(T, dtype=np.float64)


def image_path(est: Mapping[str, Any], base_dir: str | Path | None = None) -> Path | None:
    """The input image's path: absolute as given, or relative to ``base_dir`` (default: the folder of
    the estimate file it was read from, else the working directory); None without an image."""
    image = est.get("image")
    if not image:
        return None
    p = Path(image).expanduser()
    if p.is_absolute():
        return p
    if base_dir is None and est.get("_path"):
        base_dir = Path(est["_path"]).parent
    return (Path(base_dir) if base_dir is not None else Path.cwd()) / p


# --------------------------------------------------------------------------- from labels


def estimate_from_label(label: Mapping[str, Any], dataset_dir: str | Path | None = None) -> dict[str, Any]:
    """A dataset label as an estimate file dict (estimator ``"ground_truth"``, scores 1).

    ``image``: the label's image path, made absolute with ``dataset_dir`` when given (a label's
    paths are relative to its dataset folder). The camera keeps its ``world_to_camera`` and
    ``rig``; extra fields ``label_id``, ``visibility`` and ``joints_3d_world`` are kept for checks.
    """
    image = label.get("image")
    if image and dataset_dir is not None:
        image = str((Path(dataset_dir) / image).resolve())
    names = list(label["joint_names"])
    est = {
        "estimate_version": ESTIMATE_VERSION,
        "estimator": GROUND_TRUTH,
        "image": image or None,
        "joint_names": names,
        "joints_2d": [list(map(float, p)) for p in label["joints_2d"]],
        "joints_3d_cam": [list(map(float, p)) for p in label["joints_3d_cam"]],
        "camera": dict(label["camera"]),
        "scores": [1.0] * len(names),
        "label_id": label.get("id"),
    }
    if "visibility" in label:
        est["visibility"] = list(label["visibility"])
    if "joints_3d_world" in label:
        est["joints_3d_world"] = [list(map(float, p)) for p in label["joints_3d_world"]]
    return validate_estimate(est)

__all__ = [
    "ESTIMATE_FIELDS",
    "GROUND_TRUTH",
    "EstimateFileError",
    "camera_model",
    "estimate_from_label",
    "image_path",
    "joints_3d_cam",
    "known_skeletons",
    "load",
    "read_estimate",
    "skeleton_parents",
    "validate_estimate",
    "world_to_camera",
    "write_estimate",
]
