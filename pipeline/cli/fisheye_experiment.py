"""Estimator B's CPU-sized training recipe, the shipped checkpoint and its evaluation report.

``python -m pipeline.fisheye.experiment``: the command line of :mod:`pipeline.fisheye.experiment`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path

import torch

from pipeline.fisheye.experiment import Recipe, run
from pipeline.fisheye.experiment_settings import PAPER_MPJPE_MM


def main(argv: Sequence[str] | None = None) -> int:
    """CLI of :func:`run`."""
    from pipeline.common.models import default_checkpoint

    p = argparse.ArgumentParser(prog="python -m pipeline.fisheye.experiment", description=__doc__.split("\n")[0])
    p.add_argument("--train", type=Path, required=True, help="training renders (pipeline/fisheye/datasets/train.toml)")
    p.add_argument("--test", type=Path, required=True,
                   help="held-out test renders (pipeline/fisheye/datasets/test.toml)")
    p.add_argument("--work", type=Path, default=Path("out/fisheye_work"), help="intermediate checkpoints (resume)")
    p.add_argument("--checkpoint", type=Path, default=default_checkpoint("fisheye"), help="the exported model")
    p.add_argument("--report", type=Path, default=Path("docs/fisheye_report"))
    for f in dataclasses.fields(Recipe):
        p.add_argument("--" + f.name.replace("_", "-"), type=type(f.default), default=f.default)
    p.add_argument("--only-pretrain", action="store_true", help="stop after the mocap pre-trainings")
    p.add_argument("--threads", type=int, default=0,
                   help="torch CPU threads (0: torch's default; 1 is faster on a machine busy rendering)")
    p.add_argument("--device", default="cpu", help="where the networks train (cpu, cuda, cuda:1, ...)")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    recipe = Recipe(**{f.name: getattr(args, f.name) for f in dataclasses.fields(Recipe)})
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    results = run(args.train, args.test, args.work, args.checkpoint, args.report, recipe, progress=not args.no_progress,
                  only_pretrain=args.only_pretrain, device=args.device)
    if args.only_pretrain:
        for name, m in results["mocap_lifting"].items():
            extra = results["lifting"][name]
            gt = extra.get("renders_gt2d")
            tail = f", test renders' 2D {gt['mpjpe_mm']:.1f} mm" if gt else ""
            print(f"lifting {name:5s} held-out mocap {m['mpjpe_mm']:.1f} mm, on rendered bodies "
                  f"{extra['bodies']['mpjpe_mm']:.1f} mm{tail}")
        print(f"results {args.work / 'lifting.json'}")
        return 0
    for name, r in results["settings"].items():
        print(f"{name:8s} MPJPE {r['detected']['mpjpe_mm']:.1f} mm (ground-truth 2D: {r['gt2d']['mpjpe_mm']:.1f} mm)"
              f"  paper: {PAPER_MPJPE_MM.get(name, float('nan')):.1f}")
    print(f"checkpoint {args.checkpoint}; report {args.report / 'report.md'}")
    print(json.dumps({"seconds": round(results["seconds"], 1)}))
    return 0
