"""``python -m datagen.mocap info FILE [--mapping NAME]``: describe a motion file.

Prints joints (with parents), end sites, frames, fps, duration and the
standing height in metres. Exit status 0 on success, 2 on a bad file or
mapping (message on stderr, no traceback) or bad arguments.

Standing height: with a skeleton mapping (``--mapping`` or auto-detected),
the 95th percentile over all frames of ``z(head_top) - min z(l/r toe_tip,
toe, ankle)``, i.e. the clip's most upright poses (a median is too low for
walks, where the head leans forward, and for cartwheels); without a mapping,
the 95th percentile over frames of the vertical extent (max z minus min z) of
all joints and end sites. The rest-pose height (vertical extent of the rest
skeleton incl. end sites; CMU rest poses have the legs 20 degrees apart) is
printed as well.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

import numpy as np

from datagen.core.paths import input_file
from datagen.mocap import load
from datagen.mocap.errors import MocapError
from datagen.mocap.skeleton import SourceMapping, detect_mapping, load_mapping, standing_height


def _parse_scale(text: str | None) -> float | str | None:
    if text is None:
        return None
    try:
        return float(text)
    except ValueError:
        return text


def _info(args: argparse.Namespace) -> int:
    motion = load(args.file, asf=args.asf, scale=_parse_scale(args.scale))
    mapping: SourceMapping | None = None
    mapping_note = ""
    if args.mapping:
        m = load_mapping(args.mapping, dirs=args.skeleton_dir)
        if not isinstance(m, SourceMapping):
            raise MocapError(f"{m.name!r} is a target set; --mapping needs a source mapping", m.path)
        mapping = m
        mapping.apply(motion.slice(0, 1))  # raises listing missing joints
        mapping_note = "given"
    else:
        try:
            mapping = detect_mapping(motion, dirs=args.skeleton_dir)
            mapping_note = "auto-detected"
        except MocapError as exc:
            mapping_note = f"none ({exc.reason.split(';')[0]})"
    height, how = standing_height(motion, mapping)
    rest_h = float(np.ptp(motion.rest_positions(end_sites=True)[:, 2]))
    names = motion.joint_names
    info = {
        "file": motion.source,
        "format": motion.format,
        "joints": [
            {"index": i, "name": n, "parent": None if p < 0 else names[p]}
            for i, (n, p) in enumerate(zip(names, motion.parents, strict=True))
        ],
        "end_sites": motion.end_site_names,
        "frames": motion.num_frames,
        "fps": motion.fps,
        "duration_s": motion.duration,
        "scale_m_per_unit": motion.scale,
        "unit": motion.meta.get("unit"),
        "mapping": mapping.name if mapping else None,
        "standing_height_m": height,
        "standing_height_method": how,
        "rest_height_m": rest_h,
    }
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    out = [f"file: {motion.source}", f"format: {motion.format}", f"joints: {motion.num_joints}"]
    for j in info["joints"]:
        par = "(root)" if j["parent"] is None else f"parent {j['parent']}"
        out.append(f"  {j['index']:3d} {j['name']}  {par}")
    out.append(f"end sites: {len(motion.end_site_names)} ({', '.join(motion.end_site_names)})")
    out.append(f"frames: {motion.num_frames}")
    out.append(f"fps: {motion.fps:g}")
    out.append(f"duration: {motion.duration:.3f} s")
    out.append(f"scale: {motion.scale:.6g} m per file unit ({info['unit']})")
    out.append(f"mapping: {mapping.name + ' (' + mapping_note + ')' if mapping else mapping_note}")
    out.append(f"standing height: {height:.3f} m ({how})")
    out.append(f"rest-pose height: {rest_h:.3f} m (vertical extent of the rest skeleton)")
    if not 0.5 <= height <= 2.5:
        out.append(
            "warning: that height is implausible for a person; the file may use other units "
            "(try --scale auto or --scale cm)"
        )
    print("\n".join(out))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser of ``python -m datagen.mocap``."""
    ap = argparse.ArgumentParser(
        prog="python -m datagen.mocap", description="PoseSynth mocap tools (BVH, ASF/AMC)."
    )
    sub = ap.add_subparsers(dest="command", required=True)
    info = sub.add_parser("info", help="joints, frames, fps, duration and standing height of a motion file")
    info.add_argument("file", type=input_file,
                      help=".bvh, .amc (ASF found next to it) or .asf file; a relative path not found here is looked "
                           "up in the data directory (e.g. mocap/cmu_bvh_mb/02_01.bvh)")
    info.add_argument("--mapping", help="source skeleton mapping name or JSON path (default: auto-detect)")
    info.add_argument("--asf", help="ASF skeleton for an .amc file (default: found by subject number)")
    info.add_argument(
        "--scale",
        help="metres per file unit: a number, 'auto', or a unit (cmu, m, cm, mm, inch); default CMU units",
    )
    info.add_argument("--skeleton-dir", action="append", help="extra directory with mapping JSON files")
    info.add_argument("--json", action="store_true", help="print JSON instead of text")
    info.set_defaults(func=_info)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except MocapError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
