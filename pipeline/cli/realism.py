"""``python -m pipeline.selfocc.realism``: the sim-to-real measurement (docs/realism_report.md).

The measurement is :mod:`pipeline.selfocc.evaluation.realism`, the report
:mod:`pipeline.selfocc.evaluation.realism_report`.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from pipeline.selfocc.evaluation.realism import ARMS, Recipe, run
from pipeline.selfocc.evaluation.realism_report import goals, main_table, write_report

DEFAULT_COMMAND = "python -m pipeline.selfocc.realism --out out/realism --report docs/realism_report.md"


def main(argv: Sequence[str] | None = None) -> int:
    """Render, train and score every arm, then write the report."""
    d = Recipe()
    ap = argparse.ArgumentParser(prog="python -m pipeline.selfocc.realism", description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("out/realism"), help="working folder (renders, models, results)")
    ap.add_argument("--report", type=Path, default=Path("docs/realism_report.md"))
    ap.add_argument("--arms", nargs="+", default=list(ARMS), choices=list(ARMS))
    ap.add_argument("--renders", type=int, default=d.renders, help="training renders per arm")
    ap.add_argument("--steps", type=int, default=d.steps, help="training steps per arm")
    ap.add_argument("--batch-size", type=int, default=d.batch_size)
    ap.add_argument("--jobs", type=int, default=2, help="arms rendered / trained at once")
    ap.add_argument("--max-photos", type=int, default=None, help="score only the first N persons of each photo set")
    ap.add_argument("--no-mediapipe", action="store_true", help="leave out the MediaPipe reference row")
    args = ap.parse_args(argv)
    if args.renders < 1 or args.steps < 1 or args.batch_size < 1 or args.jobs < 1:
        ap.error("--renders, --steps, --batch-size and --jobs must be positive")
    recipe = Recipe(renders=args.renders, steps=args.steps, batch_size=args.batch_size)
    try:
        summary = run(args.out, recipe, args.arms, jobs=args.jobs, max_photos=args.max_photos,
                      mediapipe=not args.no_mediapipe)
    except (ValueError, OSError, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    command = " ".join(["python -m pipeline.selfocc.realism", *(argv if argv is not None else sys.argv[1:])])
    given = argv if argv is not None else sys.argv[1:]
    report = write_report(summary, args.out.resolve(), args.report, command if given else DEFAULT_COMMAND)
    print(main_table(summary))
    print("\n".join(goals(summary)))
    print(json.dumps({"report": str(report), "results": str(args.out / "realism.json")}))
    return 0
