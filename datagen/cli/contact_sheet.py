"""Contact sheet of a dataset: images with their 2D joints, bones, mask outline and a caption.

    python -m datagen.contact_sheet OUT --out sheet.png [--n 16] [--cols 4] [--tile 256]

The command line only; the work is done by :mod:`datagen.dataset.contact_sheet`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from datagen.dataset.contact_sheet import contact_sheet
from datagen.dataset.layout import DatasetError


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m datagen.contact_sheet OUT --out sheet.png [--n 16] [--cols 4] [--tile W]``."""
    parser = argparse.ArgumentParser(prog="python -m datagen.contact_sheet", description=__doc__.split("\n")[0])
    parser.add_argument("dataset", type=Path, help="the dataset folder")
    parser.add_argument("--out", type=Path, required=True, help="PNG file to write")
    parser.add_argument("--n", type=int, default=16, help="number of samples (default 16)")
    parser.add_argument("--cols", type=int, default=4, help="tiles per row (default 4)")
    parser.add_argument("--tile", type=int, default=None, help="tile width in pixels (default: image width)")
    args = parser.parse_args(argv)
    try:
        path = contact_sheet(args.dataset, args.out, args.n, args.cols, args.tile)
    except (DatasetError, OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
