"""The PoseSynth demo (``bash scripts/demo.sh`` or ``python -m datagen.demo``): the whole path on real data.

1. Geometry: loads a CMU clip, prints what is in it, maps it to the canonical and xR-EgoPose 16-joint
   skeletons, projects the joints through an external pinhole camera and a head-mounted paper-B fisheye
   with random k1, k2, and writes ``contact_sheet.png`` and ``projections.json``.
2. Renders (unless ``--no-render``): two small datasets with Cycles, retargeted CMU motion on the bodies,
   through the ``external_pinhole`` and ``egocentric_fisheye`` presets; checks them against the dataset
   contract and draws their labels (``PRESET_sheet.png``); and a short video (``--video-frames``, 4): one
   sequence of the ``egocentric_fisheye_sequences`` preset, its mp4 preview
   (``egocentric_fisheye_sequences/sequences/seq000000.mp4``).
3. Estimates (unless ``--no-estimate``): estimator A (paper A, ``selfocc``) on the pinhole renders (with
   the label's camera) and on one real photo (no camera), estimator B (paper B, ``fisheye``) on the fisheye
   renders (no camera: it predicts the lens), each as ``python -m pipeline estimate`` in its own process
   (``estimates/*.json``); B also on the video (``estimates/clip.sequence.json``, a sequence file). A
   missing checkpoint or estimator is a loud warning that skips that step.
4. ``demo.blend``: the clip retargeted onto a body, every estimate imported as an armature under its camera
   (the render's own camera pose; the photo's at x = 4 m looking along +Y) with the image as background,
   each also retargeted onto a mannequin (:mod:`datagen.blender.estimate_retarget`); the video's sequence
   file as an animated armature with the video as background in the scene "PoseSynth video"
   (:mod:`datagen.blender.sequence_import`); saved atomically.
5. ``estimates_sheet.png``: a tile per (image, estimator): the image, the label's 2D skeleton (thin, light),
   the estimate's (thick, red), the MPJPE against the label (millimetres, camera frame, no alignment; and
   after centring both skeletons) and, for B, the predicted / true f, k1, k2.
6. A summary of every output path, the MPJPE per estimator and the time taken (``demo_summary.json``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from datagen import mocap
from datagen.core.files import atomic_write_json
from datagen.core.paths import data_dir
from demo.estimates import (
    DEFAULT_PHOTO,
    ESTIMATOR_NAMES,
    EstimateRecord,
    build_blend,
    run_estimates,
    run_video_estimate,
    warn,
)
from demo.geometry import DEFAULT_CLIP, run
from demo.renders import render_datasets, render_video
from demo.sheets import DOCS_SHEET_MAX_BYTES, estimates_sheet, sheet_rows, small_copy


def _default_photo() -> Path | None:
    path = data_dir() / DEFAULT_PHOTO
    if path.is_file():
        return path
    for folder in ("mpii", "coco"):
        found = sorted((data_dir() / "images" / folder).glob("*.jpg"))
        if found:
            return found[0]
    return None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m datagen.demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--clip", type=Path, default=None, help=f"motion file (default: DATA/{DEFAULT_CLIP})")
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)")
    parser.add_argument("--frames", type=int, default=4, help="frames on the contact sheet")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-render", action="store_true",
                        help="skip the rendered datasets and everything after them (no Cycles)")
    parser.add_argument("--num", type=int, default=4, help="rendered samples per preset (default 4)")
    parser.add_argument("--size", type=int, default=160, help="rendered image width = height in pixels (160)")
    parser.add_argument("--no-estimate", action="store_true", help="stop after the renders (no estimators, no .blend)")
    parser.add_argument("--video-frames", type=int, default=4,
                        help="frames of the rendered video that estimator B runs on (default 4; 0: no video)")
    parser.add_argument("--python", default=sys.executable,
                        help="the Python that runs the estimators (default: this one)")
    parser.add_argument("--fisheye-checkpoint", type=Path, default=None,
                        help="estimator B's checkpoint (default: models/fisheye/fisheye_r18.pt)")
    parser.add_argument("--selfocc-checkpoint", type=Path, default=None,
                        help="estimator A's checkpoint (default: models/selfocc/)")
    parser.add_argument("--photo", type=Path, default=None,
                        help=f"real photo for estimator A (default: DATA/{DEFAULT_PHOTO}); 'none' to skip")
    parser.add_argument("--body", default="mannequin", help="body the clip is retargeted onto in demo.blend")
    parser.add_argument("--onto-body", default="mannequin",
                        help="body template each estimate is retargeted onto in demo.blend ('none': skip)")
    parser.add_argument("--device", default="cpu", help="estimator device (cpu or cuda)")
    parser.add_argument("--docs-sheet", type=Path, default=None,
                        help=f"also write a small copy (< {DOCS_SHEET_MAX_BYTES // 1000} kB) of the estimates sheet "
                             "here (e.g. docs/demo_estimates_sheet.png)")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    clip = args.clip or data_dir() / DEFAULT_CLIP
    outputs: dict[str, Any] = {}
    warnings: list[str] = []
    records: list[EstimateRecord] = []
    try:
        outputs.update(run(clip, args.out, args.frames, args.seed))
        if not args.no_render:
            sheets = render_datasets(args.out, args.num, args.seed, args.size)
            outputs.update({f"{k}_sheet": v for k, v in sheets.items()})
            outputs.update({k: args.out / k for k in sheets})
            if args.video_frames > 0:
                outputs["video"] = render_video(args.out, args.video_frames, args.seed, args.size)
        if not args.no_render and not args.no_estimate:
            skip_photo = args.photo is not None and str(args.photo).lower() == "none"
            photo = None if skip_photo else (args.photo or _default_photo())
            if photo is None and not skip_photo:
                warn(warnings, "no real photo found in DATA/images/{mpii,coco}: estimator A runs on renders only")
            records = run_estimates(args.out, args.python, {"fisheye": args.fisheye_checkpoint,
                                                            "selfocc": args.selfocc_checkpoint},
                                    photo, warnings, args.device)
            sequence = (run_video_estimate(args.out, args.python, outputs["video"], args.fisheye_checkpoint,
                                           warnings, args.device) if "video" in outputs else None)
            if sequence is not None:
                outputs["video_sequence"] = sequence
            onto = None if args.onto_body.lower() == "none" else args.onto_body
            outputs["blend"] = build_blend(args.out, records, clip, warnings, args.body, onto,
                                           [sequence] if sequence is not None else [])
            sheet = estimates_sheet(records, args.out / "estimates_sheet.png")
            if sheet is not None:
                outputs["estimates_sheet"] = sheet
                if args.docs_sheet is not None:
                    outputs["docs_sheet"] = small_copy(sheet, args.docs_sheet)
            else:
                warn(warnings, "no estimates: no estimates sheet (see the warnings above)")
    except (mocap.MocapError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    summary = summarise(args.out, outputs, records, warnings, time.perf_counter() - t0)
    print_summary(summary)
    return 0


def summarise(out: Path, outputs: dict[str, Any], records: list[EstimateRecord], warnings: list[str],
              seconds: float) -> dict[str, Any]:
    """The demo's summary (also written to ``out/demo_summary.json``): outputs, estimates, MPJPE, warnings."""
    per: dict[str, list[float]] = {}
    for r in records:
        if r.mpjpe_mm is not None:
            per.setdefault(r.estimator, []).append(r.mpjpe_mm)
    summary = {
        "seconds": seconds,
        "outputs": {k: str(v) for k, v in outputs.items()},
        "estimates": [{"estimator": r.estimator, "image": str(r.image), "estimate": str(r.estimate_path),
                       "sample_id": r.sample_id, "preset": r.preset, "armature": r.armature, "body": r.body,
                       "world_to_camera": np.asarray(r.world_to_camera).tolist(), "mpjpe_mm": r.mpjpe_mm,
                       "centred_mpjpe_mm": r.centred_mpjpe_mm, "seconds": r.extra.get("seconds")}
                      for r in records],
        "mpjpe_mm": {k: float(np.mean(v)) for k, v in per.items()},
        "sheet_rows": [len(r) for r in sheet_rows(records)],
        "warnings": warnings,
    }
    if out.is_dir():
        summary["outputs"]["summary"] = str(out / "demo_summary.json")
        atomic_write_json(out / "demo_summary.json", summary)
    return summary


def print_summary(summary: dict[str, Any]) -> None:
    """Print where everything is, the MPJPE per estimator and the time taken."""
    print("\n== PoseSynth demo: summary ==")
    for key, path in summary["outputs"].items():
        print(f"  {key:28s} {path}")
    for est, mm in summary["mpjpe_mm"].items():
        n = sum(1 for e in summary["estimates"] if e["estimator"] == est and e["mpjpe_mm"] is not None)
        print(f"  MPJPE {ESTIMATOR_NAMES[est]:10s} {mm:7.1f} mm over {n} rendered samples (camera frame)")
    for w in summary["warnings"]:
        print(f"  WARNING: {w}")
    print(f"  took {summary['seconds']:.0f} s")


if __name__ == "__main__":
    sys.exit(main())
