#!/usr/bin/env python3
"""Derive the shipped bodies' face landmarks and print them as bone-map ``"landmarks"`` sections.

Usage::

    .venv/bin/python scripts/derive_face_landmarks.py [--check] [--bodies makehuman quaternius]

The rules are in :mod:`datagen.bodies.landmark_derivation` (MakeHuman: bpy-free from the asset
files; Quaternius: from the head mesh as Blender's glTF importer builds it, so bpy is needed).
``--check`` prints nothing but the differences and exits 1 when a bone map's section differs
from the derivation (same ids and meshes, weights within 1e-4: barycentric weights differ in the
sixth decimal between Blender versions). Checked on bpy 4.2, 5.0 and the Blender 3.4 binary.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))


def derived(body: str) -> dict:
    """The landmarks of ``body`` ("makehuman" | "quaternius"), name -> :class:`Landmark`."""
    from datagen.bodies import landmark_derivation as ld

    if body == "makehuman":
        return ld.derive_makehuman()
    import bpy  # noqa: F401  (first: the wheel puts Blender's own modules on the path)
    import numpy as np

    from datagen.blender import bodies

    arm = bodies.build_body("quaternius")
    mesh = next(m for m in bodies.body_meshes(arm) if m.get("posesynth_mesh") == ld.QUATERNIUS_HEAD_MESH).data
    co = np.array([v.co for v in mesh.vertices], dtype=np.float64)
    faces = [tuple(p.vertices) for p in mesh.polygons]
    return ld.derive_quaternius(co, faces, [p.material_index for p in mesh.polygons])


def main(argv: list[str] | None = None) -> int:
    """Print (or ``--check``) the derived landmarks of each body."""
    from datagen.bodies.bone_map import load_bone_map
    from datagen.bodies.landmarks import landmarks_to_json, same_landmarks

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with the bone maps, exit 1 on a difference")
    ap.add_argument("--bodies", nargs="+", default=["makehuman", "quaternius"], choices=["makehuman", "quaternius"])
    args = ap.parse_args(argv)
    bone_maps = {"makehuman": "makehuman_cmu_mb", "quaternius": "quaternius"}
    status = 0
    for body in args.bodies:
        got = derived(body)
        if args.check:
            have = load_bone_map(bone_maps[body]).landmarks
            if not same_landmarks(have, got):
                print(f"{body}: bone map {bone_maps[body]} differs from the derivation:\n"
                      f"  bone map: {json.dumps(landmarks_to_json(have))}\n"
                      f"  derived:  {json.dumps(landmarks_to_json(got))}")
                status = 1
        else:
            print(f"// {body} ({bone_maps[body]}.json)")
            lines = [f"    {json.dumps(k)}: {json.dumps(v)}" for k, v in landmarks_to_json(got).items()]
            print('  "landmarks": {\n' + ",\n".join(lines) + "\n  },")
    return status


if __name__ == "__main__":
    sys.exit(main())
