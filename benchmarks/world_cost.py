"""What a world costs per sample: the same samples rendered with the procedural world, with an HDRI at
several importance-map resolutions, and with occluders (seconds per sample, build + render + write).

    .venv/bin/python benchmarks/world_cost.py [--num 6] [--size 256] [--samples 16] [--maps 256 1024]

Every case renders the same plans (external_pinhole, one warm-up first) on one stage, only the world (or the
occluders) changed; the HDRI is drawn per sample from Blender's bundled eight as the presets do.
"""

from __future__ import annotations

import argparse
import copy
import os
import tempfile
import time
from pathlib import Path
from typing import Any


def run_case(cfg: dict[str, Any], plans: list[dict[str, Any]], stage: Any, out: Path) -> float:
    """Mean seconds per sample of ``plans`` after the first (a warm-up)."""
    from datagen.blender.worker import render_sample

    times = []
    for k, plan in enumerate(plans):
        t0 = time.perf_counter()
        render_sample(cfg, plan, out, stage)
        if k:
            times.append(time.perf_counter() - t0)
    return sum(times) / len(times)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--num", type=int, default=6)
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--maps", type=int, nargs="*", default=[256, 1024])
    args = parser.parse_args()
    from datagen.core.blender_process import redirect_output

    report = os.fdopen(os.dup(1), "w", buffering=1)
    with redirect_output(Path(tempfile.gettempdir()) / "posesynth_world_cost.log"):
        import bpy

        from datagen.blender import worlds
        from datagen.blender.scene import SampleStage
        from datagen.dataset.config import load_config
        from datagen.dataset.sampling import plan_sample, resolve_clips

        cfg = load_config("external_pinhole")
        cfg["render"].update(width=args.size, height=args.size, samples=args.samples, device="cpu")
        clips = resolve_clips(cfg)
        base = [plan_sample(cfg, clips, 1, i) for i in range(args.num + 1)]
        hdris = [p for p in (plan_sample(cfg, clips, 1, i) for i in range(200)) if p["world"]["kind"] == "hdri"]

        def variant(kind: str, occluded: bool = False) -> list[dict[str, Any]]:
            out = []
            for k, p in enumerate(base):
                q = copy.deepcopy(p)
                q["world"] = copy.deepcopy(hdris[k % len(hdris)]["world"]) if kind == "hdri" else {
                    "kind": "procedural", "hdri": None, "backplate": None}
                q["occluders"] = [{"shape": "box", "size_m": [0.5, 0.5, 0.7], "along": 0.55, "offset_m": [0.2, 0.0],
                                   "yaw": 0.4, "colour": [0.4, 0.3, 0.2], "roughness": 0.6}] if occluded else []
                out.append(q)
            return out

        stage = SampleStage()
        print(f"Blender {bpy.app.version_string}, {args.size}x{args.size}, {args.samples} spp + denoising, "
              f"{os.cpu_count()} cores, {args.num} samples per case after a warm-up", file=report, flush=True)
        with tempfile.TemporaryDirectory() as tmp:
            cases: list[tuple[str, list[dict[str, Any]], int]] = [("procedural", variant("procedural"), 0)]
            cases += [(f"hdri, map {m}", variant("hdri"), m) for m in args.maps]
            cases += [("procedural + 1 occluder", variant("procedural", True), 0)]
            for name, plans, res in cases:
                if res:
                    worlds.HDRI_MAP_RESOLUTION = res
                s = run_case(cfg, plans, stage, Path(tmp) / name.replace(" ", "_").replace(",", ""))
                print(f"  {name:28s} {s:6.3f} s/sample", file=report, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
