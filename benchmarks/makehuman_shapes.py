"""MakeHuman shapes: the MPFB default-human oracle, per-sample cost, retargeting onto extreme shapes
(a report, not a test; the figures of docs/bodies.md "Shapes").

    .venv/bin/python benchmarks/makehuman_shapes.py [--shapes 6]

Prints: the joint cubes vs the rig's ``default_position`` on the raw base mesh and with the default
:class:`MacroShape` (mean / max, mm); the time of the first shaped ``load_makehuman`` (targets read),
of a cached one, of ``reshape_makehuman`` on a template copy (what the dataset stage does per sample)
and of a fresh ``build_makehuman(shape=)`` (medians over ``--shapes`` random shapes); the retarget
quality (worst segment mean / p99, foot skating ratio) of two clips on the base mesh and the
extreme shapes of ``tests/test_shapes.py``. Every figure is wall time: run it on an idle machine.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import bpy
import numpy as np

from datagen.blender.bodies import build_makehuman
from datagen.blender.shapes import reshape_makehuman
from datagen.bodies import makehuman as ba
from datagen.bodies.mh_shape import MacroShape
from tests.retarget_checks import SHORT_CLIPS, retarget_and_measure
from tests.test_shapes import EXTREMES, _copy_body


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shapes", type=int, default=6, help="random shapes to time")
    args = ap.parse_args(argv)
    for name, shape in (("base.obj", None), ("MacroShape()", MacroShape())):
        r = ba.cube_centroids_vs_default_positions(shape=shape)
        err = np.linalg.norm(r["computed"] - r["default"], axis=1) * 1000
        print(f"cubes vs default_position, {name}: mean {err.mean():.2f} mm, max {err.max():.2f} mm "
              f"({r['names'][int(err.argmax())]})")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    base = build_makehuman(name="Base")
    rng = np.random.default_rng(0)
    shapes = [MacroShape(*(float(x) for x in rng.uniform(size=6))) for _ in range(args.shapes)]
    t = time.perf_counter()
    ba.load_makehuman(shape=shapes[0])
    print(f"first shaped load_makehuman (its targets read): {time.perf_counter() - t:.2f} s")
    for s in shapes:
        ba.load_makehuman(shape=s)
    t = time.perf_counter()
    for s in shapes:
        ba.load_makehuman(shape=s)
    print(f"load_makehuman(shape=), targets cached: {(time.perf_counter() - t) / len(shapes) * 1000:.1f} ms")
    reshape, fresh = [], []
    for s in shapes:
        copy = _copy_body(base)
        t = time.perf_counter()
        reshape_makehuman(copy, s)
        reshape.append(time.perf_counter() - t)
        t = time.perf_counter()
        build_makehuman(name="Fresh", shape=s)
        fresh.append(time.perf_counter() - t)
    print(f"reshape_makehuman on a copy: {np.median(reshape) * 1000:.1f} ms median; "
          f"fresh build_makehuman(shape=): {np.median(fresh) * 1000:.1f} ms median")
    for name, shape in [("base mesh", None), *EXTREMES.items()]:
        for rel, start, count in (SHORT_CLIPS[1], SHORT_CLIPS[4]):
            r = retarget_and_measure("makehuman", rel, start, count, **({} if shape is None else {"shape": shape}))
            mean = max(v["mean_deg"] for v in r["segments"].values())
            p99 = max(v["p99_deg"] for v in r["segments"].values())
            print(f"{name:26s} {r['clip']:22s} mean {mean:.2f} deg, p99 {p99:.2f} deg, "
                  f"skating {r['foot_skating_ratio']:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
