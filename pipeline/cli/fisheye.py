"""Command-line pieces of estimator B, for ``python -m pipeline ... --estimator fisheye`` and standalone use.

    python -m pipeline.fisheye train --data mocap --out runs/lift.pt --steps 20000
    python -m pipeline.fisheye train --data out/ego --init-lifting runs/lift.pt --out runs/full.pt
    python -m pipeline.fisheye evaluate --checkpoint runs/lift.pt --data mocap
    python -m pipeline.fisheye evaluate --checkpoint runs/full.pt --data out/ego_test
    python -m pipeline.fisheye estimate --checkpoint runs/full.pt --image ego.png --out ego.estimate.json

``pipeline/cli/main.py`` can reuse :func:`add_train_arguments` / :func:`run_train` (and the
evaluate / estimate pairs) on its own subparsers. Every ``run_*`` returns a process exit code and
prints errors as one line (no traceback) for bad input: a missing dataset, an unreadable or
mismatched checkpoint, an image of the wrong size.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from datagen.core.camera_samplers import FisheyeSampler
from datagen.core.files import atomic_write_json
from datagen.core.paths import input_file
from pipeline.common.models import checkpoint_or_default
from pipeline.common.nets import BACKBONES
from pipeline.fisheye.checkpoint import CheckpointError, TrainConfig, load_lifting_weights, load_model
from pipeline.fisheye.evaluate import evaluate
from pipeline.fisheye.losses import AC_KINDS, LossWeights
from pipeline.fisheye.mocap_pretrain import HELD_OUT_CLIPS, MocapPairs
from pipeline.fisheye.model import FisheyeConfig, FisheyePoseNet
from pipeline.fisheye.train import StepLoader, train

#: ``--data`` value that selects mocap pairs (lifting pre-training / evaluation without images).
MOCAP = "mocap"


def add_train_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``train``."""
    p.add_argument("--data", required=True,
                   help=f"'{MOCAP}' (pre-train the lifting + calibration part on CMU mocap pairs, no images) or "
                        "a PoseSynth dataset folder (train the full image model)")
    p.add_argument("--out", required=True, type=Path, help="checkpoint NAME.pt (NAME.json is written next to it)")
    p.add_argument("--steps", type=int, default=20_000)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--lr", type=float, default=5e-4)
    p.add_argument("--backbone", type=int, choices=BACKBONES, default=50)
    p.add_argument("--hidden", type=int, default=1024, help="lifting MLP width")
    p.add_argument("--fraction-3d", type=float, default=1.0, help="share of samples with 3D labels (paper: 0.8)")
    p.add_argument("--ac-loss", choices=AC_KINDS, default="l1")
    p.add_argument("--lambda-hm", type=float, default=1e7)
    p.add_argument("--lambda-ac", type=float, default=50.0)
    p.add_argument("--lambda-cal", type=float, default=0.0, help="supervised calibration loss (not in the paper)")
    p.add_argument("--input-noise-px", type=float, default=1.0, help="mocap: noise on the 2D inputs (pixels)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--save-every", type=int, default=1000)
    p.add_argument("--resume", type=Path, help="continue from this checkpoint")
    p.add_argument("--init-lifting", type=Path, help="full model: start the lifting part from this checkpoint")
    p.add_argument("--test-clips", nargs="*", default=None,
                   help=f"clips held out of training (default mocap: {' '.join(HELD_OUT_CLIPS)}; dataset: none)")
    p.add_argument("--workers", type=int, default=2,
                   help="data loader worker processes (datasets; mocap pairs are drawn vectorised in this process)")
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--no-progress", action="store_true")


def _train_config(args: argparse.Namespace, kind: str) -> TrainConfig:
    model = FisheyeConfig(backbone=args.backbone, hidden=args.hidden)
    loss = LossWeights(lambda_hm=args.lambda_hm, lambda_ac=args.lambda_ac, lambda_cal=args.lambda_cal,
                       ac_kind=args.ac_loss)
    return TrainConfig(kind=kind, model=model, loss=loss, lr=args.lr, batch_size=args.batch_size, steps=args.steps,
                       fraction_3d=args.fraction_3d, input_noise_px=args.input_noise_px if kind == "lifting" else 0.0,
                       seed=args.seed, save_every=args.save_every)


def _pose_dataset(root: str, test_clips: Sequence[str] | None, split: str, images: bool,
                  image_size: tuple[int, int] | None = None) -> Any:
    """The dataset (xR-EgoPose 16 joints), letterboxed to ``image_size`` (the model input) when given."""
    from functools import partial

    from pipeline.common.dataset import PoseDataset, split_by_clip
    from pipeline.fisheye.estimate import sample_to_input

    transform = partial(sample_to_input, image_size=tuple(image_size)) if image_size is not None else None
    ds = PoseDataset(root, joint_set="xr_egopose16", load_images=images, transform=transform)
    if not test_clips:
        return ds
    train_set, test_set = split_by_clip(ds, test_clips)
    return train_set if split == "train" else test_set


