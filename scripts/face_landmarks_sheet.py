#!/usr/bin/env python3
"""Close-up renders of each body's face keypoints from the front, 60 degrees to its left and behind.

Usage::

    .venv/bin/python scripts/face_landmarks_sheet.py [--out docs/face_landmarks_closeups.png]

Each tile is a 256 x 256 pinhole (f = 400 px) render 0.7 m from the head with the five face
keypoints drawn where the camera model projects them, coloured by name (nose yellow, left eye
blue, right eye red, left ear magenta, right ear green; filled: visibility 2, ring: 1), their
visibility computed from the render as in the dataset labels
(:func:`datagen.dataset.labels.surface_visibility`). Needs bpy.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

#: BGR colour of each face keypoint.
COLOURS = {"nose": (0, 255, 255), "left_eye": (255, 128, 0), "right_eye": (0, 0, 255), "left_ear": (255, 0, 255),
           "right_ear": (0, 255, 0)}


def tile(kind: str, azimuth_deg: float) -> np.ndarray:
    """One close-up (BGR uint8, 256 x 256) of body ``kind`` seen from ``azimuth_deg`` (0 = its front)."""
    import bpy
    import cv2

    from datagen.blender import bodies
    from datagen.blender.landmarks import face_keypoints
    from datagen.blender.render import render_camera
    from datagen.blender.render_setup import setup_cycles
    from datagen.core.cameras import Pinhole
    from datagen.dataset.labels import project_joints, surface_visibility
    from datagen.dataset.rigs import external_camera

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.world = bpy.data.worlds.new("grey")
    scene.world.use_nodes = True
    arm = bodies.build_body(kind)
    meshes = bodies.body_meshes(arm)
    names, P, _ = face_keypoints(arm, meshes, bodies.bone_map_of(arm))
    target = np.array(arm.data.bones["Head"].head_local) + np.array([0.0, -0.03, 0.06])
    T = external_camera(target, np.array([0.0, -1.0, 0.0]), math.radians(azimuth_deg), math.radians(5), 0.7, 0.0)
    cam = Pinhole(fx=400, fy=400, cx=127.5, cy=127.5, width=256, height=256)
    setup_cycles(scene, samples=8, denoise=False, seed=0)
    out = render_camera(scene, T, cam, persons=meshes, passes=("rgb", "depth", "mask"))
    Pc, uv, inside, imaged = project_joints(cam, T, P)
    vis = surface_visibility(uv, Pc, inside, out["depth"], out["mask"], imaged=imaged)
    img = np.ascontiguousarray(out["rgb"][:, :, ::-1])
    for n, (u, v), code in zip(names, uv, vis, strict=True):
        cv2.circle(img, (round(u), round(v)), 4, COLOURS[n], -1 if code == 2 else 1, cv2.LINE_AA)
    cv2.putText(img, f"{kind} az {azimuth_deg:.0f} v={vis.tolist()}", (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                (255, 255, 255), 1, cv2.LINE_AA)
    return img


def main(argv: list[str] | None = None) -> int:
    """Render the 3 x 3 sheet (bodies x views) and write it."""
    import cv2

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/face_landmarks_closeups.png")
    args = ap.parse_args(argv)
    rows = [np.hstack([tile(kind, az) for az in (0.0, 60.0, 180.0)])
            for kind in ("makehuman", "mannequin", "quaternius")]
    cv2.imwrite(args.out, np.vstack(rows))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
