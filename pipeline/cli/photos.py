"""``python -m pipeline.selfocc.photos``: PCK of estimator A's 2D front ends on the COCO and MPII photos."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pipeline.selfocc.evaluation.pck_tables import pck_table_markdown, write_pck_csv
from pipeline.selfocc.evaluation.photos import _front_end, evaluate_photos, load_coco, load_mpii, pck_rows


def main(argv: Sequence[str] | None = None) -> int:
    """CLI: evaluate a 2D front end on the COCO and MPII photos and print the PCK table."""
    ap = argparse.ArgumentParser(prog="python -m pipeline.selfocc.photos", description=main.__doc__)
    ap.add_argument("--front-end", default="mediapipe", choices=("mediapipe", "parts", "parts+selfocc"),
                    help="2D front end")
    ap.add_argument("--model-dir", type=Path, default=Path("models/selfocc"),
                    help="trained part detector + pictorial model (parts front ends)")
    ap.add_argument("--coco", type=Path, default=None, help="COCO keypoints json (default: shared data)")
    ap.add_argument("--mpii", type=Path, default=None, help="MPII json (default: shared data)")
    ap.add_argument("--out-csv", type=Path, default=None, help="write the table as CSV")
    ap.add_argument("--out-md", type=Path, default=None, help="write the table as Markdown")
    ap.add_argument("--out-json", type=Path, default=None, help="write the per-person records as JSON")
    args = ap.parse_args(argv)

    skipped: list[dict[str, Any]] = []
    persons = load_coco(args.coco, skipped=skipped) + load_mpii(args.mpii, skipped=skipped)
    detector = _front_end(args.front_end, args.model_dir)
    result = evaluate_photos(detector, persons)
    rows = pck_rows(result, args.front_end)
    table = pck_table_markdown(rows)
    n_det = sum(r["detected"] for r in result["records"])
    n_low = sum(bool(r["low_confidence"]) for r in result["records"])
    skip_txt = ", ".join(f"{s['source']} {s['person_id']} ({s['reason']}: {s['labelled']})" for s in skipped) or "none"
    notes = (f"\n{len(persons)} persons scored, {len(skipped)} skipped ({skip_txt}); "
             f"{n_det} detected, {len(persons) - n_det} not detected (counted as misses), {n_low} low-confidence; "
             f"{1000.0 * result['seconds'] / max(len(persons), 1):.0f} ms per person.\n")
    print(table + notes, end="")
    if args.out_md:
        from datagen.core.files import atomic_write_text

        atomic_write_text(args.out_md, table + notes)
    if args.out_csv:
        write_pck_csv(args.out_csv, rows)
    if args.out_json:
        from datagen.core.files import atomic_write_json

        atomic_write_json(args.out_json, {"front_end": args.front_end, "skipped": skipped,
                                          "records": result["records"]})
    return 0
