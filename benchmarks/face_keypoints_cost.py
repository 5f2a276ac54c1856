"""What the face keypoints cost per sample, and how exact they are (a benchmark, not a test).

    .venv/bin/python benchmarks/face_keypoints_cost.py [--repeats 20]

For a MakeHuman and a mannequin sample built on one :class:`datagen.blender.scene.SampleStage`
(the external_pinhole preset, posed at a planned CMU frame), times
:func:`datagen.blender.landmarks.face_keypoints` (the evaluated mesh from the depsgraph: what the
sample build does) and compares its points with linear blend skinning of the same vertices in
numpy from their weights and the posed bone matrices (the alternative it was chosen over).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from tests.skinning_oracle import lbs_points  # noqa: E402  (the numpy skinning the tests use as their oracle)


def main(argv: list[str] | None = None) -> int:
    """Print the timings and the agreement per body."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args(argv)
    import bpy  # noqa: F401  (first: the wheel puts Blender's own modules on the path)

    from datagen.blender.clothes import skin_meshes
    from datagen.blender.landmarks import body_landmarks, face_keypoints
    from datagen.blender.scene import SampleStage
    from datagen.dataset.config import load_config
    from datagen.dataset.sampling import plan_sample, resolve_clips

    cfg = load_config("external_pinhole")
    cfg["motion"]["clips"] = ["mocap/cmu_bvh_mb/02_01.bvh"]
    clips = resolve_clips(cfg)
    stage = SampleStage()
    for kind in ("makehuman", "mannequin"):
        cfg["body"]["kinds"] = [kind]
        s = stage.build(plan_sample(cfg, clips, 1, 0))
        times = []
        for _ in range(args.repeats):
            t = time.perf_counter()
            _, P, source = face_keypoints(s.armature, skin_meshes(s.meshes), s.bone_map)
            times.append(time.perf_counter() - t)
        t = time.perf_counter()
        ref = lbs_points(s.armature, skin_meshes(s.meshes)[0], body_landmarks(s.armature, s.bone_map)[0])
        t_lbs = time.perf_counter() - t
        print(f"{kind}: {len(s.meshes[0].data.vertices)} vertices, landmarks from {source}; face_keypoints "
              f"median {1e3 * np.median(times):.2f} ms (max {1e3 * max(times):.2f}); python LBS of the landmark "
              f"vertices {1e3 * t_lbs:.1f} ms; max |LBS - evaluated| {np.abs(ref - P).max():.1e} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
