"""Readers for real camera calibrations -> :mod:`datagen.core.cameras` models.

Supported files:

* **OpenCV fisheye** (``cv2.fisheye`` K and D): a YAML file as written by
  ``cv2.FileStorage`` (``K``/``camera_matrix`` as ``!!opencv-matrix``, ``D``/
  ``distortion_coefficients``, ``image_width``/``image_height`` or ``image_size``)
  or a JSON file with the same keys (``K`` a 3x3 list, ``D`` 4 values).
* **Kalibr camchain** (``camchain.yaml`` / ``imucam_chain.yaml``) cameras with
  ``camera_model: pinhole`` and ``distortion_model: equidistant`` (this is exactly the
  cv2.fisheye model: intrinsics [fu, fv, pu, pv], distortion_coeffs [k1..k4]) or
  ``radtan``-free pinhole (``distortion_model: none``).

Every reader returns a :class:`~datagen.core.cameras.KannalaBrandt` (or Pinhole) whose
``fov_deg`` is the angle covered by the image: twice the largest angle to the optical
axis over the four image corners, capped at the largest angle for which the lens is
still monotonic (and at 220 degrees).

Errors name the file and the missing or malformed field (:class:`CalibrationError`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from datagen.core.cameras import (
    MAX_FISHEYE_FOV_DEG,
    CameraModel,
    CameraModelError,
    KannalaBrandt,
    Pinhole,
    from_dict,
    kannala_brandt_theta,
    max_corner_radius,
    monotonic_limit,
)
from datagen.core.files import load_json

__all__ = ["CalibrationError", "fov_from_mask", "kalibr_cameras", "limit_fov", "load_calibration", "read_kalibr",
           "read_opencv_fisheye", "scale_camera"]


class CalibrationError(ValueError):
    """A calibration file is unreadable or lacks a field; the message names both."""


def _read_yaml(path: Path) -> Any:
    import yaml

    text = path.read_text(encoding="utf-8")
    lines = text.splitlines()
    # Kalibr and OpenCV files start with a YAML 1.0 directive ("%YAML:1.0") that
    # PyYAML rejects; OpenCV also tags matrices "!!opencv-matrix".
    if lines and lines[0].startswith("%YAML"):
        lines = lines[1:]
        if lines and lines[0].strip() == "---":
            lines = lines[1:]
    text = "\n".join(lines).replace("!!opencv-matrix", "")
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise CalibrationError(f"{path}: not valid YAML: {exc}") from None


def _read_any(path: Path) -> Any:
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"{path}: calibration file not found")
    if path.suffix.lower() == ".json":

        def fail(kind: str, _path: Path, exc: Exception) -> None:
            if kind == "invalid":
                raise CalibrationError(f"{path}: not valid JSON: {exc}") from None

        return load_json(path, fail)
    return _read_yaml(path)


def _field(data: dict[str, Any], keys: tuple[str, ...], path: Path, where: str = "") -> Any:
    for key in keys:
        if key in data:
            return data[key]
    names = " or ".join(repr(k) for k in keys)
    raise CalibrationError(f"{path}: missing field {names}{where}")


def _matrix(value: Any, shape: tuple[int, ...], path: Path, name: str) -> np.ndarray:
    if isinstance(value, dict) and "data" in value:  # OpenCV matrix node
        value = value["data"]
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"{path}: field {name!r} must be numbers, got {value!r}") from None
    if arr.size != int(np.prod(shape)):
        raise CalibrationError(f"{path}: field {name!r} must hold {int(np.prod(shape))} numbers, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise CalibrationError(f"{path}: field {name!r} holds non-finite values")
    return arr.reshape(shape)


def _image_fov_deg(fx: float, fy: float, cx: float, cy: float, k: tuple[float, ...], width: int,
                   height: int) -> float:
    """Field of view covered by the image corners, within the lens's monotonic range."""
    theta_mono, td_mono = monotonic_limit(k, math.radians(MAX_FISHEYE_FOV_DEG) / 2)
    td = max_corner_radius(fx, fy, cx, cy, width, height)
    if td >= td_mono:
        return float(math.degrees(2 * theta_mono) * (1 - 1e-9))
    return float(math.degrees(2 * float(kannala_brandt_theta(np.array(td), *k))))


