"""``python -m datagen.retarget``: retarget quality report and contact sheet (needs bpy).

    python -m datagen.retarget report MOCAP [BODY ...] [--json FILE]
    python -m datagen.retarget sheet MOCAP [BODY] --out FILE.png [--frames N]

BODY is ``mannequin`` (default), ``makehuman`` or ``quaternius``. The report bakes the
retarget into the body in Blender, reads the posed bones back from Blender (every
frame) and prints, per limb segment, the angle between the source and the
retargeted direction (mean, 99th percentile, max), the foot skating ratio and the
pelvis height error, with PASS/FAIL against the thresholds. Exit status 0 when
everything passes, 1 when a threshold fails, 2 on bad input.

It lives in the Blender layer (it imports ``bpy``); ``datagen/retarget.py`` (bpy-free) only hands
``python -m datagen.retarget`` over to :func:`main` from its ``__main__`` block.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from datagen import mocap
from datagen.core.files import atomic_write, atomic_write_json
from datagen.core.paths import input_file
from datagen.retarget.quality import REPORT_SEGMENTS, THRESHOLDS, check_quality, quality
from datagen.retarget.rig import RetargetError
from datagen.retarget.transfer import Retargeted

BODIES = ("mannequin", "makehuman", "quaternius")


def build_body(kind: str) -> Any:
    """Build a body armature in the current Blender scene (mannequin, makehuman, quaternius)."""
    if kind == "mannequin":
        from datagen.blender.mannequin import build_mannequin

        arm = build_mannequin()
        arm["posesynth_bone_map"] = "mannequin"
        return arm
    from datagen.blender import bodies  # the asset-file bodies

    return bodies.build_body(kind)


def run_retarget(clip: Path, body: str) -> tuple[Retargeted, dict[str, Any]]:
    """Retarget ``clip`` onto a fresh ``body`` in Blender; return the result and its quality report."""
    import bpy

    from datagen.blender.retarget import posed_bone_ends, retarget_onto

    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm = build_body(body)
    motion = mocap.load(clip)
    motion = motion.slice(motion.leading_reference_frames())  # not motion: a T-pose frame and its blend
    result = retarget_onto(arm, motion, frame_start=1)
    frames = np.arange(1, result.num_frames + 1)
    heads, tails = posed_bone_ends(arm, frames, result.rig.bone_names)
    report = quality(result, heads, tails)
    report.update({"clip": str(clip), "body": body,
                   "blender_vs_ours_max_m": float(np.abs(heads - result.world_heads).max())})
    return result, report


def format_report(report: dict[str, Any]) -> str:
    """A plain-text table of a quality report."""
    lines = [f"{report['clip']} -> {report['body']}: {report['frames']} frames, leg-length ratio "
             f"{report['scale_ratio']:.3f}",
             f"  {'segment':<10} {'mean':>7} {'p99':>7} {'max':>7}   (degrees; thresholds mean < "
             f"{THRESHOLDS['mean_deg']:g}, p99 < {THRESHOLDS['p99_deg']:g})"]
    for seg in REPORT_SEGMENTS:
        s = report["segments"].get(seg)
        if s:
            lines.append(f"  {seg:<10} {s['mean_deg']:7.3f} {s['p99_deg']:7.3f} {s['max_deg']:7.3f}")
    lines.append(f"  foot skating {report['foot_skating_target_mps']:.3f} m/s (normalised) vs source "
                 f"{report['foot_skating_source_mps']:.3f} m/s: ratio {report['foot_skating_ratio']:.3f} "
                 f"(threshold {THRESHOLDS['foot_skating_ratio']:g})")
    lines.append(f"  pelvis height error max {100 * report['pelvis_height_rel_error_max']:.3f} % "
                 f"(threshold {100 * THRESHOLDS['pelvis_height_rel_error']:g} %)")
    lines.append(f"  Blender's evaluated pose vs our FK: {1e3 * report['blender_vs_ours_max_m']:.4f} mm max")
    problems = check_quality(report)
    lines.append("  PASS" if not problems else "  FAIL: " + "; ".join(problems))
    return "\n".join(lines)


def _draw(canvas: np.ndarray, P: np.ndarray, parents: list[int], colour: tuple[int, int, int],
          to_px: Any) -> None:
    uv = to_px(P)
    for j, p in enumerate(parents):
        if p >= 0:
            cv2.line(canvas, tuple(uv[p]), tuple(uv[j]), colour, 2, cv2.LINE_AA, 4)
    for j in range(len(P)):
        cv2.circle(canvas, tuple(uv[j]), 2 << 4, colour, -1, cv2.LINE_AA, 4)


def contact_sheet(result: Retargeted, frames: int = 6, tile: int = 220, title: str = "source") -> np.ndarray:
    """Front and side views of source (orange, scaled by the leg ratio) vs retargeted (blue) skeletons."""
    src_names, src = result.canonical_names, result.source_canonical * result.scale_ratio
    tgt_names, tgt = result.target_canonical()
    parents_all = mocap.canonical_parents()
    canon = mocap.canonical_joints()
    sp = [src_names.index(canon[p]) if p >= 0 and canon[p] in src_names else -1
          for p in (parents_all[canon.index(n)] for n in src_names)]
    tp = [tgt_names.index(canon[p]) if p >= 0 and canon[p] in tgt_names else -1
          for p in (parents_all[canon.index(n)] for n in tgt_names)]
    picks = np.linspace(0, result.num_frames - 1, frames).round().astype(int)
    rows = []
    for axis, label in ((0, "front (x-z)"), (1, "side (y-z)")):
        tiles = []
        for f in picks:
            canvas = np.full((tile, tile, 3), 250, np.uint8)
            both = np.concatenate([src[f], tgt[f]])
            centre = 0.5 * (both.min(0) + both.max(0))
            span = max(np.ptp(both[:, [axis, 2]], axis=0).max(), 0.5) * 1.15

            def to_px(P: np.ndarray, centre: np.ndarray = centre, span: float = span,
                      axis: int = axis) -> np.ndarray:
                x = (P[:, axis] - centre[axis]) / span * tile + tile / 2
                y = (centre[2] - P[:, 2]) / span * tile + tile / 2
                return np.round(np.stack([x, y], 1) * 16).astype(np.int64)

            _draw(canvas, src[f], sp, (40, 140, 255), to_px)
            _draw(canvas, tgt[f], tp, (200, 90, 20), to_px)
            cv2.putText(canvas, f"frame {f} {label}", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (30, 30, 30), 1,
                        cv2.LINE_AA)
            tiles.append(canvas)
        rows.append(np.hstack(tiles))
    sheet = np.vstack(rows)
    legend = np.full((22, sheet.shape[1], 3), 255, np.uint8)
    cv2.putText(legend, f"orange: {title} scaled x{result.scale_ratio:.3f}   "
                f"blue: retargeted onto {result.rig.name}", (4, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.42,
                (30, 30, 30), 1, cv2.LINE_AA)
    return np.vstack([legend, sheet])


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
    except (mocap.MocapError, RetargetError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
