"""Dataset on disk (bpy-free): write samples atomically, read and verify datasets.

Layout (DESIGN.md "Dataset on disk"; paths in a label are relative to ``OUT``)::

    OUT/manifest.json      format "posesynth-dataset", version, resolved config, seed, num_samples,
                           code_version, blender_version, joint_names, camera_models, part_names, created
    OUT/images/ID.png      8-bit sRGB colour image
    OUT/depth/ID.exr       float32 OpenEXR, one channel ("Y", as OpenCV names a single channel):
                           OpenCV camera z of the surface (metres), 0 where there is no surface
    OUT/depth/ID_ray.exr   optional, same format: metres from the optical centre along the pixel's
                           ray, 0 where there is no surface (label field ``depth_ray``)
    OUT/masks/ID.png       uint8 single channel: 0 background, else 1 + body part id (manifest part_names)
    OUT/labels/ID.json     the label (:mod:`datagen.dataset.labels`), written last

``ID`` is :func:`datagen.dataset.sampling.sample_id` (8 digits). Every file is written atomically
(temporary file in the same folder + rename, :mod:`datagen.core.files`) and the label last, so a
sample is *done* exactly when its label exists (resume = skip :func:`existing_ids`); a run
killed mid-sample leaves no label, and at most a ``.ID.*.tmp.*`` temporary file that
:func:`remove_temp_files` clears.

Conventions of the files: pixels in the OpenCV convention ((0, 0) is the centre of the
top-left pixel), camera frame OpenCV (x right, y down, z forward), metres.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from datagen.core.files import load_json
from datagen.dataset.layout import (
    _ID_RE,
    CAMERA_FIELDS,
    LABEL_FIELDS,
    LABELS_DIR,
    MANIFEST_NAME,
    SAMPLE_FILES,
    DatasetError,
    _validate_manifest,
    is_temp_file,
    label_path,
    relative_to_root,
    temp_files,
)

# --------------------------------------------------------------------------- reading


def _read_json(path: Path, what: str) -> Any:
    def fail(kind: str, _path: Path, exc: Exception) -> None:
        if kind == "missing":
            raise DatasetError(f"{what} not found", path) from None
        if kind == "unreadable":
            raise DatasetError(f"cannot read the {what}: {exc}", path) from None
        assert isinstance(exc, json.JSONDecodeError)
        raise DatasetError(f"the {what} is not valid JSON (truncated or corrupt?): {exc.msg} at line {exc.lineno}, "
                           f"column {exc.colno}", path) from None

    return load_json(path, fail)


def read_manifest(out_dir: str | Path) -> dict[str, Any]:
    """Read and validate ``OUT/manifest.json``; DatasetError names the file and the field."""
    path = Path(out_dir) / MANIFEST_NAME
    manifest = _read_json(path, "manifest")
    _validate_manifest(manifest, path)
    return manifest


def _number_list(label: Mapping[str, Any], key: str, width: int | None, n: int, path: Path) -> None:
    v = label[key]
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise DatasetError("must be a list of numbers", path, key) from None
    want = (n,) if width is None else (n, width)
    if a.shape != want:
        raise DatasetError(f"has shape {a.shape}, expected {want} (one entry per joint name)", path, key)


def validate_label(label: Any, path: str | Path) -> dict[str, Any]:
    """Check a label's contract fields and shapes; return it. DatasetError names ``path`` and the field."""
    path = Path(path)
    if not isinstance(label, dict):
        raise DatasetError("a label must be a JSON object", path)
    for key in LABEL_FIELDS:
        if key not in label:
            raise DatasetError("missing", path, key)
    cam = label["camera"]
    if not isinstance(cam, dict):
        raise DatasetError("must be an object", path, "camera")
    for key in CAMERA_FIELDS:
        if key not in cam:
            raise DatasetError("missing", path, f"camera.{key}")
    names = label["joint_names"]
    if not isinstance(names, list) or not all(isinstance(s, str) for s in names):
        raise DatasetError("must be a list of strings", path, "joint_names")
    n = len(names)
    _number_list(label, "joints_2d", 2, n, path)
    _number_list(label, "joints_3d_cam", 3, n, path)
    _number_list(label, "joints_3d_world", 3, n, path)
    _number_list(label, "visibility", None, n, path)
    if not set(label["visibility"]) <= {0, 1, 2}:
        raise DatasetError(f"values must be 0, 1 or 2, got {sorted(set(label['visibility']))}", path, "visibility")
    if "keypoint_names" in label:  # face keypoints (label_version >= 2); older labels have none
        _validate_keypoints(label, path)
    for key in ("width", "height"):
        v = label[key]
        if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
            raise DatasetError(f"is {v!r}, expected a positive integer (pixels)", path, key)
    for key in ("image", "depth", "mask"):
        v = label[key]
        if not isinstance(v, str) or not v or Path(v).is_absolute() or ".." in Path(v).parts:
            raise DatasetError(f"is {v!r}, expected a path relative to the dataset folder", path, key)
    return label


