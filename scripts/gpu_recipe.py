"""Estimator B's paper-sized recipe in a short GPU window: render on the GPU, train ResNet-50 at 256 px, evaluate.

    .venv/bin/python scripts/gpu_recipe.py --out out/gpu_recipe [--budget-s 780] [--workers 8]
    .venv/bin/python scripts/gpu_recipe.py --out /tmp/gpu_dry --dry-run     # tiny, on the CPU (the suite runs it)

Made for a borrowed machine with one GPU and ~15 minutes in all (start-up included), so every step
has a deadline inside ``--budget-s`` (default 780 s) and writes what it has when its time is up:

1. **Test renders**: the held-out test set (``pipeline/fisheye/datasets/test.toml``: MakeHuman bodies,
   the held-out takes) at 256 x 256 with ``render.device = "gpu"`` (``--test-num`` samples).
2. **Training renders**: ``pipeline/fisheye/datasets/train_randomised.toml`` at 256 x 256 on the GPU,
   ``--workers`` Blender processes (Ray) sharing it, until ``--render-share`` of the budget is spent
   (datagen is resumable and keeps every finished sample when stopped).
3. **Training and evaluation**: :mod:`pipeline.fisheye.experiment` with the paper's sizes (ResNet-50,
   256 px input, 256-channel deconvolutions, heatmap sigma 2 cells in a 13-cell window) on
   ``cuda``; the step counts come from a measured step time so that the stages end inside the
   budget. The experiment writes the checkpoint (weights only) and its report (MPJPE on the test
   renders, the L_ac ablation, calibration error).

``--dry-run``: the same steps at a tiny size on the CPU (64 px renders, 4 training and 2 test samples,
ResNet-18, a couple of steps), so that the suite checks the script without a GPU. Without
``--dry-run`` and without a CUDA device the script exits 2 before rendering. Prints one line per
step and a JSON summary (``OUT/summary.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable
TRAIN_CONFIG = ROOT / "pipeline/fisheye/datasets/train_randomised.toml"
TEST_CONFIG = ROOT / "pipeline/fisheye/datasets/test.toml"
PAPER = ["--image-size", "256", "--backbone", "50", "--deconv-channels", "256", "--sigma", "2", "--window", "13"]
TINY = ["--image-size", "64", "--backbone", "18", "--deconv-channels", "16", "--hidden", "64", "--pretrain-steps", "2",
        "--pretrain-batch", "4", "--pretrain-bodies", "2", "--image-steps", "2", "--image-batch", "2",
        "--head-steps", "2", "--head-batch", "2", "--pretrain-clips", "mocap/cmu_bvh_mb/01_01.bvh"]


def derived_config(source: Path, out: Path, size: int, samples: int, device: str) -> Path:
    """``source`` with its [render] table replaced: ``size`` x ``size``, ``samples`` spp, ``device``."""
    lines, skip = [], False
    for line in source.read_text(encoding="utf-8").splitlines():
        if line.startswith("["):
            skip = line.split("]")[0].strip("[ ") == "render"
        if not skip:
            lines.append(line)
    render = [f"[render]\nwidth = {size}\nheight = {size}\nsamples = {samples}\nsupersample = 1.25\n"
              f'device = "{device}"\n']
    out.write_text("\n".join(render + lines) + "\n", encoding="utf-8")
    return out


def run(cmd: list[str], deadline: float | None, log: Path) -> tuple[int, float]:
    """Run ``cmd`` (an argument list, no shell) with its output in ``log``; stop it at ``deadline``
    (``time.monotonic()``). Returns (exit code or -1 when stopped, seconds)."""
    t0 = time.monotonic()
    with open(log, "ab") as fh:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=fh, stderr=subprocess.STDOUT)
        try:
            timeout = None if deadline is None else max(1.0, deadline - time.monotonic())
            return proc.wait(timeout=timeout), time.monotonic() - t0
        except subprocess.TimeoutExpired:
            proc.terminate()
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            return -1, time.monotonic() - t0


def samples_in(root: Path) -> int:
    """Finished samples of a dataset folder (their labels)."""
    return len(list((root / "labels").glob("*.json"))) if (root / "labels").is_dir() else 0


def step_seconds(device: str, backbone: int, size: int, batch: int, steps: int = 6) -> float:
    """Measured seconds per optimisation step of the full model (heatmap loss) on ``device``."""
    import torch

    from pipeline.fisheye.model import FisheyeConfig, FisheyePoseNet

    cfg = FisheyeConfig(backbone=backbone, image_size=(size, size), deconv_channels=256 if backbone == 50 else 16)
    model = FisheyePoseNet(cfg).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    x = torch.rand(batch, 3, size, size, device=device)
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        loss = model(x)["heatmaps"].square().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        times.append(time.perf_counter() - t0)
    return float(sorted(times[1:])[len(times[1:]) // 2])


def main(argv: list[str] | None = None) -> int:  # long function: the recipe's steps in order, each with its deadline
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--budget-s", type=float, default=780.0, help="seconds for everything (default 780)")
    p.add_argument("--render-share", type=float, default=0.4, help="share of the budget for the training renders")
    p.add_argument("--workers", type=int, default=8, help="Blender processes rendering at once")
    p.add_argument("--test-num", type=int, default=80)
    p.add_argument("--train-num", type=int, default=20000, help="upper bound; the deadline usually ends it first")
    p.add_argument("--image-batch", type=int, default=32)
    p.add_argument("--dry-run", action="store_true", help="tiny, on the CPU")
    args = p.parse_args(argv)
    t_start = time.monotonic()
    deadline = t_start + args.budget_s
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    log = out / "gpu_recipe.log"
    import torch

    if args.dry_run:
        device, render_device, size, spp = "cpu", "auto", 64, 2
        test_num, train_num, workers = 2, 4, 1
    else:
        if not torch.cuda.is_available():
            print("gpu_recipe: no CUDA device (torch.cuda.is_available() is False); use --dry-run on a CPU",
                  file=sys.stderr)
            return 2
        device, render_device, size, spp = "cuda", "gpu", 256, 16
        test_num, train_num, workers = args.test_num, args.train_num, args.workers
    summary: dict[str, Any] = {"device": device, "dry_run": args.dry_run, "budget_s": args.budget_s,
                               "gpu": torch.cuda.get_device_name(0) if device == "cuda" else None}

    def say(msg: str) -> None:
        print(f"[{time.monotonic() - t_start:6.0f} s] {msg}", flush=True)

    test_cfg = derived_config(TEST_CONFIG, out / "test.toml", size, spp, render_device)
    train_cfg = derived_config(TRAIN_CONFIG, out / "train.toml", size, spp, render_device)
    backend = ["--backend", "ray", "--workers", str(workers)] if workers > 1 else []
    code, sec = run([PY, "-m", "datagen", "--config", str(test_cfg), "--out", str(out / "test"), "--num", str(test_num),
                     "--seed", "2", *backend], None, log)
    summary["test_samples"], summary["test_render_s"] = samples_in(out / "test"), round(sec, 1)
    say(f"test renders: {summary['test_samples']} in {sec:.0f} s (exit {code})")
    if code != 0:
        return 1
    render_end = t_start + args.budget_s * args.render_share
    code, sec = run([PY, "-m", "datagen", "--config", str(train_cfg), "--out", str(out / "train"), "--num",
                     str(train_num), "--seed", "11", *backend], None if args.dry_run else render_end, log)
    n_train = samples_in(out / "train")
    summary["train_samples"], summary["train_render_s"] = n_train, round(sec, 1)
    say(f"training renders: {n_train} in {sec:.0f} s ({'complete' if code == 0 else 'stopped at its deadline'})")
    if n_train < 2 or code not in (0, -1):
        return 1
    if args.dry_run:
        recipe = TINY
    else:
        left = deadline - time.monotonic() - 90.0  # loading, the heads, evaluation and export
        per_step = step_seconds(device, 50, 256, args.image_batch)
        image_steps = max(50, int(0.75 * left / per_step))
        summary.update(step_s=round(per_step, 3), image_steps=image_steps)
        say(f"ResNet-50 at 256 px: {per_step:.3f} s per step of {args.image_batch}: {image_steps} image steps")
        recipe = [*PAPER, "--image-steps", str(image_steps), "--image-batch", str(args.image_batch),
                  "--pretrain-steps", "4000", "--pretrain-batch", "256", "--pretrain-lr", "1e-3",
                  "--pretrain-lr-final", "5e-5", "--pretrain-bodies", "16", "--pretrain-frame-step", "4",
                  "--head-steps", "800", "--head-batch", "64"]
    code, sec = run([PY, "-m", "pipeline.fisheye.experiment", "--train", str(out / "train"), "--test",
                     str(out / "test"), "--work", str(out / "work"), "--checkpoint", str(out / "fisheye_r50.pt"),
                     "--report", str(out / "report"), "--device", device, "--no-progress", *recipe], None, log)
    summary["train_s"], summary["exit"] = round(sec, 1), code
    results = out / "report" / "results.json"
    if code == 0 and results.is_file():
        r = json.loads(results.read_text(encoding="utf-8"))
        summary["mpjpe_mm"] = {k: round(v["detected"]["mpjpe_mm"], 1) for k, v in r["settings"].items()}
        summary["checkpoint"] = str(out / "fisheye_r50.pt")
    summary["total_s"] = round(time.monotonic() - t_start, 1)
    (out / "summary.json").write_text(json.dumps(summary, indent=1), encoding="utf-8")
    say(f"training + evaluation {sec:.0f} s (exit {code}); summary {out / 'summary.json'}")
    print(json.dumps(summary))
    return 0 if code == 0 else 1


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
