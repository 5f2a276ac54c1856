"""End-to-end throughput of ``python -m pipeline estimate`` on a video (a benchmark, not a test).

    .venv/bin/python benchmarks/video_throughput.py [--frames 300] [--size 256] [--estimators fisheye selfocc]

Writes two videos (cv2.VideoWriter, mp4v) into a temporary folder, not timed:

* estimator B (fisheye): ``--frames`` consecutive CMU frames (02_01, a walk) seen by a head-mounted
  paper-B fisheye, rendered as capsules (tests/video_clips.py);
* estimator A (selfocc, MediaPipe front end): a slow pan over a real photo of a standing man
  (MPII 051423444.jpg), because MediaPipe does not see capsule people.

Then runs each estimator's command as a user would (a new process: start-up, model loading, decoding,
estimating, smoothing and writing the sequence file all included) and prints the wall time, the
frames per second end to end and the load average of the machine before and after (others' jobs
share its CPUs: the figures are only as steady as the machine is).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

#: Frames per second each estimator must reach end to end (the issue's targets).
TARGETS = {"fisheye": 30.0, "selfocc": 5.0}


def make_videos(folder: Path, frames: int, size: int) -> dict[str, Path]:
    """The input video of each estimator (module docstring)."""
    from tests.video_clips import make_clip, photo_clip

    ego = make_clip(folder / "ego.mp4", n=frames, size=size, rig="egocentric", step=1, start=0)
    photo = folder / "photo.mp4"
    photo_clip(photo, n=frames, size=size)
    return {"fisheye": ego.path, "selfocc": photo}


def run(estimator: str, video: Path, out: Path, extra: list[str]) -> dict[str, float | str]:
    """Run the estimate command once; its wall and CPU seconds (children included) and the frame counts."""
    cmd = [sys.executable, "-m", "pipeline", "estimate", "--estimator", estimator, "--image", str(video),
           "--out", str(out), "--no-progress", *extra]
    load0 = os.getloadavg()[0]
    c0 = os.times()
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=str(ROOT), capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    c1 = os.times()
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {proc.stderr[-2000:]}")
    seq = json.loads(out.read_text())
    return {"wall_s": wall, "cpu_s": (c1.children_user - c0.children_user) + (c1.children_system - c0.children_system),
            "frames": seq["frame_count"], "counts": json.dumps(seq["counts"]), "load_before": load0,
            "load_after": os.getloadavg()[0]}


def main(argv: list[str] | None = None) -> int:
    """Print the figures; exit status 0 (the targets are printed next to them, not enforced)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--size", type=int, default=256)
    p.add_argument("--estimators", nargs="+", default=list(TARGETS), choices=list(TARGETS))
    p.add_argument("--repeats", type=int, default=1, help="runs per estimator (the best is reported too)")
    args = p.parse_args(argv)
    print(f"{os.cpu_count()} CPUs; {args.frames} frames of {args.size}x{args.size}; python {sys.version.split()[0]}")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        t0 = time.perf_counter()
        videos = make_videos(folder, args.frames, args.size)
        print(f"videos written in {time.perf_counter() - t0:.1f} s (not timed below)")
        for est in args.estimators:
            rates = []
            for r in range(args.repeats):
                res = run(est, videos[est], folder / f"{est}_{r}.sequence.json", [])
                rate = float(res["frames"]) / float(res["wall_s"])
                rates.append(rate)
                print(f"{est:8s} run {r + 1}: {res['frames']} frames in {res['wall_s']:.1f} s wall = {rate:.1f} "
                      f"frames/s end to end (target {TARGETS[est]:g}); CPU {res['cpu_s']:.1f} s; frames "
                      f"{res['counts']}; load average {res['load_before']:.2f} -> {res['load_after']:.2f}")
            print(f"{est:8s} best {max(rates):.1f} frames/s, median {sorted(rates)[len(rates) // 2]:.1f} "
                  f"(target {TARGETS[est]:g}: {'met' if max(rates) >= TARGETS[est] else 'NOT met'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
