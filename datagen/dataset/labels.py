"""Per-sample ground truth (bpy-free): projection, visibility, the label dict of the dataset contract.

Label fields (DESIGN.md "Dataset on disk"; names are a contract):
``id, seed, image, depth, mask, width, height, joint_names, joints_2d`` (pixels, OpenCV
convention: (0, 0) is the centre of the top-left pixel), ``joints_3d_cam`` (metres, OpenCV
camera frame: x right, y down, z forward), ``joints_3d_world`` (metres, Blender world, Z up),
``visibility`` (per joint: 0 outside the image, 1 inside but occluded, 2 visible),
``camera`` = {``model``, ``fx``, ``fy``, ``cx``, ``cy``, ``k``, ``fov_deg``, ``width``,
``height``, ``rig``, ``world_to_camera`` (4x4, OpenCV convention)}, ``body``, ``motion`` =
{``source``, ``frame``}; plus ``depth_definition`` ("camera_z": the depth image holds the
OpenCV camera z of the surface, metres, 0 where there is no surface), ``mask_definition``,
``bbox`` (x, y, w, h pixels of the person mask) and ``label_version``.

Face keypoints (label_version 2; docs/dataset.md "Face keypoints"): ``keypoint_names`` (a subset
of COCO's ``nose, left_eye, right_eye, left_ear, right_ear`` in that order; empty when the body
defines none), ``keypoints_2d`` (pixels, same convention as ``joints_2d``), ``keypoints_3d_cam``
(metres, OpenCV camera frame), ``keypoints_3d_world`` (metres, world), ``keypoint_visibility`` (0
outside the image, 1 inside but occluded, 2 visible: the joints' codes, with the tighter test of
:func:`surface_visibility` since these points lie on the skin), ``keypoint_source`` (``"body"``,
``"bone_map"`` or ``"none"``: where the landmark definition came from) and
``keypoint_definition`` (text). They are points on the body's mesh (mesh vertices combined with
fixed weights), projected with the same camera model as the joints. ``joint_names`` and the
``joints_*`` fields are unchanged. Labels of version 1 have none of these fields.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from datagen.core.cameras import CameraModel
from datagen.core.geometry import transform_points

LABEL_VERSION = 2

#: A joint counts as visible when the surface seen at its pixel is at most this much nearer
#: than the joint (metres): joints sit inside the body, about a limb radius behind the skin.
VISIBILITY_DEPTH_TOLERANCE_M = 0.12

#: A joint whose pixel shows one of its own parts still counts as occluded when that surface is more
#: than this much nearer than the joint (metres): e.g. the hips seen from a head-mounted camera through
#: the belly, 30-40 cm of body in front of them. Limbs and the trunk are thinner than this from any side.
OWN_PART_MAX_DEPTH_M = 0.25

OUTSIDE, OCCLUDED, VISIBLE = 0, 1, 2

#: A surface point (a face keypoint, on the skin) counts as visible when the surface seen at its pixel is
#: within this distance of the point along its ray (metres): the pixel shows the point itself, not a
#: surface in front of it (a cheek, a hand, the back of the head) nor one behind it.
SURFACE_DEPTH_TOLERANCE_M = 0.03

#: The label's ``keypoint_definition``.
KEYPOINT_DEFINITION = ("face landmarks (COCO nose, eyes, ears) as fixed combinations of the body mesh's vertices, "
                       "posed with the mesh; visibility 2 when a pixel within 1 px of the projection shows the person "
                       f"at most {SURFACE_DEPTH_TOLERANCE_M:g} m from the point along its ray, "
                       "1 otherwise inside the image, 0 outside")


def project_joints(camera: CameraModel, world_to_camera: np.ndarray,
                   joints_world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Camera-frame joints (J, 3), their pixels (J, 2), ``inside`` and ``imaged`` masks (J,).

    ``inside``: the pixel lies on the image (-0.5 <= u < W - 0.5, same for v) and, for a pinhole,
    the joint is in front of the camera. ``imaged``: inside and within the model's field of view
    (a fisheye image's corners can lie beyond its image circle, where nothing is imaged).
    """
    cam = transform_points(world_to_camera, joints_world)
    uv = np.asarray(camera.project(cam), dtype=np.float64)
    with np.errstate(invalid="ignore"):
        inside = ((uv[:, 0] >= -0.5) & (uv[:, 0] < camera.width - 0.5)
                  & (uv[:, 1] >= -0.5) & (uv[:, 1] < camera.height - 0.5))
    if camera.model == "pinhole":
        inside &= cam[:, 2] > 1e-3
    imaged = inside & camera.in_fov(cam)
    return cam, uv, inside, imaged


