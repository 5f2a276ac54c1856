"""Where estimator A's absolute error comes from: the person's distance (a benchmark, not a test).

    .venv/bin/python benchmarks/selfocc_depth.py [--frames-per-clip 5] [--view-step 2]

Runs the shipped 3D stage (``models/selfocc``) on the held-out CMU takes' ground-truth 2D in the
training views (level camera, 5 m, f = 1000 px; every ``--view-step``-th of the 16 views) and prints,
per held-out take: the subject's size (mean bone length over the model's, the true scale), the
estimated depth's error (true pelvis depth over the estimated one: mean and sd over the images),
the absolute MPJPE, the MPJPE with the pelvis at its true depth (the lift scaled along its rays, so the
2D projection is unchanged) and the same with the floor cue (the camera's height above the floor
known: the view's camera at the take's pelvis height, :mod:`pipeline.selfocc.stage3d.placement` with
CMU-sized priors). Millimetres, the camera frame.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.selfocc.stage3d import data
from pipeline.selfocc.stage3d.model_io import load_stage3d
from pipeline.selfocc.stage3d.placement import FloorPrior

#: CMU-sized floor priors: the lower ankle's height sd over the shared takes, the held-out subjects' size spread.
CMU_FLOOR = FloorPrior(ankle_height_sd_m=0.015, length_scale_sd=0.031, ankle_depth_sd_m=0.04)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", default="models/selfocc")
    parser.add_argument("--frames-per-clip", type=int, default=5)
    parser.add_argument("--view-step", type=int, default=2)
    args = parser.parse_args()
    model = load_stage3d(args.model)
    _, test = data.split_clips(data.discover_clips(), data.HELD_OUT_CLIPS)
    world, ids, _ = data.sample_poses(test, args.frames_per_clip, 1)
    views = data.build_view_set(test, args.frames_per_clip, seed=1, base=model.base_, global_base=model.global_base_)
    cam, root = views.camera.to_dict(), model.root_
    size = {c: data.mean_bone_lengths(views.poses_body[views.clip_ids == c], views.bones).sum()
            / model.model_lengths_.sum() for c in set(views.clip_ids.tolist())}
    rows: dict[str, list[tuple[float, ...]]] = {}
    for v in range(0, views.n_views, args.view_step):
        for i in range(views.n_poses):
            gt = views.joints_cam[v, i]
            est = model.estimate(views.pixels[v, i], cam).joints_3d_cam
            ratio = gt[root, 2] / est[root, 2]
            floor_frame = np.eye(4)
            floor_frame[2, 3] = -world[i, root, 2]  # body frame (pelvis at 0) from the floor frame (floor at Z = 0)
            T = views.world_to_camera[v, i] @ floor_frame
            est_floor = model.estimate(views.pixels[v, i], {**cam, "world_to_camera": T.tolist()},
                                       floor_prior=CMU_FLOOR).joints_3d_cam
            candidates = (est, est * ratio, est * size[str(ids[i])], est_floor)
            err = [float(np.linalg.norm(p - gt, axis=1).mean()) * 1000 for p in candidates]
            rows.setdefault(str(ids[i]), []).append((ratio, *err))
    print("| take | subject size / model | true / estimated depth (sd) | MPJPE abs. | at the true depth | "
          "with the subject's size | with the floor cue | n |\n|---|---:|---:|---:|---:|---:|---:|---:|")
    for take, r in [*sorted(rows.items()), ("all", [x for v in rows.values() for x in v])]:
        a = np.asarray(r)
        subject = f"{size[take]:.3f}" if take in size else ""
        print(f"| {take} | {subject} | {a[:, 0].mean():.3f} ({a[:, 0].std():.3f}) | "
              f"{a[:, 1].mean():.1f} | {a[:, 2].mean():.1f} | {a[:, 3].mean():.1f} | {a[:, 4].mean():.1f} | {len(a)} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
