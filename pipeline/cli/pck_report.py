"""PCK of estimator A's 2D front ends, paper A Table 1 style, on the synthetic test renders and the real photos.

``python -m pipeline.selfocc.pck_report``; the report itself is :mod:`pipeline.selfocc.evaluation.pck_report`.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from pipeline.selfocc.evaluation.pck_report import FRONT_ENDS, run


def main(argv: Sequence[str] | None = None) -> int:
    """CLI of :func:`run`."""
    from pipeline.common.models import default_checkpoint

    ap = argparse.ArgumentParser(prog="python -m pipeline.selfocc.pck_report", description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="rendered test set (pipeline/selfocc/datasets/test.toml)")
    ap.add_argument("--model-dir", type=Path, default=default_checkpoint("selfocc"))
    ap.add_argument("--report", type=Path, default=Path("docs/selfocc_report"))
    ap.add_argument("--front-ends", nargs="+", default=list(FRONT_ENDS), choices=FRONT_ENDS)
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    run(args.data, args.model_dir, args.report, args.front_ends, progress=not args.no_progress)
    print((args.report / "pck.md").read_text())
    return 0
