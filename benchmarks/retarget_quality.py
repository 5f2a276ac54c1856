"""Retarget quality of every shared CMU clip on every body (a report, not a test).

    .venv/bin/python benchmarks/retarget_quality.py [--json FILE]

Runs ``python -m datagen.retarget report`` logic (bake into Blender, read Blender's pose back,
all frames) for every BVH and AMC file in the data directory on the mannequin, the MakeHuman
and the Quaternius body, and prints one line per clip and body plus the worst value of each
measure per body, against the thresholds (mean < 3 deg, p99 < 10 deg, foot skating <= 1.2 x,
pelvis height within 2 %).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from datagen.blender.retarget_run import BODIES, run_retarget
from datagen.core.paths import data_dir
from datagen.retarget.quality import check_quality


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", type=Path)
    parser.add_argument("--bodies", nargs="*", default=list(BODIES))
    args = parser.parse_args()
    clips = sorted((data_dir() / "mocap").rglob("*.bvh")) + sorted((data_dir() / "mocap").rglob("*.amc"))
    reports = []
    print(f"{'clip':<26} {'body':<11} {'frames':>6} {'worst mean':>10} {'worst p99':>9} {'skating':>7} "
          f"{'pelvis %':>8}  result")
    for clip in clips:
        for body in args.bodies:
            _, r = run_retarget(clip, body)
            reports.append(r)
            mean = max(s["mean_deg"] for s in r["segments"].values())
            p99 = max(s["p99_deg"] for s in r["segments"].values())
            print(f"{clip.name:<26} {body:<11} {r['frames']:>6} {mean:10.3f} {p99:9.3f} "
                  f"{r['foot_skating_ratio']:7.3f} {100 * r['pelvis_height_rel_error_max']:8.4f}  "
                  f"{'PASS' if not check_quality(r) else 'FAIL'}", flush=True)
    print("worst per body:")
    for body in args.bodies:
        rs = [r for r in reports if r["body"] == body]
        print(f"  {body:<11} mean {max(max(s['mean_deg'] for s in r['segments'].values()) for r in rs):.3f} deg, "
              f"p99 {max(max(s['p99_deg'] for s in r['segments'].values()) for r in rs):.3f} deg, "
              f"skating {max(r['foot_skating_ratio'] for r in rs):.3f} x, "
              f"pelvis {100 * max(r['pelvis_height_rel_error_max'] for r in rs):.4f} %, "
              f"{sum(not check_quality(r) for r in rs)}/{len(rs)} pass")
    if args.json:
        args.json.write_text(json.dumps(reports, indent=1))
    return 0 if all(not check_quality(r) for r in reports) else 1


if __name__ == "__main__":
    sys.exit(main())
