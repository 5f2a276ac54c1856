"""GPU against CPU on the same dataset plans: speed, label equality, image PSNR (a check for a borrowed GPU machine).

    .venv/bin/python benchmarks/gpu_check.py [--num 6] [--presets external_pinhole egocentric_fisheye]
        [--backend OPTIX|CUDA|HIP|ONEAPI|METAL]

Renders the same ``--num`` samples of each preset (after a warm-up sample per device) with
``render.device = "gpu"`` and ``"cpu"`` through :func:`datagen.blender.worker.render_sample`, and
prints per preset: images per second on each device, whether the labels agree (joints, camera,
visibility: equal to 1e-6; masks: share of equal pixels; depth: largest difference) and the PSNR
of the GPU image against the CPU one (the path tracers differ in their random numbers, so this
is a noise figure, not an equality). Exits 2 when Cycles finds no GPU. Sized to finish within a
few minutes at 256 x 256 (--num 6: about 2 minutes on a CPU of this project's 2-core machine).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np


def _numbers(x: Any, prefix: str = "") -> dict[str, float]:
    if isinstance(x, dict):
        return {k: v for key, val in x.items() for k, v in _numbers(val, f"{prefix}.{key}").items()}
    if isinstance(x, list):
        return {k: v for i, val in enumerate(x) for k, v in _numbers(val, f"{prefix}[{i}]").items()}
    if isinstance(x, (int, float)) and not isinstance(x, bool):
        return {prefix: float(x)}
    return {}


def compare(a: Path, b: Path) -> dict[str, float]:
    """Label, mask, depth and image agreement of two renders of the same plans."""
    from datagen.dataset import reader

    worst_label, mask_equal, depth_diff, psnrs = 0.0, [], 0.0, []
    for path in sorted((a / "labels").glob("*.json")):
        la, lb = json.loads(path.read_text()), json.loads((b / "labels" / path.name).read_text())
        na, nb = _numbers({k: la[k] for k in ("joints_2d", "joints_3d_cam", "joints_3d_world", "visibility",
                                              "camera")}), \
            _numbers({k: lb[k] for k in ("joints_2d", "joints_3d_cam", "joints_3d_world", "visibility", "camera")})
        worst_label = max([worst_label, *(abs(na[k] - nb.get(k, np.inf)) for k in na)])
        ma = reader.read_mask(a / la["mask"])
        mb = reader.read_mask(b / lb["mask"])
        mask_equal.append(float((ma == mb).mean()))
        da, db = reader.read_depth(a / la["depth"]), reader.read_depth(b / lb["depth"])
        both = (da > 0) & (db > 0)
        depth_diff = max(depth_diff, float(np.abs(da[both] - db[both]).max()) if both.any() else 0.0)
        ia = reader.read_image(a / la["image"]).astype(np.float64)
        ib = reader.read_image(b / lb["image"]).astype(np.float64)
        psnrs.append(10 * np.log10(255.0 ** 2 / max(float(((ia - ib) ** 2).mean()), 1e-12)))
    return {"label_max_diff": worst_label, "mask_equal_min": min(mask_equal), "depth_max_diff_m": depth_diff,
            "psnr_db_mean": float(np.mean(psnrs))}


def run(cfg: dict[str, Any], out: Path, num: int) -> float:
    """Images per second of ``num`` samples (after a warm-up) on the config's device."""
    from datagen.blender.render_setup import resolve_device
    from datagen.blender.scene import SampleStage
    from datagen.blender.worker import render_sample
    from datagen.dataset.sampling import plan_sample, resolve_clips

    clips = resolve_clips(cfg)
    device = resolve_device(cfg["render"]["device"], cfg["render"]["gpu_backend"])
    stage = SampleStage()
    render_sample(cfg, plan_sample(cfg, clips, 0, 0), out.parent / f"{out.name}_warmup", stage, device)
    t0 = time.perf_counter()
    for i in range(num):
        render_sample(cfg, plan_sample(cfg, clips, 1, i), out, stage, device)
    return num / (time.perf_counter() - t0)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--num", type=int, default=6)
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--presets", nargs="*", default=["external_pinhole", "egocentric_fisheye"])
    parser.add_argument("--backend", default="", help="GPU backend (default: the first Cycles finds)")
    args = parser.parse_args()
    from datagen.core.blender_process import redirect_output

    report = os.fdopen(os.dup(1), "w", buffering=1)
    log = Path(tempfile.gettempdir()) / "posesynth_gpu_check.log"
    with redirect_output(log):
        import bpy

        from datagen.blender.render_setup import RenderDeviceError, resolve_device
        from datagen.dataset.config import load_config

        try:
            gpu = resolve_device("gpu", args.backend)
        except RenderDeviceError as exc:
            print(f"gpu_check: {exc}", file=report)
            return 2
        print(f"Blender {bpy.app.version_string}; GPU {gpu.describe()}; {args.size}x{args.size}, {args.samples} spp "
              f"+ denoising, {args.num} samples per preset; Blender's output: {log}", file=report)
        for preset in args.presets:
            cfg = load_config(preset)
            cfg["render"].update(width=args.size, height=args.size, samples=args.samples, gpu_backend=args.backend)
            with tempfile.TemporaryDirectory() as tmp:
                rates = {}
                for device in ("gpu", "cpu"):
                    cfg["render"]["device"] = device
                    rates[device] = run(cfg, Path(tmp) / device, args.num)
                agree = compare(Path(tmp) / "gpu", Path(tmp) / "cpu")
            print(f"{preset:<20} GPU {rates['gpu']:6.2f} img/s  CPU {rates['cpu']:6.2f} img/s  "
                  f"({rates['gpu'] / rates['cpu']:.1f}x); labels max diff {agree['label_max_diff']:.1e}, masks "
                  f">= {100 * agree['mask_equal_min']:.2f} % equal, depth max diff {agree['depth_max_diff_m']:.1e} m, "
                  f"image PSNR GPU vs CPU {agree['psnr_db_mean']:.1f} dB", file=report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
