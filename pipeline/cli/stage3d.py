"""``python -m pipeline.selfocc.stage3d``: fit and evaluate the 3D stage of estimator A on mocap."""

from __future__ import annotations

import argparse
import time

from pipeline.selfocc.stage3d import data
from pipeline.selfocc.stage3d.estimator import SelfOcc3D, SelfOcc3DConfig, evaluate


def main(argv: list[str] | None = None) -> int:
    """Fit on the training clips, evaluate on the held-out clips, print errors and seconds per image."""
    ap = argparse.ArgumentParser(prog="python -m pipeline.selfocc.stage3d", description=main.__doc__)
    ap.add_argument("--frames-per-clip", type=int, default=100, help="training frames per clip")
    ap.add_argument("--test-frames-per-clip", type=int, default=5, help="held-out frames per clip")
    ap.add_argument("--components", type=int, default=50, help="GMM mixtures per view class")
    ap.add_argument("--jitter-deg", type=float, default=0.0, help="test azimuth jitter, degrees")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    train_clips, test_clips = data.split_clips(data.discover_clips())
    t = time.perf_counter()
    train = data.build_view_set(train_clips, args.frames_per_clip, seed=args.seed)
    test = data.build_view_set(test_clips, args.test_frames_per_clip, seed=args.seed + 1, base=train.base,
                            global_base=train.global_base, azimuth_jitter_deg=args.jitter_deg)
    t_data = time.perf_counter() - t
    t = time.perf_counter()
    model = SelfOcc3D(SelfOcc3DConfig(n_components=args.components, seed=args.seed)).fit(train)
    t_fit = time.perf_counter() - t
    res = evaluate(model, test)
    print(f"train: {train.n_poses} poses x {train.n_views} views from {len(train_clips)} clips "
          f"(data {t_data:.1f} s, fit {t_fit:.1f} s); test: {test.n_poses} poses x {test.n_views} views "
          f"from {[c.clip_id for c in test_clips]}")
    for k, v in res.items():
        print(f"{k}: {v}")
    return 0
