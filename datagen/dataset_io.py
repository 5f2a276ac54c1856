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
    OUT/labels/ID.json     the label (:mod:`datagen.labels`), written last

``ID`` is :func:`datagen.sampling.sample_id` (8 digits). Every file is written atomically
(temporary file in the same folder + rename, :mod:`datagen.atomic`) and the label last, so a
sample is *done* exactly when its label exists (resume = skip :func:`existing_ids`); a run
killed mid-sample leaves no label, and at most a ``.ID.*.tmp.*`` temporary file that
:func:`remove_temp_files` clears.

Conventions of the files: pixels in the OpenCV convention ((0, 0) is the centre of the
top-left pixel), camera frame OpenCV (x right, y down, z forward), metres.
"""

from __future__ import annotations

import datetime as _dt
import errno
import json
import re
import shutil
import subprocess
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from datagen import __version__
from datagen.core.files import atomic_write, atomic_write_json
from datagen.core.paths import REPO_ROOT

#: ``manifest.json`` ``format`` value.
DATASET_FORMAT = "posesynth-dataset"
#: Version of this on-disk layout (bump on incompatible changes).
DATASET_VERSION = 1

MANIFEST_NAME = "manifest.json"
IMAGES_DIR, DEPTH_DIR, MASKS_DIR, LABELS_DIR = "images", "depth", "masks", "labels"
#: Sub-folder and extension of each per-sample file, by label field.
SAMPLE_FILES: dict[str, tuple[str, str]] = {
    "image": (IMAGES_DIR, ".png"),
    "depth": (DEPTH_DIR, ".exr"),
    "mask": (MASKS_DIR, ".png"),
    "label": (LABELS_DIR, ".json"),
}
#: EXR channel names: camera z (always) and ray distance (optional).
#: The depth EXRs hold one float32 channel, which OpenCV (the writer) names "Y". OpenCV writes
#: them because the OpenEXR Python package crashes inside the Debian Blender 3.4 binary, whose
#: own OpenEXR library clashes with the wheel's; every Blender runs the same writer.
DEPTH_CHANNEL = "Y"

MANIFEST_FIELDS = ("format", "version", "config", "seed", "num_samples", "code_version", "blender_version",
                   "joint_names", "camera_models", "part_names", "created")
#: Label fields of the contract (DESIGN.md); extra fields are allowed.
LABEL_FIELDS = ("id", "seed", "image", "depth", "mask", "width", "height", "joint_names", "joints_2d",
                "joints_3d_cam", "joints_3d_world", "visibility", "camera", "body", "motion")
CAMERA_FIELDS = ("model", "fx", "fy", "cx", "cy", "world_to_camera")

_ID_RE = re.compile(r"^[A-Za-z0-9_-]+$")
#: Temporary names made by :func:`datagen.atomic.atomic_write`: ``.STEM.RANDOM.tmp.SUFFIX``.
_TEMP_RE = re.compile(r"^\..+\.tmp(\.[A-Za-z0-9]+)?$")


class DatasetError(ValueError):
    """A missing or invalid manifest, label or sample file.

    Attributes:
        path: the offending file.
        field: the offending field (dotted, e.g. ``camera.fx``), or None.
    """

    def __init__(self, message: str, path: str | Path | None = None, field: str | None = None) -> None:
        self.path = None if path is None else Path(path)
        self.field = field
        where = f"{path}: " if path is not None else ""
        what = f"field {field!r}: " if field else ""
        super().__init__(f"{where}{what}{message}")


# --------------------------------------------------------------------------- names


def _check_id(sample_id: str) -> str:
    if not isinstance(sample_id, str) or not _ID_RE.match(sample_id):
        raise ValueError(f"sample id {sample_id!r} must be a non-empty string of letters, digits, '_' or '-'")
    return sample_id


def sample_files(sample_id: str) -> dict[str, str]:
    """Relative paths (to ``OUT``, POSIX separators) of one sample's files: image, depth, mask, label.

    Pass ``{k: v for k in ("image", "depth", "mask")}`` as ``files`` to
    :func:`datagen.labels.make_label`.
    """
    _check_id(sample_id)
    return {key: f"{folder}/{sample_id}{ext}" for key, (folder, ext) in SAMPLE_FILES.items()}


def is_temp_file(path: str | Path) -> bool:
    """True for a temporary file of :func:`datagen.atomic.atomic_write` (``.STEM.RANDOM.tmp.EXT``)."""
    return bool(_TEMP_RE.match(Path(path).name))


def temp_files(out_dir: str | Path) -> list[Path]:
    """Temporary files left in the sample folders and ``OUT`` itself (by a killed run), sorted."""
    out = Path(out_dir)
    found: list[Path] = []
    for folder in [out, *(out / d for d, _ in SAMPLE_FILES.values())]:
        if folder.is_dir():
            found.extend(p for p in folder.iterdir() if p.is_file() and is_temp_file(p))
    return sorted(found)


def remove_temp_files(out_dir: str | Path) -> list[Path]:
    """Delete the temporary files a killed run left (call before resuming); returns what was removed."""
    removed = temp_files(out_dir)
    for p in removed:
        p.unlink(missing_ok=True)
    return removed


# --------------------------------------------------------------------------- writing


def _write_png(path: Path, image: np.ndarray) -> None:
    """Write an 8-bit PNG (1 or 3 channels, BGR order for 3) to ``path``; raise OSError naming it."""
    if not cv2.imwrite(str(path), image, [cv2.IMWRITE_PNG_COMPRESSION, 3]):
        raise OSError(f"{path}: cv2.imwrite failed to write the PNG")


def _write_exr(path: Path, plane: np.ndarray) -> None:
    """Write a float32 (H, W) plane as a single-channel, ZIP-compressed OpenEXR (OpenCV)."""
    params = [cv2.IMWRITE_EXR_TYPE, cv2.IMWRITE_EXR_TYPE_FLOAT, cv2.IMWRITE_EXR_COMPRESSION,
              cv2.IMWRITE_EXR_COMPRESSION_ZIP]
    if not cv2.imwrite(str(path), np.ascontiguousarray(plane, dtype=np.float32), params):
        raise OSError(f"{path}: cv2.imwrite failed to write the EXR")


def _as_depth(name: str, a: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    a = np.asarray(a)
    if a.shape != shape or a.dtype.kind != "f":
        raise ValueError(f"{name} must be a float (H, W) = {shape} array, got {a.dtype} {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} holds NaN or infinite values; write 0 where there is no surface")
    return a.astype(np.float32, copy=False)


def write_sample(out_dir: str | Path, sample_id: str, rgb: np.ndarray, depth: np.ndarray, mask: np.ndarray,
                 label: Mapping[str, Any], ray_distance: np.ndarray | None = None) -> dict[str, Path]:
    """Write one sample: image, depth, mask, then the label, each atomically.

    Args:
        out_dir: the dataset folder ``OUT``.
        sample_id: the file stem (``datagen.sampling.sample_id(index)``); must equal ``label["id"]``.
        rgb: (H, W, 3) uint8 sRGB image, RGB channel order (written as BGR by OpenCV).
        depth: (H, W) float camera z in metres (OpenCV camera frame), 0 where there is no surface.
        mask: (H, W) integer image, 0 background, else 1 + body part id (values 0..255).
        label: the label dict (:func:`datagen.labels.make_label`); its ``image``/``depth``/``mask``
            must be :func:`sample_files` of ``sample_id`` and its ``width``/``height`` the image size.
        ray_distance: optional (H, W) float ray distance in metres, stored in ``depth/ID_ray.exr``.

    Returns:
        Paths of the written files by kind (image, depth, mask, label), under ``out_dir``.

    The written label is ``label`` plus ``depth_channel`` (the EXR channel, ``"Y"``) and, with
    ``ray_distance``, ``depth_ray`` (its file).

    A label already present for ``sample_id`` is removed first (the sample stops counting as
    done); if anything fails, every file of the sample is removed, so the dataset never holds a
    label without its files nor files of a half-written sample. Validation happens before any
    file is touched.
    """
    out = Path(out_dir)
    rel = sample_files(sample_id)
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"sample {sample_id}: rgb must be a (H, W, 3) uint8 array, got {rgb.dtype} {rgb.shape}")
    shape = rgb.shape[:2]
    depth = _as_depth(f"sample {sample_id}: depth", depth, shape)
    ray = None if ray_distance is None else _as_depth(f"sample {sample_id}: ray_distance", ray_distance, shape)
    mask = np.asarray(mask)
    if mask.shape != shape or mask.dtype.kind not in "biu":
        raise ValueError(f"sample {sample_id}: mask must be an integer (H, W) = {shape} array, "
                         f"got {mask.dtype} {mask.shape}")
    if mask.size and (int(mask.min()) < 0 or int(mask.max()) > 255):
        raise ValueError(f"sample {sample_id}: mask values must be in 0..255, got {mask.min()}..{mask.max()}")
    if label.get("id") != sample_id:
        raise DatasetError(f"is {label.get('id')!r}, expected the sample id {sample_id!r}", f"label {sample_id}", "id")
    for key in ("image", "depth", "mask"):
        if label.get(key) != rel[key]:
            raise DatasetError(f"is {label.get(key)!r}, expected {rel[key]!r} (use dataset_io.sample_files)",
                               f"label {sample_id}", key)
    if (label.get("width"), label.get("height")) != (shape[1], shape[0]):
        raise DatasetError(f"width x height = {label.get('width')} x {label.get('height')} differ from the "
                           f"image, {shape[1]} x {shape[0]}", f"label {sample_id}", "width")
    label = {**label, "depth_channel": DEPTH_CHANNEL}
    if ray is not None:
        label["depth_ray"] = f"depth/{sample_id}_ray.exr"
    json.dumps(label, allow_nan=False)  # a label that cannot be written fails before any file is written

    paths = {key: out / r for key, r in rel.items()}
    paths["label"].unlink(missing_ok=True)  # from here on the sample is not done until the new label lands
    ray_path = out / label["depth_ray"] if ray is not None else None
    bgr = np.ascontiguousarray(rgb[:, :, ::-1])
    mask8 = mask.astype(np.uint8, copy=False)
    try:
        atomic_write(paths["image"], lambda tmp: _write_png(tmp, bgr))
        atomic_write(paths["depth"], lambda tmp: _write_exr(tmp, depth))
        if ray_path is not None:
            atomic_write(ray_path, lambda tmp: _write_exr(tmp, ray))
        atomic_write(paths["mask"], lambda tmp: _write_png(tmp, mask8))
        atomic_write_json(paths["label"], label)
    except BaseException:
        for key in ("label", "image", "depth", "mask"):
            paths[key].unlink(missing_ok=True)
        if ray_path is not None:
            ray_path.unlink(missing_ok=True)
        raise
    return paths


def current_code_version() -> str:
    """``datagen.__version__``, plus ``+g<commit>`` (and ``.dirty``) when run from a git checkout."""
    try:
        commit = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=REPO_ROOT, capture_output=True,
                                text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO_ROOT,
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return __version__
    return f"{__version__}+g{commit}{'.dirty' if dirty else ''}" if commit else __version__


def make_manifest(*, config: Mapping[str, Any], seed: int, num_samples: int, joint_names: Sequence[str],
                  camera_models: Sequence[str], part_names: Sequence[str], blender_version: str | None,
                  code_version: str | None = None, created: str | None = None,
                  extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """A manifest dict with every field.

    ``created`` defaults to now (ISO 8601, UTC), ``code_version`` to :func:`current_code_version`,
    ``camera_models`` is stored sorted and without duplicates.
    """
    manifest: dict[str, Any] = {
        "format": DATASET_FORMAT,
        "version": DATASET_VERSION,
        "config": dict(config),
        "seed": int(seed),
        "num_samples": int(num_samples),
        "code_version": code_version if code_version is not None else current_code_version(),
        "blender_version": blender_version,
        "joint_names": list(joint_names),
        "camera_models": sorted(set(camera_models)),
        "part_names": list(part_names),
        "created": created or _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }
    if extra:
        manifest.update(extra)
    return manifest


def _validate_manifest(manifest: Mapping[str, Any], path: str | Path) -> None:
    if not isinstance(manifest, Mapping):
        raise DatasetError("the manifest must be a JSON object", path)
    for key in MANIFEST_FIELDS:
        if key not in manifest:
            raise DatasetError("missing", path, key)
    if manifest["format"] != DATASET_FORMAT:
        raise DatasetError(f"is {manifest['format']!r}, expected {DATASET_FORMAT!r}", path, "format")
    version = manifest["version"]
    if isinstance(version, bool) or not isinstance(version, int) or version > DATASET_VERSION:
        raise DatasetError(f"is {version!r}; this code reads versions <= {DATASET_VERSION}", path, "version")
    for key in ("seed", "num_samples"):
        v = manifest[key]
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise DatasetError(f"is {v!r}, expected a non-negative integer", path, key)
    for key in ("joint_names", "camera_models", "part_names"):
        v = manifest[key]
        if not isinstance(v, list) or not all(isinstance(s, str) for s in v):
            raise DatasetError(f"must be a list of strings, got {v!r}", path, key)
    if not isinstance(manifest["config"], Mapping):
        raise DatasetError("must be an object (the resolved config)", path, "config")


def write_manifest(out_dir: str | Path, manifest: Mapping[str, Any]) -> Path:
    """Validate ``manifest`` (all :data:`MANIFEST_FIELDS`) and write ``OUT/manifest.json`` atomically."""
    path = Path(out_dir) / MANIFEST_NAME
    _validate_manifest(manifest, path)
    return atomic_write_json(path, dict(manifest))


# --------------------------------------------------------------------------- reading


def _read_json(path: Path, what: str) -> Any:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DatasetError(f"{what} not found", path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"cannot read the {what}: {exc}", path) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise DatasetError(f"the {what} is not valid JSON (truncated or corrupt?): {exc.msg} at line {exc.lineno}, "
                           f"column {exc.colno}", path) from None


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
    for key in ("width", "height"):
        v = label[key]
        if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
            raise DatasetError(f"is {v!r}, expected a positive integer (pixels)", path, key)
    for key in ("image", "depth", "mask"):
        v = label[key]
        if not isinstance(v, str) or not v or Path(v).is_absolute() or ".." in Path(v).parts:
            raise DatasetError(f"is {v!r}, expected a path relative to the dataset folder", path, key)
    return label


def label_path(out_dir: str | Path, sample_id: str) -> Path:
    """``OUT/labels/ID.json``."""
    return Path(out_dir) / sample_files(sample_id)["label"]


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


# --------------------------------------------------------------------------- disk space


def estimate_sample_bytes(width: int, height: int, ray_distance: bool = False) -> int:
    """Upper estimate of one sample's size on disk (bytes): uncompressed planes + 32 KiB of label."""
    planes = width * height * (3 + 1 + 4 * (2 if ray_distance else 1))
    return int(planes * 1.05) + 32 * 1024


