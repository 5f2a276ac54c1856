"""Speed of the bpy-free parts that the tests used to time (a benchmark, not a test).

    .venv/bin/python benchmarks/estimator_speed.py [--repeats 20]

Prints, on this machine: parsing + forward kinematics of the longest shared BVH take
(``mocap/cmu_bvh_mb/01_01.bvh``, 2752 frames), estimator A's pictorial-structure inference
on 15 part maps of 32x32 and 64x64 (each max-sum method), and estimator A's 3D stage per
image with the shipped model. Wall and CPU time per call; the first call is a warm-up.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from datagen import mocap
from datagen.core.paths import data_path
from pipeline.selfocc.front_end.pictorial import infer
from pipeline.selfocc.front_end.pictorial_model import PictorialModel, humaneva15_tree


def timed(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Mean wall and CPU seconds of ``fn()`` over ``repeats`` calls after one warm-up call."""
    fn()
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - t0) / repeats, (time.process_time() - c0) / repeats


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()

    bvh = data_path("mocap", "cmu_bvh_mb", "01_01.bvh")
    wall, cpu = timed(lambda: mocap.load(bvh).positions(), max(1, args.repeats // 10))
    print(f"mocap: load + FK of {bvh.name} (2752 frames, 31 joints): {wall:.3f} s wall, {cpu:.3f} s CPU")

    rng = np.random.default_rng(0)
    names, parents = humaneva15_tree()
    for size in (32, 64):
        poses = rng.uniform(0.2 * size, 0.8 * size, size=(200, 15, 2))
        model = PictorialModel.fit(poses, parents=parents, joint_names=names)
        maps = rng.normal(size=(15, size, size))
        for method in ("auto", "dense", "envelope"):
            wall, cpu = timed(lambda m=method, x=maps, pm=model: infer(x, pm, method=m), args.repeats)
            print(f"pictorial: 15 maps of {size}x{size}, method={method}: {wall * 1e3:.2f} ms wall, "
                  f"{cpu * 1e3:.2f} ms CPU per inference")

    from pipeline.common.models import default_checkpoint
    from pipeline.selfocc.stage3d import data
    from pipeline.selfocc.stage3d.model_io import load_stage3d

    stage = load_stage3d(default_checkpoint("selfocc"))
    _, held = data.split_clips(data.discover_clips())
    views = data.build_view_set(held[:1], frames_per_clip=2, seed=0)
    wall, cpu = timed(lambda: stage.estimate(views.pixels[3, 0], data.DEFAULT_CAMERA), max(1, args.repeats // 4))
    print(f"selfocc 3D stage (shipped model): {wall:.3f} s wall, {cpu:.3f} s CPU per image")
    return 0


if __name__ == "__main__":
    sys.exit(main())
