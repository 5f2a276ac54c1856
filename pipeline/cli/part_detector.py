"""``python -m pipeline.selfocc.part_detector train|pck``: the part detector's command line.

    python -m pipeline.selfocc.part_detector train --data out/selfocc_train --out models/selfocc/part_detector.pt
    python -m pipeline.selfocc.part_detector pck --model-dir models/selfocc --data out/selfocc_test

A module of its own because ``pck`` evaluates the front ends (:mod:`pipeline.selfocc.front_end.detect`),
which are built on :mod:`pipeline.selfocc.front_end.part_detector`: the detector module does not import
them back; its ``__main__`` block only hands over to :func:`main`.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import torch

from datagen.core.files import atomic_write_json
from pipeline.common.checkpoints import checkpoint_json_path
from pipeline.selfocc.front_end import part_detector
from pipeline.selfocc.front_end.part_detector_training import train_part_detector


def _cmd_train(args: argparse.Namespace) -> int:
    out = train_part_detector(args.data, Path(args.out), steps=args.steps, batch_size=args.batch_size, lr=args.lr,
                              seed=args.seed, progress=not args.no_progress, resume=not args.fresh,
                              save_every=args.save_every, stop_at=args.stop_at)
    meta = json.loads(checkpoint_json_path(out).read_text())
    losses = meta.get("losses") or [{}]
    print(json.dumps({"checkpoint": str(out), "step": meta["step"], "first_loss": losses[0].get("loss"),
                      "last_loss": losses[-1].get("loss"), "train_seconds": meta.get("train_seconds")}))
    return 0


def _cmd_pck(args: argparse.Namespace) -> int:
    from pipeline.selfocc.evaluation.front_ends import evaluate_front_ends

    result = evaluate_front_ends(Path(args.model_dir), Path(args.data), alpha=args.alpha,
                                 front_ends=args.front_ends, progress=not args.no_progress)
    text = json.dumps(result, indent=1)
    if args.out:
        atomic_write_json(Path(args.out), result)
    print(text)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``train`` a part detector or report ``pck`` of the front ends on a rendered dataset."""
    p = argparse.ArgumentParser(prog="python -m pipeline.selfocc.part_detector",
                                description=(part_detector.__doc__ or "").split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train", help="train on PoseSynth datasets")
    t.add_argument("--data", nargs="+", required=True, help="dataset folders")
    t.add_argument("--out", required=True, help="checkpoint NAME.pt (pictorial.npz is written next to it)")
    t.add_argument("--steps", type=int, default=1500)
    t.add_argument("--batch-size", type=int, default=32)
    t.add_argument("--lr", type=float, default=1e-3)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--save-every", type=int, default=250)
    t.add_argument("--fresh", action="store_true", help="do not resume from an existing checkpoint")
    t.add_argument("--stop-at", type=int, default=None, help="checkpoint and stop after this step (resume later)")
    t.add_argument("--threads", type=int, default=1,
                   help="torch intra-op threads (1: on a shared 2-core machine 2 threads ran ~10x slower)")
    t.add_argument("--no-progress", action="store_true")
    t.set_defaults(func=_cmd_train)
    e = sub.add_parser("pck", help="PCK@alpha (torso) per joint of the front ends on a dataset")
    e.add_argument("--model-dir", required=True, help="folder with part_detector.pt and pictorial.npz")
    e.add_argument("--data", required=True, help="dataset folder")
    e.add_argument("--alpha", type=float, default=0.2)
    e.add_argument("--front-ends", nargs="+", default=["parts", "parts+selfocc"])
    e.add_argument("--out", help="also write the result JSON here")
    e.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    e.add_argument("--no-progress", action="store_true")
    e.set_defaults(func=_cmd_pck)
    args = p.parse_args(argv)
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    try:
        return int(args.func(args))
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