def visibility(uv: np.ndarray, z: np.ndarray, inside: np.ndarray, depth: np.ndarray, person: np.ndarray,
               parts: np.ndarray | None = None, joint_parts: Sequence[Sequence[int]] | None = None,
               tolerance: float = VISIBILITY_DEPTH_TOLERANCE_M, imaged: np.ndarray | None = None) -> np.ndarray:
    """Visibility per joint from the rendered scene (0 outside, 1 occluded, 2 visible).

    A joint inside the image is visible when the pixel nearest to its projection shows the
    person and either shows one of the joint's own body parts (``parts`` image of part ids and
    ``joint_parts[j]``, the parts adjacent to joint j) no more than :data:`OWN_PART_MAX_DEPTH_M`
    in front of the joint, or any surface no more than ``tolerance`` metres in front of it
    (``depth`` holds camera z, 0 or inf where empty). Otherwise something is in front of it, or
    (``imaged`` False) the lens does not image it: occluded.
    """
    H, W = depth.shape
    out = np.full(len(uv), OUTSIDE, dtype=np.int64)
    for j in np.flatnonzero(inside):
        u, v = int(np.rint(uv[j, 0])), int(np.rint(uv[j, 1]))
        u, v = min(max(u, 0), W - 1), min(max(v, 0), H - 1)
        out[j] = OCCLUDED
        if imaged is not None and not imaged[j]:
            continue
        if not person[v, u]:
            continue  # the joint's pixel shows background: the body is not in front of the joint
        own = parts is not None and joint_parts is not None and int(parts[v, u]) in joint_parts[j]
        d = float(depth[v, u])
        if np.isfinite(d) and d >= z[j] - (OWN_PART_MAX_DEPTH_M if own else tolerance):
            out[j] = VISIBLE
    return out


def surface_visibility(uv: np.ndarray, cam: np.ndarray, inside: np.ndarray, depth: np.ndarray, person: np.ndarray,
                       tolerance: float = SURFACE_DEPTH_TOLERANCE_M, imaged: np.ndarray | None = None) -> np.ndarray:
    """Visibility (0 outside, 1 occluded, 2 visible) of points on the body's surface (face keypoints).

    ``cam``: (K, 3) camera-frame points (metres, OpenCV); ``depth``: camera z image (0 or inf where empty).
    A point inside the image is visible when a pixel within one pixel of its projection (the 3 x 3
    pixels around the nearest one: a point on the silhouette, such as an ear in a front view, may
    fall just off the body at the nearest pixel centre) shows the person with a surface within
    ``tolerance`` of the point along its ray (the camera-z difference scaled by |P| / |z|, so that
    fisheye points far off-axis get the same test); otherwise (something nearer, e.g. the back of
    the head for a nose seen from behind, or the lens does not image it) occluded.
    """
    H, W = depth.shape
    out = np.full(len(uv), OUTSIDE, dtype=np.int64)
    for j in np.flatnonzero(inside):
        out[j] = OCCLUDED
        if imaged is not None and not imaged[j]:
            continue
        u, v = min(max(int(np.rint(uv[j, 0])), 0), W - 1), min(max(int(np.rint(uv[j, 1])), 0), H - 1)
        rows, cols = slice(max(v - 1, 0), v + 2), slice(max(u - 1, 0), u + 2)
        d = np.where(person[rows, cols], depth[rows, cols], np.inf)
        z = float(cam[j, 2])
        scale = float(np.linalg.norm(cam[j])) / max(abs(z), 1e-3)
        with np.errstate(invalid="ignore"):
            if (np.abs(d - z) * scale <= tolerance).any():
                out[j] = VISIBLE
    return out


