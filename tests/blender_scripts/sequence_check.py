"""Blender-binary entry point: blender -b --python sequence_check.py -- --out FILE.json SEQUENCE.json ...

Imports each sequence file as an animated armature (low-confidence frames included) and writes, per
file, the largest distance (metres) between a keyed frame's bone tails, as this Blender evaluates them,
and the file's joints of that frame.
"""

import argparse
import json
import sys

import bpy
import numpy as np

from datagen.blender.sequence_import import import_sequence, sequence_joints_at
from datagen.dataset.sequence_file import read_sequence

argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
parser = argparse.ArgumentParser()
parser.add_argument("--out", required=True)
parser.add_argument("sequences", nargs="+")
args = parser.parse_args(argv)
bpy.ops.wm.read_factory_settings(use_empty=True)
results = []
for path in args.sequences:
    seq = read_sequence(path)
    arm = import_sequence(path, include_low_confidence=True)
    worst, checked = 0.0, 0
    for f in seq["frames"]:
        if f["status"] not in ("ok", "low_confidence"):
            continue
        smooth = f.get("joints_3d_cam_smoothed") if f["status"] == "ok" else None
        want = np.asarray(smooth if smooth is not None else f["joints_3d_cam"])
        _, got = sequence_joints_at(arm, f["frame"], world=False)
        worst, checked = max(worst, float(np.abs(got - want).max())), checked + 1
    results.append({"file": path, "max_error_m": worst, "frames_checked": checked,
                    "movie_loaded": bool(arm["posesynth_movie_loaded"])})
with open(args.out, "w", encoding="utf-8") as fh:
    json.dump({"version": list(bpy.app.version), "sequences": results}, fh)
