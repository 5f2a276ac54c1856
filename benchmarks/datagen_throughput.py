"""Dataset generation throughput per preset (a benchmark, not a test).

    .venv/bin/python benchmarks/datagen_throughput.py [--num 6] [--size 256] [--samples 16]

Renders ``--num`` samples of each preset in this process (the bpy wheel), then prints, per
preset: images per second, images per second per core (Cycles uses every core), the ratio of
total wall time to pure Cycles render time (``bpy.ops.render.render`` of the beauty and the
part-label renders; the aim is <= 1.15), where the rest goes, and the peak resident memory.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from datagen.dataset.config import load_config


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--num", type=int, default=6)
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--presets", nargs="*", default=["external_pinhole", "external_fisheye", "egocentric_fisheye"])
    args = parser.parse_args()
    import bpy

    from datagen.blender.worker import run_indices

    cores = os.cpu_count() or 1
    rows = []
    for preset in args.presets:
        cfg = load_config(preset)
        cfg["render"].update(width=args.size, height=args.size, samples=args.samples)
        with tempfile.TemporaryDirectory() as tmp:
            run_indices(cfg, Path(tmp) / "warmup", 0, [0])  # imports, kernels, clip caches
            t0 = time.perf_counter()
            timings = run_indices(cfg, Path(tmp) / "out", 1, range(args.num))
            wall = time.perf_counter() - t0
        cycles = sum(t["cycles_s"] for t in timings)
        build = sum(t["build_s"] for t in timings)
        other = sum(t["render_call_s"] - t["cycles_s"] for t in timings)
        write = sum(t["write_s"] for t in timings)
        rows.append((preset, args.num / wall, args.num / wall / cores, wall / cycles, build / args.num,
                     other / args.num, write / args.num))
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"Blender {bpy.app.version_string}, {args.size}x{args.size}, {args.samples} spp, {cores} cores, "
          f"{args.num} samples per preset")
    print(f"{'preset':<20} {'img/s':>7} {'img/s/core':>10} {'wall/cycles':>11} {'scene s':>8} "
          f"{'passes s':>9} {'write s':>8}")
    for preset, rate, per_core, ratio, build, other, write in rows:
        print(f"{preset:<20} {rate:7.3f} {per_core:10.3f} {ratio:11.2f} {build:8.3f} {other:9.3f} {write:8.3f}")
    print(f"peak resident memory {peak_mb:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
