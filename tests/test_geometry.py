"""Frame conventions: look-at in the OpenCV frame and the Blender camera conversion."""

import numpy as np
import pytest

from datagen.core.geometry import (
    blender_camera_matrix_world,
    invert_rigid,
    look_at_world_to_camera,
    transform_points,
    world_to_camera_from_blender,
)


def test_look_at_axes() -> None:
    # camera 3 m in front of the origin (at -Y), looking along +Y, world Z up
    T = look_at_world_to_camera([0, -3, 1], [0, 0, 1])
    pts = transform_points(T, np.array([[0, 0, 1], [1, 0, 1], [0, 0, 2]]))
    assert np.allclose(pts[0], [0, 0, 3])  # target on the optical axis, 3 m ahead
    assert np.allclose(pts[1], [1, 0, 3])  # world +X is image right
    assert np.allclose(pts[2], [0, -1, 3])  # world up is image up (-y)
    assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3)) and np.linalg.det(T[:3, :3]) == pytest.approx(1)


def test_roll_turns_clockwise_in_the_image() -> None:
    T = look_at_world_to_camera([0, -3, 0], [0, 0, 0], roll=np.pi / 2)
    right = transform_points(T, np.array([[1.0, 0.0, 0.0]]))[0]
    assert np.allclose(right, [0, 1, 3])  # image-right turned to image-down


def test_blender_camera_round_trip_and_axes() -> None:
    T = look_at_world_to_camera([2, -3, 1.5], [0, 0, 1], roll=0.3)
    M = blender_camera_matrix_world(T)
    # Blender cameras look down their local -Z, with local +Y up
    forward = M[:3, :3] @ np.array([0, 0, -1.0])
    expected = np.array([0, 0, 1.0]) - np.array([2, -3, 1.5])
    assert np.allclose(forward, expected / np.linalg.norm(expected))
    assert np.allclose(M[:3, 3], [2, -3, 1.5])
    assert np.allclose(world_to_camera_from_blender(M), T)
    assert np.allclose(invert_rigid(T) @ T, np.eye(4))


def test_parallel_up_is_refused() -> None:
    with pytest.raises(ValueError, match="parallel"):
        look_at_world_to_camera([0, 0, 3], [0, 0, 0])