def _fisheye_model(fx: float, fy: float, cx: float, cy: float, k: np.ndarray, width: int, height: int,
                   path: Path) -> KannalaBrandt:
    kk = tuple(float(v) for v in k)
    try:
        fov = _image_fov_deg(fx, fy, cx, cy, kk, width, height)
        return KannalaBrandt(fx=fx, fy=fy, cx=cx, cy=cy, k=kk, width=width, height=height, fov_deg=fov)
    except CameraModelError as exc:
        raise CalibrationError(f"{path}: {exc}") from None


def _size(value: Any, path: Path, name: str) -> tuple[int, int]:
    arr = _matrix(value, (2,), path, name)
    if np.any(arr <= 0) or np.any(arr != np.round(arr)):
        raise CalibrationError(f"{path}: field {name!r} must be two positive integers, got {value!r}")
    return int(arr[0]), int(arr[1])


def read_opencv_fisheye(path: str | Path) -> KannalaBrandt:
    """Read an OpenCV fisheye calibration (K, D and image size) from YAML or JSON."""
    path = Path(path)
    data = _read_any(path)
    if not isinstance(data, dict):
        raise CalibrationError(f"{path}: expected a mapping with K and D at the top level")
    K = _matrix(_field(data, ("K", "camera_matrix"), path), (3, 3), path, "K")
    D = _matrix(_field(data, ("D", "distortion_coefficients"), path), (4,), path, "D")
    if "image_size" in data:
        width, height = _size(data["image_size"], path, "image_size")
    else:
        width = int(_matrix(_field(data, ("image_width", "width"), path), (1,), path, "image_width")[0])
        height = int(_matrix(_field(data, ("image_height", "height"), path), (1,), path, "image_height")[0])
    if K[0, 1] != 0.0:
        raise CalibrationError(f"{path}: field 'K' has skew K[0][1]={K[0, 1]}; skewed cameras are not supported")
    return _fisheye_model(K[0, 0], K[1, 1], K[0, 2], K[1, 2], D, width, height, path)


def kalibr_cameras(path: str | Path) -> list[str]:
    """Names of the cameras (``cam0``, ``cam1``, ...) in a Kalibr camchain file."""
    path = Path(path)
    data = _read_any(path)
    if not isinstance(data, dict):
        raise CalibrationError(f"{path}: expected a Kalibr camchain mapping (cam0, cam1, ...)")
    return sorted(k for k, v in data.items() if isinstance(v, dict) and "intrinsics" in v)


def read_kalibr(path: str | Path, camera: str = "cam0") -> CameraModel:
    """Read one camera of a Kalibr camchain (pinhole + equidistant, or pinhole + none)."""
    path = Path(path)
    data = _read_any(path)
    if not isinstance(data, dict) or camera not in data:
        names = kalibr_cameras(path) if isinstance(data, dict) else []
        raise CalibrationError(f"{path}: no camera {camera!r} (cameras in file: {names})")
    cam = data[camera]
    where = f" in {camera}"
    model = _field(cam, ("camera_model",), path, where)
    dist = _field(cam, ("distortion_model",), path, where)
    if model != "pinhole":
        raise CalibrationError(f"{path}: {camera}.camera_model={model!r}; only 'pinhole' is supported")
    fu, fv, pu, pv = _matrix(_field(cam, ("intrinsics",), path, where), (4,), path, f"{camera}.intrinsics")
    width, height = _size(_field(cam, ("resolution",), path, where), path, f"{camera}.resolution")
    if dist == "equidistant":
        k = _matrix(_field(cam, ("distortion_coeffs",), path, where), (4,), path, f"{camera}.distortion_coeffs")
        return _fisheye_model(fu, fv, pu, pv, k, width, height, path)
    if dist == "none":
        try:
            return Pinhole(fx=fu, fy=fv, cx=pu, cy=pv, width=width, height=height)
        except CameraModelError as exc:
            raise CalibrationError(f"{path}: {exc}") from None
    raise CalibrationError(
        f"{path}: {camera}.distortion_model={dist!r}; supported: 'equidistant' (cv2.fisheye), 'none'"
    )


