"""PoseSynth dataset generation CLI.

    python -m datagen --config FILE|PRESET --out DIR --num N --seed S [--shard I/N] [--backend local|ray]
        [--sequence-length L [--sequence-step S]]
    blender -b --python datagen/__main__.py -- --config ... (the same arguments, after "--")

Presets: external_pinhole, external_fisheye, egocentric_fisheye, external_pinhole_plain,
external_pinhole_room, egocentric_fisheye_sequences
(datagen/dataset/presets/*.toml). ``--sequence-length L`` renders sequences of L consecutive mocap
frames (``--sequence-step S`` apart) instead of independent samples; ``--num`` then counts frames
(a multiple of L; docs/dataset.md, "Sequences").
Rerunning the same command after a kill completes the set; the same seed gives the same
samples however the work is sharded. Exit status 0 on success, 2 on bad input (or, inside
a Blender binary, when no project environment matches its Python), 1 when rendering or
anything else failed — also inside Blender without ``--python-exit-code``
(:mod:`datagen.blender.bootstrap`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _shard(text: str) -> tuple[int, int]:
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--shard must look like I/N (e.g. 0/4), got {text!r}") from None
    if not (n >= 1 and 0 <= i < n):
        raise argparse.ArgumentTypeError(f"--shard {text}: need 0 <= I < N")
    return i, n


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m datagen", description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", required=True, help="a TOML config file or a preset name")
    parser.add_argument("--out", required=True, type=Path, help="output dataset directory")
    parser.add_argument("--num", required=True, type=int, help="number of samples in the dataset")
    parser.add_argument("--seed", type=int, default=0, help="global seed (default 0)")
    parser.add_argument("--shard", type=_shard, default=(0, 1), help="render only shard I of N (I/N)")
    parser.add_argument("--backend", choices=("local", "ray"), default="local")
    parser.add_argument("--workers", type=int, default=None, help="Ray: number of shards (default: CPU count)")
    parser.add_argument("--address", default=None, help="Ray: cluster address (default: start a local one)")
    parser.add_argument("--sequence-length", type=int, default=None,
                        help="frames per rendered sequence (overrides sequence.length; 1 = independent samples)")
    parser.add_argument("--sequence-step", type=int, default=None,
                        help="mocap frames between a sequence's rendered frames (overrides sequence.step)")
    return parser


def main(argv: list[str] | None = None) -> int:
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    args = build_parser().parse_args(argv)
    from datagen.dataset.config import ConfigError
    from datagen.dataset.generate import GenerateError, generate
    from datagen.dataset.layout import DatasetError
    from datagen.dataset.sampling import PlanError

    seq = {k: v for k, v in (("length", args.sequence_length), ("step", args.sequence_step)) if v is not None}
    try:
        summary = generate(args.config, args.out, args.num, args.seed, args.shard, args.backend, args.workers,
                           args.address, overrides={"sequence": seq} if seq else None)
    except (ConfigError, PlanError, DatasetError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except GenerateError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"{summary['samples']} samples in {summary['out']} ({summary['seconds']:.1f} s)")
    return 0