def run_train(args: argparse.Namespace) -> int:
    """``train``: pre-train on mocap (``--data mocap``) or train the full model on a dataset."""
    try:
        kind = "lifting" if args.data == MOCAP else "full"
        config = _train_config(args, kind)
        if kind == "lifting":
            held = HELD_OUT_CLIPS if args.test_clips is None else tuple(args.test_clips)
            pairs = MocapPairs("train", held_out=held, length=max(1, config.steps * config.batch_size),
                               seed=config.seed)
            source = lambda step: pairs.draw_batch(step, config.batch_size)  # noqa: E731  (vectorised draws)
            model = None
        else:
            ds = _pose_dataset(args.data, args.test_clips, "train", images=True, image_size=config.model.image_size)
            source = StepLoader(ds, config.batch_size, num_workers=args.workers, shuffle=True, seed=config.seed)
            model = None
            if args.init_lifting is not None and args.resume is None:
                torch.manual_seed(config.seed)
                model = FisheyePoseNet(config.model)
                load_lifting_weights(model, args.init_lifting)
        result = train(config, source, out=args.out, resume=args.resume, model=model, device=args.device,
                       progress=not args.no_progress)
    except (CheckpointError, FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    last = result.history[-1] if result.history else {}
    print(f"trained {kind} to step {result.step}; last loss {last.get('total', float('nan')):.4g}; "
          f"checkpoint {args.out}")
    return 0


def add_evaluate_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``evaluate``."""
    p.add_argument("--checkpoint", type=Path, default=None,
                   help="checkpoint (default: the shipped model, pipeline.common.models.default_checkpoint('fisheye'))")
    p.add_argument("--data", required=True,
                   help=f"'{MOCAP}' (held-out mocap pairs; 2D ground truth as input) or a dataset folder")
    p.add_argument("--test-clips", nargs="*", default=None,
                   help="evaluate only these clips (mocap default: the held-out clips; dataset default: all)")
    p.add_argument("--samples", type=int, default=4096, help="mocap: number of pairs")
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=12345, help="mocap: seed of the evaluation pairs")
    p.add_argument("--json", type=Path, help="also write the metrics here")
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")


def run_evaluate(args: argparse.Namespace) -> int:
    """``evaluate``: MPJPE (mm, camera frame, no alignment) overall and per joint."""
    try:
        args.checkpoint = checkpoint_or_default("fisheye", args.checkpoint)
        model, data = load_model(args.checkpoint, map_location=args.device)
        if args.data == MOCAP:
            held = HELD_OUT_CLIPS if args.test_clips is None else tuple(args.test_clips)
            W, H = model.config.image_size  # 2D joints in pixels of the model's input size
            ds = MocapPairs("test", held_out=held, length=args.samples, seed=args.seed,
                            sampler=FisheyeSampler(W, H, fov_deg=model.config.fov_deg))
        else:
            ds = _pose_dataset(args.data, args.test_clips, "test", images=data.kind == "full",
                               image_size=model.config.image_size)
        loader = torch.utils.data.DataLoader(ds, batch_size=args.batch_size, num_workers=args.workers)
        metrics = evaluate(model, loader)
    except (CheckpointError, FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"MPJPE {metrics['mpjpe_mm']:.1f} mm over {metrics['samples']} samples "
          f"(reprojection {metrics['reproj_px']:.2f} px)")
    for name, v in metrics["per_joint_mm"].items():
        print(f"  {name:14s} {v:7.1f} mm")
    for clip, v in metrics.get("per_clip_mm", {}).items():
        print(f"  clip {clip:20s} {v:7.1f} mm")
    if args.json is not None:
        atomic_write_json(args.json, {"checkpoint": str(args.checkpoint), "data": str(args.data), **metrics})
    return 0


def add_estimate_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``estimate``."""
    from pipeline.cli.video_args import IMAGE_HELP, add_video_arguments

    p.add_argument("--checkpoint", type=Path, default=None,
                   help="a full-model checkpoint (default: the shipped model, "
                        "pipeline.common.models.default_checkpoint('fisheye'))")
    p.add_argument("--image", required=True, type=input_file, help=IMAGE_HELP)
    p.add_argument("--out", required=True, type=Path,
                   help="estimate JSON to write (a folder for a folder or glob; the sequence JSON for a video)")
    p.add_argument("--camera", type=Path, help="known camera of the image (a datagen.cameras spec JSON) to report "
                                                 "instead of the predicted one")
    p.add_argument("--one-lens", action="store_true",
                   help="videos: every frame's camera is the clip's lens (the median of the per-frame predictions; "
                        "each frame keeps its own prediction in predicted_camera)")
    p.add_argument("--device", default="cpu")
    add_video_arguments(p, batch_size=16)


def _clip_camera(given: dict[str, Any] | None, one_lens: bool) -> Any:
    """The sequence camera of estimator B: the given one, else the median of the per-frame predictions."""
    from pipeline.fisheye.estimate import median_lens

    def clip_camera(records: list[dict[str, Any]]) -> tuple[dict[str, Any], str]:
        if given is not None:
            return given, "given (--camera)"
        ok = [r for r in records if r["status"] == "ok"] or records
        lens = median_lens([r["predicted_camera"] for r in ok])
        if one_lens:
            for r in records:
                r["camera"] = lens
        return lens, f"median of {len(ok)} per-frame predictions" + (" (every frame's camera)" if one_lens else "")
    return clip_camera


def _run_many(args: argparse.Namespace, inputs: Any, camera: dict[str, Any] | None) -> int:
    """``estimate`` on a folder, glob or video: the model loaded once, frames in batches."""
    from pipeline.cli.video_args import report_images, report_sequence, sequence_options
    from pipeline.common.video import run_images, run_sequence
    from pipeline.fisheye.estimate import confidence_threshold, estimate_images

    opts = sequence_options(args)
    checkpoint = checkpoint_or_default("fisheye", args.checkpoint)
    model, data = load_model(checkpoint, kind="full", map_location=args.device)
    model = model.to(memory_format=torch.channels_last)  # with channels_last inputs: faster CPU convolutions
    threshold = confidence_threshold(data.meta)

    def batch(rgbs: list[Any], names: list[str | None]) -> list[Any]:
        if camera is None:
            return estimate_images(model, rgbs, names, None, threshold)
        size = (camera.get("width"), camera.get("height"))
        fits = [(r.shape[1], r.shape[0]) == size for r in rgbs]
        done = iter(estimate_images(model, [r for r, f in zip(rgbs, fits, strict=True) if f],
                                    [n for n, f in zip(names, fits, strict=True) if f], camera, threshold))
        return [next(done) if f else f"the image is {r.shape[1]}x{r.shape[0]}, --camera {size[0]}x{size[1]}"
                for r, f in zip(rgbs, fits, strict=True)]

    if inputs.kind == "images":
        written, skipped, errors = run_images(inputs, args.out, batch, batch_size=opts.batch_size,
                                              progress=opts.progress, desc="fisheye")
        return report_images(written, skipped, errors, args.out)
    seq = run_sequence(inputs, args.out, batch, estimator="fisheye", clip_camera=_clip_camera(camera, args.one_lens),
                       run_key={"checkpoint": str(Path(checkpoint).resolve()), "camera": camera,
                                "one_lens": bool(args.one_lens), "fps": args.fps}, options=opts)
    return report_sequence(seq, args.out)


def run_estimate(args: argparse.Namespace) -> int:
    """``estimate``: one image -> estimate file (DESIGN.md); a folder / glob -> one each; a video -> a sequence file."""
    from datagen.dataset.estimate_file import write_estimate
    from datagen.dataset.layout import DatasetError
    from datagen.dataset.reader import read_image
    from pipeline.common.video import resolve_inputs
    from pipeline.fisheye.estimate import confidence_threshold, estimate_image

    try:
        camera = json.loads(args.camera.read_text()) if args.camera is not None else None
        inputs = resolve_inputs(args.image)
        if inputs.kind != "image":
            return _run_many(args, inputs, camera)
        checkpoint = checkpoint_or_default("fisheye", args.checkpoint)
        model, data = load_model(checkpoint, kind="full", map_location=args.device)
        est = estimate_image(model, read_image(args.image), image=str(args.image.resolve()), camera=camera,
                             confidence_threshold=confidence_threshold(data.meta))
        write_estimate(args.out, est)  # validates (raises EstimateFileError, a ValueError) and adds parents
    except (CheckpointError, DatasetError, FileNotFoundError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if est.get("low_confidence"):
        print(f"warning: low-confidence estimate: {est['reason']}", file=sys.stderr)
    print(f"wrote {args.out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m pipeline.fisheye {train,evaluate,estimate} ...``."""
    parser = argparse.ArgumentParser(prog="python -m pipeline.fisheye", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, add in (("train", add_train_arguments), ("evaluate", add_evaluate_arguments),
                      ("estimate", add_estimate_arguments)):
        add(sub.add_parser(name))
    args = parser.parse_args(argv)
    run = {"train": run_train, "evaluate": run_evaluate, "estimate": run_estimate}[args.command]
    return run(args)


__all__ = [
    "add_estimate_arguments",
    "add_evaluate_arguments",
    "add_train_arguments",
    "main",
    "run_estimate",
    "run_evaluate",
    "run_train",
]