def _validate_keypoints(label: Mapping[str, Any], path: Path) -> None:
    """Check the optional face-keypoint fields (``keypoint_names`` and its per-keypoint arrays)."""
    names = label["keypoint_names"]
    if not isinstance(names, list) or not all(isinstance(s, str) for s in names):
        raise DatasetError("must be a list of strings", path, "keypoint_names")
    for key, width in (("keypoints_2d", 2), ("keypoints_3d_cam", 3), ("keypoints_3d_world", 3),
                       ("keypoint_visibility", None)):
        if key not in label:
            raise DatasetError("missing (the label has keypoint_names)", path, key)
        if names:
            _number_list(label, key, width, len(names), path)
        elif label[key] != []:
            raise DatasetError("must be empty when keypoint_names is", path, key)
    if not set(label["keypoint_visibility"]) <= {0, 1, 2}:
        raise DatasetError(f"values must be 0, 1 or 2, got {sorted(set(label['keypoint_visibility']))}", path,
                           "keypoint_visibility")


def read_label(path: str | Path) -> dict[str, Any]:
    """Read and validate one label file; a truncated/corrupt file or a bad field raises DatasetError naming it."""
    path = Path(path)
    return validate_label(_read_json(path, "label"), path)


def existing_ids(out_dir: str | Path, valid_only: bool = False) -> list[str]:
    """Sorted ids whose label file exists (= finished samples; resume skips them). Temp files are ignored.

    With ``valid_only``, ids whose label does not read back (corrupt JSON, missing fields) are
    left out too, so that a resume redoes them (labels are written atomically, so such a file
    means outside damage).
    """
    folder = Path(out_dir) / LABELS_DIR
    if not folder.is_dir():
        return []
    ids = sorted(p.stem for p in folder.iterdir()
                 if p.suffix == ".json" and not is_temp_file(p) and _ID_RE.match(p.stem) and p.is_file())
    if not valid_only:
        return ids
    good = []
    for sid in ids:
        try:
            read_label(folder / f"{sid}.json")
        except DatasetError:
            continue
        good.append(sid)
    return good


def iter_labels(out_dir: str | Path) -> Iterator[dict[str, Any]]:
    """Yield the validated labels of ``OUT`` in id order (DatasetError on the first bad one)."""
    for sid in existing_ids(out_dir):
        yield read_label(label_path(out_dir, sid))