def check_disk_space(out_dir: str | Path, bytes_needed: int) -> int:
    """Raise OSError(ENOSPC) naming ``out_dir`` unless it has ``bytes_needed`` free; return the free bytes.

    ``out_dir`` need not exist yet: its nearest existing parent is measured.
    """
    target = Path(out_dir).expanduser().absolute()
    probe = target
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    if free < bytes_needed:
        raise OSError(errno.ENOSPC, f"not enough disk space for the dataset in {target}: "
                                    f"{bytes_needed / 1e6:.1f} MB needed, {free / 1e6:.1f} MB free", str(target))
    return free


# --------------------------------------------------------------------------- verification


def verify_dataset(out_dir: str | Path, check_files: bool = True) -> list[str]:
    """Our own consistency check of ``OUT``; returns the problems found (empty = consistent).

    Checks: the manifest is valid; every label parses, has the contract fields and its id is its
    file stem; ids are unique; the files every label names exist (and, with ``check_files``,
    read back with the labelled size: image, depth channel "Z" finite, mask values within the
    manifest's part ids); joint names and camera models agree with the manifest and every camera
    rebuilds with :func:`datagen.cameras.from_dict`; no temporary files are left; no sample
    files lack a label; the number of labels matches ``num_samples``. The geometric checks
    (projection, visibility) are the independent checker's (``../shared/tools/check_dataset.py``).
    """
    from datagen.core.cameras import CameraModelError, from_dict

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
    done = set(ids)
    for key, (folder, ext) in SAMPLE_FILES.items():
        if key == "label" or not (out / folder).is_dir():
            continue
        for p in sorted((out / folder).iterdir()):
            if p.suffix == ext and not is_temp_file(p) and p.stem.removesuffix("_ray") not in done:
                problems.append(f"{p}: sample file without a label (an interrupted sample; resume rewrites it)")
    if manifest is not None and len(ids) != manifest["num_samples"]:
        problems.append(f"{out}: {len(ids)} labels, the manifest's num_samples is {manifest['num_samples']} "
                        "(an unfinished run? resume it)")
    return problems


def relative_to_root(out_dir: str | Path, rel: str) -> Path:
    """The absolute path of a label's relative file path (``image``/``depth``/``mask``)."""
    return Path(out_dir) / Path(*rel.split("/"))


__all__ = [
    "CAMERA_FIELDS",
    "DATASET_FORMAT",
    "DATASET_VERSION",
    "DEPTH_CHANNEL",
    "LABEL_FIELDS",
    "MANIFEST_FIELDS",
    "DatasetError",
    "check_disk_space",
    "current_code_version",
    "estimate_sample_bytes",
    "existing_ids",
    "is_temp_file",
    "iter_labels",
    "label_path",
    "make_manifest",
    "read_depth",
    "read_image",
    "read_label",
    "read_manifest",
    "read_mask",
    "relative_to_root",
    "remove_temp_files",
    "sample_files",
    "temp_files",
    "validate_label",
    "verify_dataset",
    "write_manifest",
    "write_sample",
]
