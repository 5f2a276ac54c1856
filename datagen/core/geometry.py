"""Rigid transforms between Blender world, OpenCV camera and Blender camera frames.

Frames (DESIGN.md):

* world: Blender world, metres, Z up;
* OpenCV camera: x right, y down, z forward — the frame of every label;
* Blender camera (object local): x right, y up, -z forward. The two camera frames
  differ by diag(1, -1, -1).

All matrices are 4x4 homogeneous float64 numpy arrays.
"""

from __future__ import annotations

import numpy as np

#: Maps OpenCV camera axes to Blender camera axes (and back: it is its own inverse).
CV_TO_BLENDER_CAMERA = np.diag([1.0, -1.0, -1.0, 1.0])


def look_at_world_to_camera(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0),
                            roll: float = 0.0) -> np.ndarray:
    """World-to-camera (OpenCV convention) of a camera at ``eye`` looking at ``target``.

    ``up`` is the world direction that should appear upwards in the image (-y);
    ``roll`` (radians) then turns the camera about its optical axis: a positive roll
    rotates the image content clockwise (at +90 degrees, world-right appears image-down).
    Raises ValueError when ``up`` is parallel to the view.
    """
    eye = np.asarray(eye, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - eye
    norm = np.linalg.norm(forward)
    if norm < 1e-12:
        raise ValueError("look_at: eye and target coincide")
    z = forward / norm
    x = np.cross(z, np.asarray(up, dtype=np.float64))
    if np.linalg.norm(x) < 1e-9:
        raise ValueError(f"look_at: up={tuple(up)} is parallel to the viewing direction {tuple(z)}")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])  # rows: camera axes in world coordinates
    if roll:
        c, s = np.cos(roll), np.sin(roll)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ eye
    return T


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 rigid transform to points (..., 3)."""
    points = np.asarray(points, dtype=np.float64)
    return points @ T[:3, :3].T + T[:3, 3]


def invert_rigid(T: np.ndarray) -> np.ndarray:
    """Inverse of a 4x4 rigid transform."""
    R = T[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def blender_camera_matrix_world(world_to_camera: np.ndarray) -> np.ndarray:
    """The Blender camera object's ``matrix_world`` for an OpenCV world-to-camera."""
    return invert_rigid(world_to_camera) @ CV_TO_BLENDER_CAMERA


def world_to_camera_from_blender(matrix_world: np.ndarray) -> np.ndarray:
    """OpenCV world-to-camera from a Blender camera object's ``matrix_world`` (no scale)."""
    return CV_TO_BLENDER_CAMERA @ invert_rigid(np.asarray(matrix_world, dtype=np.float64))


def unit_or_none(v: np.ndarray, eps: float = 1e-12) -> np.ndarray | None:
    """``v / |v|``, or None when ``|v| < eps`` (a direction that is not defined)."""
    n = float(np.linalg.norm(v))
    return None if n < eps else v / n
