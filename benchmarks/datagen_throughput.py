"""Dataset generation throughput: where a sample's time goes, next to a bare bpy loop (a benchmark, not a test).

    .venv/bin/python benchmarks/datagen_throughput.py [--num 8] [--presets external_pinhole egocentric_fisheye]
        [--quality 4] [--memory 0] [--sequence-length 0] [--warmup 0]

For each preset, in this process (the bpy wheel), after one warm-up sample:

* **datagen**: ``--num`` samples through :func:`datagen.blender.worker.run_indices` (what
  ``python -m datagen`` runs), each split into scene changes (the body, pose, dress, world,
  lights), Cycles' sync, path tracing + denoising, compositing (the pass files), reading
  the passes back + warping + labels, and writing the sample. Sync and path tracing come
  from Cycles' own status reports (``bpy.app.handlers.render_stats``).
* **bare**: the same scenes, camera and settings rendered by a plain
  ``bpy.ops.render.render`` + ``save_render`` loop (the engine's limit on this machine:
  no passes, no labels), with and without the denoiser (their difference is the denoise cost).
* **quality** (``--quality K``, first K samples): PSNR of the datagen image against a 64-spp
  render of the same scene with Blender's default quality settings (light tree, OIDN
  accurate prefilter, automatic world map), over the whole image and over the person's
  mask dilated by 3 px; the same for the previous release's settings at the config's spp.
* **sequences** (``--sequence-length L``): the same number of frames rendered as sequences of L
  frames (``sequence.step`` 2) through :func:`datagen.blender.sequence_render.run_sequences`: one scene
  build per sequence, the frames only posed; s/frame next to the s/sample above.
* peak resident memory. ``--memory N`` also renders N pinhole samples in one stage and
  prints the resident memory every 50.

Run it on an idle machine: every figure is wall time.
"""

from __future__ import annotations

import argparse
import functools
import os
import resource
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from datagen.dataset.config import CALIBRATION_SUPERSAMPLE, load_config


class CyclesPhases:
    """Sync and path-tracing time of each render call from Cycles' status reports."""

    def __init__(self) -> None:
        import bpy

        self.events: list[tuple[float, str]] = []
        self.calls: list[dict[str, float]] = []
        persistent = bpy.app.handlers.persistent  # kept when a stage resets Blender's settings
        bpy.app.handlers.render_stats.append(persistent(lambda *a: self._stats(*a)))
        bpy.app.handlers.render_pre.append(persistent(lambda *a: self._pre(*a)))
        bpy.app.handlers.render_post.append(persistent(lambda *a: self._post(*a)))

    def _pre(self, *args: Any) -> None:
        self.events = [(time.perf_counter(), "pre")]

    def _stats(self, *args: Any) -> None:
        self.events.append((time.perf_counter(), str(args[0]) if args else ""))

    def _post(self, *args: Any) -> None:
        t_end = time.perf_counter()
        t0 = self.events[0][0] if self.events else t_end
        first = next((t for t, s in self.events if "Sample 0/" in s or "Sample 1/" in s), t0)
        done = next((t for t, s in self.events if s.endswith("Finished")), t_end)
        self.calls.append({"sync_s": first - t0, "trace_s": done - first, "composite_s": t_end - done})

    def take(self) -> dict[str, float]:
        """Sum of the render calls since the last take."""
        out = {k: sum(c[k] for c in self.calls) for k in ("sync_s", "trace_s", "composite_s")}
        self.calls = []
        return out


def rss_mb() -> float:
    """Current resident set size (MB)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def psnr(a: np.ndarray, b: np.ndarray, mask: np.ndarray | None = None) -> float:
    d = (a.astype(np.float64) - b.astype(np.float64)) ** 2
    if mask is not None:
        d = d[mask]
    return float(10 * np.log10(255.0 ** 2 / max(float(d.mean()), 1e-12)))


def datagen_run(cfg: dict[str, Any], tmp: Path, num: int, phases: CyclesPhases,
                warmup: int = 0) -> tuple[list[dict[str, float]], float]:
    """``num`` samples through run_indices (planning, grouping, the writer thread: what ``python -m
    datagen`` does) after a warm-up sample; per-sample timings with their Cycles phases, and the wall time.

    ``warmup``: render that many more samples first in the same run (the same stage, so what a worker
    loads once — textures, shape targets, garment templates, motion files — is loaded) and time only
    the ``num`` after them: a long run's steady state."""
    from datagen.blender.render_setup import resolve_device
    from datagen.blender.worker import run_indices

    device = resolve_device(cfg["render"]["device"], cfg["render"]["gpu_backend"])
    run_indices(cfg, tmp / "warmup", 0, [0], device=device)
    phases.take()
    marks: list[float] = []
    t0 = time.perf_counter()
    rows = run_indices(cfg, tmp / "out", 1, range(warmup + num), device=device,
                       progress=lambda index, t: marks.append(time.perf_counter()))
    wall = time.perf_counter() - (marks[warmup - 1] if warmup else t0)
    if warmup:
        rows = rows[warmup:]
        if len(phases.calls) == len(rows) + warmup:
            phases.calls = phases.calls[warmup:]
    if len(phases.calls) == len(rows):  # one render call per sample, in order
        for row, call in zip(rows, phases.calls, strict=True):
            row.update(call)
    else:  # motion-blurred samples (the presets' [sensor]) make two render calls: share the sums
        sums = {k: v / len(rows) for k, v in phases.take().items()}
        for row in rows:
            row.update(sums)
    phases.take()
    return rows, wall


