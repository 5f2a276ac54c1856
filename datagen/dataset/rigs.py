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


def _rotations(axis: int, angles: np.ndarray) -> np.ndarray:
    """``(N, 3, 3)`` rotations by ``angles`` (radians) about coordinate axis ``axis`` (Rodrigues)."""
    K = np.zeros((3, 3))
    K[(axis + 2) % 3, (axis + 1) % 3], K[(axis + 1) % 3, (axis + 2) % 3] = 1.0, -1.0
    a = np.asarray(angles, dtype=np.float64)[:, None, None]
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * (K @ K)


def _unit_rows(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def egocentric_cameras(head: np.ndarray, head_forward: np.ndarray, head_up: np.ndarray, pitch: np.ndarray,
                       forward_m: float, up_m: float, jitter_rot: np.ndarray | None = None,
                       jitter_shift: np.ndarray | None = None) -> np.ndarray:
    """``(N, 4, 4)`` world-to-camera matrices of :func:`egocentric_camera` for ``N`` head poses at once.

    ``head``, ``head_forward``, ``head_up``: ``(N, 3)``; ``pitch``: ``(N,)`` radians; ``jitter_rot`` and
    ``jitter_shift``: ``(N, 3)`` (radians about the camera's x, y, z; metres along the head's forward,
    left and up) or None.
    """
    fwd = _unit_rows(np.asarray(head_forward, dtype=np.float64))
    up = np.asarray(head_up, dtype=np.float64)
    up = _unit_rows(up - np.sum(up * fwd, axis=-1, keepdims=True) * fwd)
    left = np.cross(up, fwd)
    eye = np.asarray(head, dtype=np.float64) + forward_m * fwd + up_m * up
    if jitter_shift is not None:
        js = np.asarray(jitter_shift, dtype=np.float64)
        eye = eye + js[:, :1] * fwd + js[:, 1:2] * left + js[:, 2:] * up
    pitch = np.asarray(pitch, dtype=np.float64)[:, None]
    z = np.cos(pitch) * fwd - np.sin(pitch) * up       # optical axis: forward and down
    y = np.cos(pitch) * up + np.sin(pitch) * fwd       # image down (+y) points away from the wearer
    R = np.stack([np.cross(y, z), y, z], axis=1)       # rows: the camera's axes in the world
    if jitter_rot is not None:
        jr = np.asarray(jitter_rot, dtype=np.float64)
        for axis in range(3):
            R = _rotations(axis, jr[:, axis]) @ R
    T = np.tile(np.eye(4), (len(R), 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = -np.einsum("nij,nj->ni", R, eye)
    return T


def egocentric_camera(head: np.ndarray, head_forward: np.ndarray, head_up: np.ndarray, pitch: float,
                      forward_m: float, up_m: float, jitter_rot: np.ndarray | None = None,
                      jitter_shift: np.ndarray | None = None) -> np.ndarray:
    """World-to-camera of a head-mounted fisheye looking down at its wearer (xR-EgoPose / Mo2Cap2 style).

    The camera sits ``forward_m`` ahead of and ``up_m`` above the ``head`` joint along the head's
    own axes (``head_forward``, ``head_up``: world unit vectors that turn with the head), its
    optical axis tilted ``pitch`` below the head's forward direction. Image-up points back
    towards the wearer, so the chest appears near the top edge and the legs run down towards
    the centre (the feet are nearer the optical axis). ``jitter_rot`` (3 angles, radians, about the camera's x, y,
    z) and ``jitter_shift`` (metres, head axes) model an imperfect mount. One pose of :func:`egocentric_cameras`.
    """
    def row(v: np.ndarray | None) -> np.ndarray | None:
        return None if v is None else np.asarray(v, dtype=np.float64).reshape(1, 3)

    return egocentric_cameras(row(head), row(head_forward), row(head_up), np.array([pitch], dtype=np.float64),
                              forward_m, up_m, row(jitter_rot), row(jitter_shift))[0]
