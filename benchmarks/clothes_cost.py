"""What clothes cost a dataset sample (a benchmark, not a test).

    .venv/bin/python benchmarks/clothes_cost.py [--num 6] [--render]

Plans ``--num`` MakeHuman samples of the external_pinhole preset (outfit + shoes each) and, on one
:class:`datagen.blender.scene.SampleStage` after a warm-up pass (the per-item templates are built
once per worker; their one-off cost is printed), builds every plan dressed and bare (the same plan
with ``body.clothes = []``), alternating, and prints the median scene-build seconds of each. With
``--render`` it also renders both at the preset's 256 x 256, 16 spp and prints the median
``render_camera`` seconds (Cycles' sync and path tracing of the extra geometry included).
Wall time: run it on an idle machine.
"""

from __future__ import annotations

import argparse
import copy
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main(argv: list[str] | None = None) -> None:
    """Print the build (and render) seconds of dressed and bare samples."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num", type=int, default=6)
    parser.add_argument("--render", action="store_true")
    args = parser.parse_args(argv)

    from datagen.blender.render import render_camera
    from datagen.blender.render_setup import setup_cycles
    from datagen.blender.scene import SampleStage, camera_pose
    from datagen.blender.worker import DATASET_RENDER_SETTINGS
    from datagen.core import cameras
    from datagen.dataset.config import load_config
    from datagen.dataset.sampling import plan_sample, resolve_clips

    cfg = load_config("external_pinhole")
    cfg["body"]["kinds"], cfg["body"]["unclothed_p"] = ["makehuman"], 0.0
    clips = resolve_clips(cfg)
    plans = [plan_sample(cfg, clips, 21, i) for i in range(args.num)]
    stage = SampleStage()
    t0 = time.perf_counter()
    stage.build(copy.deepcopy(plans[0]) | {"body": dict(plans[0]["body"], clothes=[])})
    t1 = time.perf_counter()
    for p in plans:
        stage.build(p)
    t2 = time.perf_counter()
    print(f"first MakeHuman sample (template) {t1 - t0:.2f} s; warm-up pass with every item's template "
          f"{t2 - t1:.2f} s for {args.num} samples, items {sorted({c for p in plans for c in p['body']['clothes']})}")
    times: dict[str, list[float]] = {"dressed": [], "bare": []}
    renders: dict[str, list[float]] = {"dressed": [], "bare": []}
    for p in plans:
        for key, plan in (("dressed", p), ("bare", dict(p, body=dict(p["body"], clothes=[])))):
            t = time.perf_counter()
            sample = stage.build(plan)
            times[key].append(time.perf_counter() - t)
            if args.render:
                setup_cycles(sample.scene, samples=int(cfg["render"]["samples"]), denoise=True, seed=1,
                             **DATASET_RENDER_SETTINGS)
                t = time.perf_counter()
                render_camera(sample.scene, camera_pose(plan, sample), cameras.from_dict(plan["camera"]),
                              camera=stage.camera("pinhole"), persons=sample.meshes,
                              passes=("rgb", "depth", "mask", "parts"))
                renders[key].append(time.perf_counter() - t)
    for key in times:
        line = f"{key}: build median {statistics.median(times[key]):.3f} s"
        if args.render:
            line += f", render_camera median {statistics.median(renders[key]):.2f} s"
        print(line)


if __name__ == "__main__":
    main()