def sequence_run(cfg: dict[str, Any], tmp: Path, num: int, length: int,
                 phases: CyclesPhases) -> tuple[list[dict[str, float]], float]:
    """``num`` frames (rounded up to whole sequences of ``length``) through run_sequences after a warm-up
    sequence; per-frame timings and the wall time."""
    import copy

    from datagen.blender.render_setup import resolve_device
    from datagen.blender.sequence_render import run_sequences

    cfg = copy.deepcopy(cfg)
    cfg["sequence"].update(length=length, step=2)
    device = resolve_device(cfg["render"]["device"], cfg["render"]["gpu_backend"])
    run_sequences(cfg, tmp / "seq_warmup", 0, range(length), device=device)
    num = -(-num // length) * length
    t0 = time.perf_counter()
    rows = run_sequences(cfg, tmp / "seq_out", 1, range(num), device=device)
    wall = time.perf_counter() - t0
    phases.take()
    return rows, wall


def bare_run(cfg: dict[str, Any], tmp: Path, num: int, denoise: bool) -> list[float]:
    """Seconds per image of a plain render + save loop over the same scenes (build not timed)."""
    import bpy

    from datagen.blender.render_setup import configure_camera, resolve_device, setup_cycles
    from datagen.blender.scene import SampleStage, camera_pose
    from datagen.blender.worker import DATASET_RENDER_SETTINGS
    from datagen.core import cameras
    from datagen.dataset.sampling import plan_sample, resolve_clips
    from datagen.render.warp import plan_equidistant

    clips = resolve_clips(cfg)
    r = cfg["render"]
    device = resolve_device(r["device"], r["gpu_backend"])
    stage = SampleStage()
    times = []
    for i in [-1, *range(num)]:  # -1: warm-up
        plan = plan_sample(cfg, clips, 1, max(i, 0))
        sample = stage.build(plan)
        scene = sample.scene
        setup_cycles(scene, samples=int(r["samples"]), denoise=denoise and bool(r["denoise"]),
                     seed=int(plan["seed"] % (1 << 31)), device=device, **DATASET_RENDER_SETTINGS)
        model = cameras.from_dict(plan["camera"])
        pinhole = isinstance(model, cameras.Pinhole)
        native = model if pinhole else plan_equidistant(model, float(r["supersample"]))
        configure_camera(scene, stage.camera("pinhole" if pinhole else "fisheye"), native, camera_pose(plan, sample))
        scene.cycles.filter_width = 1.5 * (1.0 if pinhole else float(r["supersample"]))
        t0 = time.perf_counter()
        bpy.ops.render.render(write_still=False)
        bpy.data.images["Render Result"].save_render(str(tmp / f"bare_{i}.png"))
        if i >= 0:
            times.append(time.perf_counter() - t0)
    return times


def _shot(scene: Any, w2c: np.ndarray, model: Any, cam: Any, meshes: list[Any], seed: int, denoise: bool,
          samples: int, fast: bool, world_map: bool, supersample: float) -> dict[str, Any]:
    """One render of a built scene: the dataset settings (``fast``) or Blender's defaults."""
    from datagen.blender.render import render_camera
    from datagen.blender.render_setup import setup_cycles
    from datagen.blender.worker import DATASET_RENDER_SETTINGS

    extra = DATASET_RENDER_SETTINGS if fast else {"denoise_prefilter": "ACCURATE", "denoise_quality": "HIGH",
                                                     "light_tree": True}
    setup_cycles(scene, samples=samples, denoise=denoise, seed=seed, **extra)
    world = scene.world.cycles
    prev = world.sampling_method
    if world_map:
        world.sampling_method = "AUTOMATIC"
    try:
        return render_camera(scene, w2c, model, camera=cam, persons=meshes, passes=("rgb", "mask"),
                             supersample=supersample)
    finally:
        world.sampling_method = prev


def quality(cfg: dict[str, Any], k: int) -> dict[str, list[float]]:
    """PSNR (whole, mask) of the datagen settings and of the previous ones against a 64-spp reference."""
    import cv2

    from datagen.blender.scene import SampleStage, camera_pose
    from datagen.core import cameras
    from datagen.dataset.sampling import plan_sample, resolve_clips

    clips = resolve_clips(cfg)
    r = cfg["render"]
    stage = SampleStage()
    out: dict[str, list[float]] = {"now": [], "now_mask": [], "before": [], "before_mask": []}
    for i in range(k):
        plan = plan_sample(cfg, clips, 1, i)
        sample = stage.build(plan)
        scene = sample.scene
        model = cameras.from_dict(plan["camera"])
        cam = stage.camera("pinhole" if isinstance(model, cameras.Pinhole) else "fisheye")
        w2c = camera_pose(plan, sample)
        seed = int(plan["seed"] % (1 << 31))

        args = (scene, w2c, model, cam, sample.meshes, seed, bool(r["denoise"]))
        ref = _shot(*args, 64, False, True, max(1.5, float(r["supersample"])))
        mask = cv2.dilate(ref["mask"].astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
        now = _shot(*args, int(r["samples"]), True, False, float(r["supersample"]))
        before = _shot(*args, int(r["samples"]), False, True, 1.5)
        out["now"].append(psnr(now["rgb"], ref["rgb"]))
        out["now_mask"].append(psnr(now["rgb"], ref["rgb"], mask))
        out["before"].append(psnr(before["rgb"], ref["rgb"]))
        out["before_mask"].append(psnr(before["rgb"], ref["rgb"], mask))
    return out


def memory_run(num: int, size: int, samples: int, say: Any = print) -> None:
    """``num`` pinhole samples in one stage, resident memory every 50."""
    from datagen.blender.worker import run_indices

    cfg = load_config("external_pinhole")
    cfg["render"].update(width=size, height=size, samples=samples)
    say(f"memory: {num} external_pinhole samples in one worker")
    with tempfile.TemporaryDirectory() as tmp:
        marks: list[tuple[int, float, float]] = []
        t0 = time.perf_counter()

        done = [0]

        def tick(index: int, t: dict[str, float]) -> None:
            done[0] += 1
            n = done[0]
            if n % 50 == 0:
                marks.append((n, rss_mb(), time.perf_counter() - t0))
                say(f"  {n:5d} samples  RSS {marks[-1][1]:7.0f} MB  {marks[-1][2] / n:.2f} s/sample")

        run_indices(cfg, Path(tmp), 7, range(num), progress=tick)
    if len(marks) >= 2:
        growth = (marks[-1][1] - marks[0][1]) / marks[0][1] * 100
        say(f"  growth after the first 50: {growth:+.1f} % ({marks[0][1]:.0f} -> {marks[-1][1]:.0f} MB)")


#: Extra benchmark cases: a real calibration at its own size, and a pinhole of the same pixel count.
TUM_VI = "fisheye/opencv_equidistant/tum_vi_"
CALIBRATION_CASES = {
    "tumvi_calibration": ("external_fisheye", {"model": "calibration",
                                                  "calibration": TUM_VI + "kalibr_imucam_chain.yaml",
                                                  "calibration_mask": TUM_VI + "mask_tumvi0.png"}),
    "pinhole_512": ("external_pinhole", {}),
}


def bench_config(preset: str, args: argparse.Namespace) -> dict[str, Any]:
    """The preset (or a :data:`CALIBRATION_CASES` case) at the benchmark's size, spp and device."""
    base, camera = CALIBRATION_CASES.get(preset, (preset, {}))
    cfg = load_config(base)
    size = 512 if preset in CALIBRATION_CASES else args.size
    cfg["render"].update(width=size, height=size, samples=args.samples, device=args.device)
    cfg["camera"].update(camera)
    if camera.get("model") == "calibration":
        cfg["render"]["supersample"] = CALIBRATION_SUPERSAMPLE  # what a calibration config gets by default
    if args.supersample:
        cfg["render"]["supersample"] = args.supersample
    return cfg


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--num", type=int, default=8, help="samples per preset (after one warm-up)")
    parser.add_argument("--warmup", type=int, default=0,
                        help="samples rendered first and not timed (a long run's steady state: textures, shape "
                             "targets, garments and motions loaded)")
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--presets", nargs="*", default=["external_pinhole", "egocentric_fisheye"],
                        help=f"presets, or the cases {', '.join(CALIBRATION_CASES)} (512 x 512)")
    parser.add_argument("--quality", type=int, default=4, help="samples per preset in the PSNR check (0: none)")
    parser.add_argument("--memory", type=int, default=0, help="also a long run of this many samples (RSS)")
    parser.add_argument("--device", default="cpu", help="render.device (auto, cpu, gpu)")
    parser.add_argument("--supersample", type=float, default=0.0, help="render.supersample (0: the preset's)")
    parser.add_argument("--sequence-length", type=int, default=0,
                        help="also render --num frames as sequences of this many frames (0: not)")
    args = parser.parse_args()
    from datagen.core.blender_process import redirect_output

    report = os.fdopen(os.dup(1), "w", buffering=1)  # the figures; Blender's own output goes to the log
    log = Path(tempfile.gettempdir()) / "posesynth_datagen_throughput.log"
    print(f"Blender's output: {log}", file=report)
    with redirect_output(log):
        return run(args, report)


def run(args: argparse.Namespace, report: Any) -> int:
    """The benchmark proper; figures printed to ``report``."""
    import bpy

    say = functools.partial(print, file=report, flush=True)

    cores = os.cpu_count() or 1
    say(f"Blender {bpy.app.version_string}, {args.size}x{args.size}, {args.samples} spp + denoising, "
          f"{cores} cores, device {args.device}, {args.num} samples per preset after a warm-up"
          + (f" (datagen: after {args.warmup} more)" if args.warmup else ""))
    phases = CyclesPhases()
    for preset in args.presets:
        cfg = bench_config(preset, args)
        with tempfile.TemporaryDirectory() as tmp:
            rows, wall_total = datagen_run(cfg, Path(tmp), args.num, phases, args.warmup)
            seq_rows, seq_wall = (sequence_run(cfg, Path(tmp), args.num, args.sequence_length, phases)
                                  if args.sequence_length > 1 else ([], 0.0))
            bare = bare_run(cfg, Path(tmp), args.num, denoise=True)
            bare_raw = bare_run(cfg, Path(tmp), args.num, denoise=False)

        def mean(key: str, rows: list[dict[str, float]] = rows) -> float:
            return sum(t[key] for t in rows) / len(rows)

        wall = wall_total / len(rows)
        readback = mean("render_call_s") - mean("sync_s") - mean("trace_s") - mean("composite_s")
        bare_s, raw_s = float(np.mean(bare)), float(np.mean(bare_raw))
        say(f"\n{preset}  (supersample {cfg['render']['supersample']:g} for fisheye)")
        say(f"  datagen       {wall:6.3f} s/sample  ({1 / wall:.2f} img/s, {1 / wall / cores:.2f} img/s/core)")
        say(f"    scene changes  {mean('build_s'):6.3f} s   (body, pose, dress, world, lights)")
        say(f"    sync           {mean('sync_s'):6.3f} s")
        say(f"    path tracing   {mean('trace_s') - (bare_s - raw_s):6.3f} s")
        say(f"    denoise        {bare_s - raw_s:6.3f} s   (bare loop with - without the denoiser)")
        say(f"    pass files     {mean('composite_s'):6.3f} s   (compositor EXR output)")
        say(f"    passes+labels  {readback:6.3f} s   (read back, warp, parts, labels: none is a render)")
        say(f"    writing        {mean('write_s'):6.3f} s   (label + files, in a second thread while the next "
            "sample is built)")
        other = wall - mean("build_s") - mean("render_call_s")
        say(f"    the rest       {other:6.3f} s   (planning incl. motion files, waiting for the writer, "
            "Python between the steps)")
        if seq_rows:
            frame_s = seq_wall / len(seq_rows)
            say(f"  sequences     {frame_s:6.3f} s/frame   ({len(seq_rows)} frames in sequences of "
                f"{args.sequence_length}, step 2; {frame_s / wall:.2f} x the s/sample above)")
            say(f"    scene build    {mean('scene_build_s', seq_rows):6.3f} s/frame   (once per sequence)")
            say(f"    pose + camera  {mean('pose_s', seq_rows):6.3f} s/frame")
            say(f"    render call    {mean('render_call_s', seq_rows):6.3f} s/frame")
        say(f"  bare bpy loop {bare_s:6.3f} s/image   (render + save_render, same scenes and settings)")
        say(f"  datagen / bare {wall / bare_s:5.2f}")
        if args.quality:
            q = quality(cfg, args.quality)
            say(f"  PSNR vs 64 spp (mean of {args.quality}): whole {np.mean(q['now']):.1f} dB, person "
                  f"{np.mean(q['now_mask']):.1f} dB; previous settings {np.mean(q['before']):.1f} / "
                  f"{np.mean(q['before_mask']):.1f} dB; per sample {[round(v, 1) for v in q['now']]}")
    say(f"\npeak resident memory {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
    if args.memory:
        memory_run(args.memory, args.size, args.samples, say)
    return 0


if __name__ == "__main__":
    sys.exit(main())
