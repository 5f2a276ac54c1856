"""Export a PoseSynth dataset as a COCO person-keypoints JSON (loadable by ``pycocotools.coco.COCO``).

    python -m datagen.coco OUT --out coco.json [--joints coco17|canonical]

The command line only; the work is done by :mod:`datagen.dataset.coco`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from datagen.dataset.coco import JOINT_SETS, export_coco
from datagen.dataset.layout import DatasetError


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m datagen.coco OUT --out coco.json [--joints coco17|canonical]``."""
    parser = argparse.ArgumentParser(prog="python -m datagen.coco", description=__doc__.split("\n")[0])
    parser.add_argument("dataset", type=Path, help="the dataset folder (holds manifest.json)")
    parser.add_argument("--out", type=Path, required=True, help="COCO JSON file to write")
    parser.add_argument("--joints", choices=JOINT_SETS, default="coco17", help="keypoint set (default coco17)")
    parser.add_argument("--no-segmentation", action="store_true", help="omit the RLE person masks")
    args = parser.parse_args(argv)
    try:
        path = export_coco(args.dataset, args.out, args.joints, segmentation=not args.no_segmentation)
    except (DatasetError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {path} (images relative to {args.dataset})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
