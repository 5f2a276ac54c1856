"""Camera rigs (bpy-free): external cameras around the body and a head-mounted egocentric camera.

All returned poses are OpenCV world-to-camera 4x4 matrices (x right, y down, z forward;
world = Blender world, metres, Z up). Angles are radians.
"""

from __future__ import annotations

import numpy as np

from datagen.core.geometry import look_at_world_to_camera

#: Paper A's 16 training views: azimuths 0, 22.5, ..., 337.5 degrees (radians here).
VIEWS16 = np.radians(np.arange(16) * 22.5)

_UP = np.array([0.0, 0.0, 1.0])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def body_facing(l_hip: np.ndarray, r_hip: np.ndarray) -> np.ndarray:
    """Horizontal unit direction a body faces, from its hip joints (left = +x for a body facing -y)."""
    forward = np.cross(np.asarray(l_hip) - np.asarray(r_hip), _UP)
    forward[2] = 0.0
    n = np.linalg.norm(forward)
    if n < 1e-9:
        raise ValueError("body_facing: the hips are vertical; facing is undefined")
    return forward / n


def external_camera(target: np.ndarray, facing: np.ndarray, azimuth: float, elevation: float, distance: float,
                    roll: float = 0.0) -> np.ndarray:
    """World-to-camera of a third-person camera looking at ``target``.

    ``azimuth`` is measured from the body's front (0 = facing the person, pi/2 = the person's
    left side, anticlockwise seen from above), ``elevation`` above the horizontal, ``distance``
    in metres from ``target``; ``roll`` turns the image (see ``look_at_world_to_camera``).
    """
    f = _unit(np.asarray(facing, dtype=np.float64) * np.array([1.0, 1.0, 0.0]))
    left = np.cross(_UP, f)
    horizontal = np.cos(azimuth) * f + np.sin(azimuth) * left
    eye = np.asarray(target, dtype=np.float64) + distance * (np.cos(elevation) * horizontal + np.sin(elevation) * _UP)
    return look_at_world_to_camera(eye, target, up=_UP, roll=roll)


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = _unit(np.asarray(axis, dtype=np.float64))
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


def egocentric_camera(head: np.ndarray, head_forward: np.ndarray, head_up: np.ndarray, pitch: float,
                      forward_m: float, up_m: float, jitter_rot: np.ndarray | None = None,
                      jitter_shift: np.ndarray | None = None) -> np.ndarray:
    """World-to-camera of a head-mounted fisheye looking down at its wearer (xR-EgoPose / Mo2Cap2 style).

    The camera sits ``forward_m`` ahead of and ``up_m`` above the ``head`` joint along the head's
    own axes (``head_forward``, ``head_up``: world unit vectors that turn with the head), its
    optical axis tilted ``pitch`` below the head's forward direction. Image-up points back
    towards the wearer, so the chest appears near the top edge and the legs run down towards
    the centre (the feet are nearer the optical axis). ``jitter_rot`` (3 angles, radians, about the camera's x, y,
    z) and ``jitter_shift`` (metres, head axes) model an imperfect mount.
    """
    fwd = _unit(np.asarray(head_forward, dtype=np.float64))
    up = _unit(np.asarray(head_up, dtype=np.float64) - np.dot(head_up, fwd) * fwd)
    left = np.cross(up, fwd)
    eye = np.asarray(head, dtype=np.float64) + forward_m * fwd + up_m * up
    if jitter_shift is not None:
        eye = eye + jitter_shift[0] * fwd + jitter_shift[1] * left + jitter_shift[2] * up
    z = np.cos(pitch) * fwd - np.sin(pitch) * up       # optical axis: forward and down
    y = np.cos(pitch) * up + np.sin(pitch) * fwd       # image down (+y) points away from the wearer
    x = np.cross(y, z)
    R = np.stack([x, y, z])
    if jitter_rot is not None:
        for axis, angle in zip(np.eye(3), jitter_rot, strict=True):
            R = _rotation(axis, angle) @ R
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ eye
    return T
