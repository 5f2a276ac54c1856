"""Writing a dataset: one sample's files (atomic, the label last) and the manifest (bpy-free)."""

from __future__ import annotations

import datetime as _dt
import errno
import json
import shutil
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from datagen import __version__
from datagen.core.files import atomic_write, atomic_write_json
from datagen.core.paths import REPO_ROOT
from datagen.dataset.layout import (
    DATASET_FORMAT,
    DATASET_VERSION,
    DEPTH_CHANNEL,
    MANIFEST_NAME,
    DatasetError,
    _validate_manifest,
    sample_files,
)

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
        sample_id: the file stem (``datagen.dataset.sampling.sample_id(index)``); must equal ``label["id"]``.
        rgb: (H, W, 3) uint8 sRGB image, RGB channel order (written as BGR by OpenCV).
        depth: (H, W) float camera z in metres (OpenCV camera frame), 0 where there is no surface.
        mask: (H, W) integer image, 0 background, else 1 + body part id (values 0..255).
        label: the label dict (:func:`datagen.dataset.labels.make_label`); its ``image``/``depth``/``mask``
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
            raise DatasetError(f"is {label.get(key)!r}, expected {rel[key]!r} "
                               "(use datagen.dataset.layout.sample_files)", f"label {sample_id}", key)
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


def write_manifest(out_dir: str | Path, manifest: Mapping[str, Any]) -> Path:
    """Validate ``manifest`` (all :data:`MANIFEST_FIELDS`) and write ``OUT/manifest.json`` atomically."""
    path = Path(out_dir) / MANIFEST_NAME
    _validate_manifest(manifest, path)
    return atomic_write_json(path, dict(manifest))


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

__all__ = [
    "check_disk_space",
    "current_code_version",
    "estimate_sample_bytes",
    "make_manifest",
    "write_manifest",
    "write_sample",
]
