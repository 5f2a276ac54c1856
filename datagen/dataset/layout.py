"""The dataset layout on disk: format constants, sample ids, file names, temporary files, manifest fields."""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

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
#: Temporary names made by :func:`datagen.core.files.atomic_write`: ``.STEM.RANDOM.tmp.SUFFIX``.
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
    :func:`datagen.dataset.labels.make_label`.
    """
    _check_id(sample_id)
    return {key: f"{folder}/{sample_id}{ext}" for key, (folder, ext) in SAMPLE_FILES.items()}


def is_temp_file(path: str | Path) -> bool:
    """True for a temporary file of :func:`datagen.core.files.atomic_write` (``.STEM.RANDOM.tmp.EXT``)."""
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


def label_path(out_dir: str | Path, sample_id: str) -> Path:
    """``OUT/labels/ID.json``."""
    return Path(out_dir) / sample_files(sample_id)["label"]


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
    "is_temp_file",
    "label_path",
    "relative_to_root",
    "remove_temp_files",
    "sample_files",
    "temp_files",
]
