"""What an environment scene costs a dataset sample (a benchmark, not a test).

    .venv/bin/python benchmarks/environment_cost.py [--num 6] [--env room] [--size 256] [--samples 16]

Plans ``--num`` samples of the external_pinhole_room preset with ``scene.blend = --env`` and, on one
:class:`datagen.blender.scene.SampleStage` (the environment is loaded by a warm-up sample; its one-off
cost is printed), builds and renders (``datagen.blender.worker.render_arrays``: rgb, depth, mask,
parts) each plan in the environment and in the open world (the same plan without its ``scene``: the
body at the origin, the stage's floor), alternating, and prints the median seconds of the scene build
(placement included; each plan is built once before, so that both find its MakeHuman shape parsed),
the render call and Cycles' part of it. Wall time: run it on an idle machine.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main(argv: list[str] | None = None) -> None:
    """Print the median build / render seconds of samples in the environment and in the open world."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num", type=int, default=6)
    parser.add_argument("--env", default="room")
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--samples", type=int, default=16)
    args = parser.parse_args(argv)

    from datagen.blender.scene import SampleStage
    from datagen.blender.worker import render_arrays
    from datagen.dataset.config import load_config, validate
    from datagen.dataset.sampling import plan_sample, resolve_clips

    cfg = load_config("external_pinhole_room")
    cfg["scene"]["blend"] = args.env
    cfg["render"].update(width=args.size, height=args.size, samples=args.samples)
    cfg = validate(cfg)
    clips = resolve_clips(cfg)
    plans = [plan_sample(cfg, clips, 21, i) for i in range(args.num + 1)]
    stage = SampleStage()
    t0 = time.perf_counter()
    for p in (plans[0], {k: v for k, v in plans[0].items() if k != "scene"}):  # templates, the environment
        render_arrays(cfg, p, stage)
    print(f"warm-up (environment load or build, body templates): {time.perf_counter() - t0:.2f} s")
    stats: dict[str, dict[str, list[float]]] = {"environment": {}, "open world": {}}
    for p in plans[1:]:
        stage.build({k: v for k, v in p.items() if k != "scene"})  # the body's shape targets parsed for both
        for key, plan in (("environment", p), ("open world", {k: v for k, v in p.items() if k != "scene"})):
            _, t = render_arrays(cfg, plan, stage)
            for name, value in t.items():
                stats[key].setdefault(name, []).append(value)
    for key, t in stats.items():
        print(f"{key} ({args.env if key == 'environment' else 'floor + sky'}): " + ", ".join(
            f"{name} median {statistics.median(v):.2f} s" for name, v in t.items()))


if __name__ == "__main__":
    main()