def _imread(path: str | Path, flags: int, what: str, unreadable: str) -> tuple[Path, np.ndarray]:
    """cv2.imread with DatasetErrors naming the file: ``what`` not found, or ``unreadable``."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{what} file not found", path)
    a = cv2.imread(str(path), flags)
    if a is None:
        raise DatasetError(unreadable, path)
    return path, a


def read_depth(path: str | Path) -> np.ndarray:
    """A depth EXR as a float32 (H, W) array (metres, 0 = no surface); DatasetError naming the file."""
    unreadable = "cannot read the depth EXR (not a float32 OpenEXR?)"
    path, a = _imread(path, cv2.IMREAD_UNCHANGED | cv2.IMREAD_ANYDEPTH, "depth", unreadable)
    if a.dtype != np.float32:
        raise DatasetError(unreadable, path)
    return a if a.ndim == 2 else a[..., 0]


def read_image(path: str | Path) -> np.ndarray:
    """An 8-bit colour image as (H, W, 3) uint8 RGB; DatasetError naming the file if unreadable."""
    _, bgr = _imread(path, cv2.IMREAD_COLOR, "image", "cannot read the image (not a valid PNG/JPEG?)")
    return np.ascontiguousarray(bgr[:, :, ::-1])


def read_mask(path: str | Path) -> np.ndarray:
    """A mask PNG as (H, W) uint8 (0 background, else 1 + part id); DatasetError naming the file."""
    path, mask = _imread(path, cv2.IMREAD_UNCHANGED, "mask", "cannot read the mask PNG")
    if mask.ndim == 3:
        raise DatasetError(f"the mask has {mask.shape[2]} channels, expected 1", path)
    if mask.dtype != np.uint8:
        raise DatasetError(f"the mask is {mask.dtype}, expected uint8", path)
    return mask


# --------------------------------------------------------------------------- verification


def verify_dataset(out_dir: str | Path, check_files: bool = True) -> list[str]:
    """Our own consistency check of ``OUT``; returns the problems found (empty = consistent).

    Checks: the manifest is valid; every label parses, has the contract fields and its id is its
    file stem; ids are unique; the files every label names exist (and, with ``check_files``,
    read back with the labelled size: image, depth channel "Z" finite, mask values within the
    manifest's part ids); joint names and camera models agree with the manifest and every camera
    rebuilds with :func:`datagen.core.cameras.from_dict`; no temporary files are left; no sample
    files lack a label; the number of labels matches ``num_samples``. The geometric checks
    (projection, visibility) are the independent checker's (``../shared/tools/check_dataset.py``).
    """
    out = Path(out_dir)
    problems: list[str] = []
    try:
        manifest: dict[str, Any] | None = read_manifest(out)
    except DatasetError as exc:
        manifest = None
        problems.append(str(exc))
    problems.extend(f"{p}: stray temporary file (a write was interrupted; remove_temp_files clears it)"
                    for p in temp_files(out))
    ids = existing_ids(out)
    seen: dict[str, str] = {}
    for sid in ids:
        lp = label_path(out, sid)
        try:
            label = read_label(lp)
        except DatasetError as exc:
            problems.append(str(exc))
            continue
        problems.extend(_label_problems(lp, sid, label, manifest, seen))
        problems.extend(_sample_file_problems(out, lp, label, manifest, check_files))
    problems.extend(_unlabelled_file_problems(out, set(ids)))
    if manifest is not None and len(ids) != manifest["num_samples"]:
        problems.append(f"{out}: {len(ids)} labels, the manifest's num_samples is {manifest['num_samples']} "
                        "(an unfinished run? resume it)")
    return problems


def _label_problems(lp: Path, sid: str, label: dict[str, Any], manifest: dict[str, Any] | None,
                    seen: dict[str, str]) -> list[str]:
    """A parsed label's own problems: id vs file name, repeated id (``seen`` records it), camera, manifest."""
    from datagen.core.cameras import CameraModelError, from_dict

    problems: list[str] = []
    if label["id"] != sid:
        problems.append(f"{lp}: field 'id' is {label['id']!r}, but the file is named {sid}")
    if label["id"] in seen:
        problems.append(f"{lp}: id {label['id']!r} also used by {seen[label['id']]}")
    seen.setdefault(label["id"], str(lp))
    try:
        from_dict(label["camera"])
    except CameraModelError as exc:
        problems.append(f"{lp}: field 'camera': {exc}")
    if manifest is not None:
        if label["joint_names"] != manifest["joint_names"]:
            problems.append(f"{lp}: field 'joint_names' differs from the manifest's")
        if label["camera"]["model"] not in manifest["camera_models"]:
            problems.append(f"{lp}: field 'camera.model' {label['camera']['model']!r} is not in the "
                            f"manifest's camera_models {manifest['camera_models']}")
    return problems


def _sample_file_problems(out: Path, lp: Path, label: dict[str, Any], manifest: dict[str, Any] | None,
                          check_files: bool) -> list[str]:
    """Problems of the image, depth and mask files a label names (existence; with ``check_files`` content)."""
    problems: list[str] = []
    shape = (label["height"], label["width"])
    for key in ("image", "depth", "mask"):
        fp = relative_to_root(out, label[key])
        if not fp.is_file():
            problems.append(f"{lp}: field {key!r}: {fp} does not exist")
            continue
        if not check_files:
            continue
        try:
            if key == "image":
                a = read_image(fp)
            elif key == "depth":
                a = read_depth(fp)
                if not np.all(np.isfinite(a)):
                    problems.append(f"{fp}: depth holds NaN or infinite values")
            else:
                a = read_mask(fp)
                if manifest is not None and int(a.max(initial=0)) > len(manifest["part_names"]):
                    problems.append(f"{fp}: mask value {int(a.max())} > 1 + last part id "
                                    f"({len(manifest['part_names'])} parts)")
        except DatasetError as exc:
            problems.append(str(exc))
            continue
        if a.shape[:2] != shape:
            problems.append(f"{fp}: is {a.shape[1]}x{a.shape[0]}, the label says {shape[1]}x{shape[0]}")
    return problems


def _unlabelled_file_problems(out: Path, done: set[str]) -> list[str]:
    """One problem per sample file (image, depth, mask, ...) whose id has no label in ``done``."""
    problems: list[str] = []
    for key, (folder, ext) in SAMPLE_FILES.items():
        if key == "label" or not (out / folder).is_dir():
            continue
        for p in sorted((out / folder).iterdir()):
            if p.suffix == ext and not is_temp_file(p) and p.stem.removesuffix("_ray") not in done:
                problems.append(f"{p}: sample file without a label (an interrupted sample; resume rewrites it)")
    return problems


__all__ = [
    "existing_ids",
    "iter_labels",
    "read_depth",
    "read_image",
    "read_label",
    "read_manifest",
    "read_mask",
    "validate_label",
    "verify_dataset",
]