def keypoint_fields(camera: CameraModel, world_to_camera: np.ndarray, names: Sequence[str],
                    points_world: np.ndarray | None, source: str, depth: np.ndarray,
                    person: np.ndarray) -> dict[str, Any]:
    """The face-keypoint fields of a label (see the module docstring); ``points_world``: (K, 3) metres."""
    pts = np.zeros((0, 3)) if points_world is None else np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    if len(pts) != len(names):
        raise ValueError(f"{len(names)} keypoint names but {len(pts)} points")
    if len(pts):
        cam, uv, inside, imaged = project_joints(camera, world_to_camera, pts)
        vis = surface_visibility(uv, cam, inside, depth, person, imaged=imaged)
    else:
        cam, uv, vis = np.zeros((0, 3)), np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
    return {"keypoint_names": list(names), "keypoints_2d": uv.tolist(), "keypoints_3d_cam": cam.tolist(),
            "keypoints_3d_world": pts.tolist(), "keypoint_visibility": vis.tolist(),
            "keypoint_source": str(source), "keypoint_definition": KEYPOINT_DEFINITION}


def mask_bbox(person: np.ndarray) -> list[float]:
    """(x, y, w, h) of the person mask's bounding box, zeros if empty.

    x, y are the first column and row index holding the person and w, h the box size in pixels:
    in corner-origin (COCO) coordinates these are the box's edges; in the labels' OpenCV
    convention the box spans [x - 0.5, x - 0.5 + w] (same for y).
    """
    ys, xs = np.nonzero(person)
    if len(xs) == 0:
        return [0.0, 0.0, 0.0, 0.0]
    return [float(xs.min()), float(ys.min()), float(xs.max() - xs.min() + 1), float(ys.max() - ys.min() + 1)]


def camera_label(camera: CameraModel, world_to_camera: np.ndarray, rig: str) -> dict[str, Any]:
    """The ``camera`` field: the model's spec, its rig and world_to_camera (4x4 OpenCV)."""
    spec = camera.to_dict()
    spec.setdefault("k", [])
    spec["rig"] = rig
    spec["world_to_camera"] = np.asarray(world_to_camera, dtype=np.float64).tolist()
    return spec


def make_label(*, sample_id: str, seed: int, files: Mapping[str, str], camera: CameraModel,
               world_to_camera: np.ndarray, rig: str, joint_names: Sequence[str], joints_world: np.ndarray,
               depth: np.ndarray, person: np.ndarray, parts: np.ndarray | None,
               joint_parts: Sequence[Sequence[int]] | None, body: Mapping[str, Any],
               motion: Mapping[str, Any], extra: Mapping[str, Any] | None = None,
               keypoint_names: Sequence[str] = (), keypoints_world: np.ndarray | None = None,
               keypoint_source: str = "none") -> dict[str, Any]:
    """Assemble one sample's label dict (see the module docstring for the fields).

    ``keypoint_names`` / ``keypoints_world`` (K, 3, world metres): the body's face keypoints
    (none by default: the label says so with empty lists and ``keypoint_source = "none"``).
    """
    if camera.width is None or camera.height is None:
        raise ValueError("the camera model must know the image size")
    joints_world = np.asarray(joints_world, dtype=np.float64)
    cam, uv, inside, imaged = project_joints(camera, world_to_camera, joints_world)
    vis = visibility(uv, cam[:, 2], inside, depth, person, parts, joint_parts, imaged=imaged)
    label: dict[str, Any] = {
        "label_version": LABEL_VERSION,
        "id": sample_id,
        "seed": int(seed),
        "image": files["image"],
        "depth": files["depth"],
        "mask": files["mask"],
        "width": int(camera.width),
        "height": int(camera.height),
        "joint_names": list(joint_names),
        "joints_2d": uv.tolist(),
        "joints_3d_cam": cam.tolist(),
        "joints_3d_world": joints_world.tolist(),
        "visibility": vis.tolist(),
        "camera": camera_label(camera, world_to_camera, rig),
        "body": dict(body),
        "motion": dict(motion),
        "bbox": mask_bbox(person),
        "depth_definition": "camera_z",
        "mask_definition": "uint8 PNG: 0 background, else 1 + body part id (see manifest part_names)",
        **keypoint_fields(camera, world_to_camera, keypoint_names, keypoints_world, keypoint_source, depth, person),
    }
    if extra:
        label.update(extra)
    return label
