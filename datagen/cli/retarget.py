"""``python -m datagen.retarget``: retarget quality report and contact sheet (needs bpy).

    python -m datagen.retarget report MOCAP [BODY ...] [--json FILE]
    python -m datagen.retarget sheet MOCAP [BODY] --out FILE.png [--frames N]

BODY is ``mannequin`` (default), ``makehuman`` or ``quaternius``. The report bakes the
retarget into the body in Blender, reads the posed bones back from Blender (every
frame) and prints, per limb segment, the angle between the source and the
retargeted direction (mean, 99th percentile, max), the foot skating ratio and the
pelvis height error, with PASS/FAIL against the thresholds. Exit status 0 when
everything passes, 1 when a threshold fails, 2 on bad input.

The command line only: the baking is :mod:`datagen.blender.retarget_run` (Blender layer), the report
:func:`datagen.retarget.quality.format_report`, the sheet :mod:`datagen.retarget.sheet`;
``datagen/retarget/__main__.py`` hands ``python -m datagen.retarget`` over to :func:`main`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2

from datagen import mocap
from datagen.blender.retarget_run import BODIES, run_retarget
from datagen.bodies.bone_map import BoneMapError
from datagen.core.files import atomic_write, atomic_write_json
from datagen.core.paths import input_file
from datagen.retarget.quality import check_quality, format_report
from datagen.retarget.rig import RetargetError
from datagen.retarget.sheet import contact_sheet


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m datagen.retarget", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    rep = sub.add_parser("report", help="measured retarget quality per limb segment")
    rep.add_argument("mocap", type=input_file, help="mocap file (relative and not found here: in the data directory)")
    rep.add_argument("bodies", nargs="*", metavar="BODY",
                     help=f"one or more of {', '.join(BODIES)} (default: mannequin)")
    rep.add_argument("--json", type=Path, help="also write the reports as JSON")
    sh = sub.add_parser("sheet", help="contact sheet of source vs retargeted skeletons")
    sh.add_argument("mocap", type=input_file, help="mocap file (relative and not found here: in the data directory)")
    sh.add_argument("body", nargs="?", default="mannequin", choices=BODIES)
    sh.add_argument("--out", type=Path, required=True)
    sh.add_argument("--frames", type=int, default=6)
    args = parser.parse_args(argv)
    try:
        if args.command == "sheet":
            result, _ = run_retarget(args.mocap, args.body)
            sheet = contact_sheet(result, args.frames, title=args.mocap.name)
            atomic_write(args.out, lambda p: cv2.imwrite(str(p), sheet))
            print(f"wrote {args.out}")
            return 0
        unknown = [b for b in args.bodies if b not in BODIES]
        if unknown:
            parser.error(f"unknown body {unknown}; choose from {', '.join(BODIES)}")
        reports = []
        for body in args.bodies or ["mannequin"]:
            _, report = run_retarget(args.mocap, body)
            print(format_report(report))
            reports.append(report)
        if args.json:
            atomic_write_json(args.json, reports)
        return 0 if all(not check_quality(r) for r in reports) else 1
    except (mocap.MocapError, RetargetError, BoneMapError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
