#!/usr/bin/env python3
"""A filmstrip of a video with the animated armature Blender imported from its sequence file.

Usage::

    .venv/bin/python scripts/video_sheet.py --sequence out/clip.sequence.json [--labels out/seq]
        [--frames 6] [--out docs/video_import_strip.jpg]

The sequence file (``python -m pipeline estimate ... --image clip.mp4 --out clip.sequence.json``)
is imported with :func:`datagen.blender.sequence_import.import_sequence` (the animated armature under
its camera, as the add-on does); for ``--frames`` frames spread over the clip, the tile is the
video's frame (``cv2.VideoCapture`` of the file's source) with the armature's joints as Blender
evaluates them at that frame (:func:`~datagen.blender.sequence_import.sequence_joints_at`, OpenCV
camera frame) projected through the sequence's camera, thick and by side; with ``--labels`` (the
dataset the video was made from, frame k = the k-th label in id order) the label's own joints are
drawn thin and white underneath, so the strip shows how the armature lines up with the video.
Captions: frame, status, and with labels the frame's MPJPE (mm, camera frame, no alignment). Needs bpy.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))


def _video_frames(path: Path, wanted: set[int]) -> dict[int, np.ndarray]:
    import cv2

    cap, out, k = cv2.VideoCapture(str(path)), {}, 0
    while len(out) < len(wanted):
        ok, img = cap.read()
        if not ok:
            break
        if k in wanted:
            out[k] = img
        k += 1
    cap.release()
    return out


def render_strip(sequence: Path, labels: Path | None, n: int) -> np.ndarray:
    """The strip (BGR uint8): one tile per chosen frame, left to right."""
    import bpy
    import cv2

    from datagen.blender.sequence_import import import_sequence, sequence_joints_at
    from datagen.core.cameras import from_dict
    from datagen.dataset.sequence_file import read_sequence, source_path
    from datagen.mocap.skeleton import canonical_joints, canonical_parents
    from datagen.render.draw import draw_skeleton, parents_by_name

    seq = read_sequence(sequence)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm = import_sequence(sequence, background_movie=False, include_low_confidence=True)
    keyed = json.loads(arm["posesynth_sequence"])["keyed_frames"]
    chosen = [keyed[round(i)] for i in np.linspace(0, len(keyed) - 1, min(n, len(keyed)))]
    video = _video_frames(source_path(seq, sequence.parent), set(chosen))
    camera = from_dict(dict(seq["camera"]))
    label_files = sorted((labels / "labels").glob("*.json")) if labels is not None else []
    status = {int(f["frame"]): f["status"] for f in seq["frames"]}
    tiles = []
    for k in chosen:
        img = video[k].copy()
        names, P = sequence_joints_at(arm, k, world=False)
        caption = f"frame {k} {status[k]}"
        if k < len(label_files):
            lab = json.loads(label_files[k].read_text())
            lab_names = list(lab["joint_names"])
            ref = np.array(lab["joints_3d_cam"])
            lab_uv = np.array(lab["joints_2d"])
            parents = parents_by_name(lab_names, canonical_joints(), canonical_parents())
            draw_skeleton(img, lab_uv, np.ones(len(lab_names), bool), lab_names, parents,
                          colour=(255, 255, 255), thickness=1, radius=1.5)
            common = [n for n in names if n in lab_names]
            if common:
                err = np.linalg.norm(P[[names.index(c) for c in common]] - ref[[lab_names.index(c) for c in common]],
                                     axis=1)
                caption += f" {1000 * err.mean():.0f} mm"
        uv = np.asarray(camera.project(P), dtype=np.float64)
        draw_skeleton(img, uv, np.ones(len(names), bool), names, json.loads(arm["posesynth_parents"]), thickness=2,
                      radius=2.5)
        cv2.putText(img, caption, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 2, cv2.LINE_AA)
        cv2.putText(img, caption, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(img)
    return np.hstack(tiles)


def main(argv: list[str] | None = None) -> int:
    """Write the strip."""
    import cv2

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequence", type=Path, required=True, help="sequence file of python -m pipeline estimate")
    ap.add_argument("--labels", type=Path, help="the dataset the video was made from (its labels, in id order)")
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--out", type=Path, default=Path("docs/video_import_strip.jpg"))
    args = ap.parse_args(argv)
    strip = render_strip(args.sequence, args.labels, args.frames)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), strip)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