def load_calibration(path: str | Path, camera: str = "cam0") -> CameraModel:
    """Read a calibration file of any supported kind (Kalibr camchain or OpenCV fisheye)."""
    path = Path(path)
    data = _read_any(path)
    if isinstance(data, dict) and any(isinstance(v, dict) and "intrinsics" in v for v in data.values()):
        return read_kalibr(path, camera)
    return read_opencv_fisheye(path)


def fov_from_mask(model: CameraModel, mask: np.ndarray, valid: str = "black", path: str | Path = "mask") -> float:
    """Full field of view (degrees) the lens images according to a valid-pixel mask.

    Args:
        model: the calibrated camera (its image size must be the mask's).
        mask: (H, W) or (H, W, C) image; a pixel is imaged when it is dark (``valid="black"``, the
            OpenVINS / TUM-VI convention: white = not imaged) or bright (``valid="white"``).
        valid: ``"black"`` or ``"white"``.
        path: the mask's file, for messages.

    Returns:
        Twice the largest angle to the optical axis over the imaged pixels' centres, plus half a
        pixel's angle (so the rim pixels' areas are covered).
    """
    mask = np.asarray(mask)
    if mask.ndim == 3:
        mask = mask[..., :3].max(axis=-1)
    if (model.width, model.height) != (mask.shape[1], mask.shape[0]):
        raise CalibrationError(f"{path}: the mask is {mask.shape[1]}x{mask.shape[0]}, the calibration "
                               f"{model.width}x{model.height}")
    if valid not in ("black", "white"):
        raise CalibrationError(f"{path}: mask_valid must be 'black' or 'white', got {valid!r}")
    imaged = mask < 128 if valid == "black" else mask >= 128
    if not imaged.any():
        raise CalibrationError(f"{path}: no pixel of the mask is imaged (mask_valid = {valid!r})")
    ys, xs = np.nonzero(imaged)
    rays = np.asarray(model.unproject(np.stack([xs, ys], axis=1).astype(np.float64)))
    theta = np.arccos(np.clip(rays[:, 2] / np.linalg.norm(rays, axis=1), -1.0, 1.0))
    half_pixel = 0.5 / max(model.fx, model.fy)  # radians, at the centre's density (an upper bound for fisheyes)
    return float(min(math.degrees(2.0 * (theta.max() + half_pixel)), MAX_FISHEYE_FOV_DEG))


def limit_fov(model: CameraModel, fov_deg: float) -> CameraModel:
    """A fisheye calibration that images only the angles within ``fov_deg`` (full angle, degrees).

    Pixels beyond it are invalid (no labels, black), and the render only covers that cone.
    A pinhole is returned unchanged; a wider ``fov_deg`` than the calibration's keeps its own.
    """
    if not isinstance(model, KannalaBrandt):
        return model
    spec = model.to_dict()
    spec["fov_deg"] = float(min(fov_deg, model.fov_deg))
    return from_dict(spec)


def scale_camera(model: CameraModel, scale: float) -> CameraModel:
    """The camera resampled uniformly by ``scale`` (fx, fy, cx, cy and the image size; same angles).

    The image becomes round(W s) x round(H s); the principal point keeps its place in the
    image area (pixel centres: (c + 0.5) s - 0.5).
    """
    spec = model.to_dict()
    spec.update(fx=model.fx * scale, fy=model.fy * scale, cx=(model.cx + 0.5) * scale - 0.5,
                cy=(model.cy + 0.5) * scale - 0.5, width=round(model.width * scale),
                height=round(model.height * scale))
    return from_dict(spec)
