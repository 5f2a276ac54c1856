"""Command-line pieces of estimator A (paper A), for ``python -m pipeline ... --estimator selfocc``.

    python -m pipeline train --estimator selfocc                      # 3D stage -> models/selfocc/stage3d.*
    python -m pipeline train --estimator selfocc --detector-data out/selfocc_train --detector-steps 1500
    python -m pipeline evaluate --estimator selfocc --data out/selfocc_test --report docs/selfocc_report
    python -m pipeline estimate --estimator selfocc --image photo.png --out photo.estimate.json

``pipeline/cli/main.py`` adds each ``add_*_arguments`` to its parser and calls ``run_*``; every
``run_*`` returns a process exit code: 0 success, 2 bad input (a missing or corrupt model file,
an unreadable image, 2D joints with missing values, ...), reported as one ``error: ...`` line on
stderr without a traceback.

``estimate`` writes an estimate file (``datagen.estimate_file``; DESIGN.md "Estimate file") with
the contract fields and these extra ones: ``view`` (``class`` index 0..15 and ``azimuth_deg``:
the camera's azimuth around the person, 0 = in front, 90 = at the person's left), ``occluded``
(per joint, the front end's self-occlusion flags), ``front_end``, ``low_confidence`` and
``reason``, ``camera_assumed`` (True when no ``--camera`` was given: then the camera is the
default pinhole of :func:`default_camera`, horizontal field of view :data:`DEFAULT_HFOV_DEG`
degrees, principal point at the image centre), ``box`` and ``seconds``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from datagen.core.paths import input_file
from pipeline.common.models import checkpoint_or_default, default_checkpoint
from pipeline.selfocc.estimate import (
    DEFAULT_HFOV_DEG,
    CliError,
    _read_camera,
    default_camera,
    estimate_dict,
    read_joints_2d,
)
from pipeline.selfocc.front_end.types import FRONT_ENDS, NUM_JOINTS
from pipeline.selfocc.stage3d import data
from pipeline.selfocc.stage3d.estimator import SelfOcc3D, SelfOcc3DConfig
from pipeline.selfocc.stage3d.model_io import ModelFileError, load_stage3d, model_files, save_stage3d, stage3d_matches

#: Front end of ``estimate`` when none is given: MediaPipe measured best on the synthetic test renders
#: and the real photos (docs/selfocc_report/pck.md); ``parts+selfocc`` is paper A's own.
DEFAULT_FRONT_END = "mediapipe"

#: Default training frames per clip (14 training clips -> 1374 poses x 16 views; a 7.7 MB npz).
DEFAULT_FRAMES_PER_CLIP = 100
#: Noise (pixels, training camera) of the view classifier's augmented copy of the training views: on the
#: held-out clips with 5 px input noise it raised exact view accuracy from 0.39 to 0.65 (within one class
#: 0.74 -> 0.98) and on noise-free input from 0.86 to 0.90 (100 frames per clip, 50 mixtures).
DEFAULT_CLASSIFIER_NOISE_PX = 5.0


def _progress(enabled: bool) -> Any:
    def say(msg: str) -> None:
        if enabled:
            print(msg, file=sys.stderr, flush=True)
    return say


# --------------------------------------------------------------------------- train


def add_train_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``train``."""
    p.add_argument("--out", type=Path, default=None,
                   help=f"model folder (default {default_checkpoint('selfocc')}); stage3d.npz/.json are written there")
    p.add_argument("--frames-per-clip", type=int, default=DEFAULT_FRAMES_PER_CLIP,
                   help="random CMU frames per training clip (paper: 5 per sequence over ~2800 sequences)")
    p.add_argument("--components", type=int, default=50, help="GMM mixtures per view class (paper: 50)")
    p.add_argument("--classifier-noise-px", type=float, default=DEFAULT_CLASSIFIER_NOISE_PX,
                   help="also fit the view classifier on a copy of the training views with this much Gaussian 2D "
                        "noise (pixels of the 1000 px training camera; 0 = the paper's noise-free fit)")
    p.add_argument("--clips", nargs="+", default=None, metavar="ID",
                   help="train only on these CMU clip ids (e.g. 01_01 49_18; default: every clip found in the data "
                        "directory except the held-out ones)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--force", action="store_true", help="refit the 3D stage even if a matching one exists")
    p.add_argument("--detector-data", nargs="+", type=Path, default=None,
                   help="also train the part detector on these PoseSynth datasets (e.g. out/selfocc_train)")
    p.add_argument("--detector-steps", type=int, default=1500, help="part-detector optimisation steps")
    p.add_argument("--detector-batch-size", type=int, default=None, help="part-detector batch size")
    p.add_argument("--detector-lr", type=float, default=None, help="part-detector learning rate")
    p.add_argument("--no-progress", action="store_true")


def _training_request(args: argparse.Namespace, clips: Sequence[data.ClipFile]) -> dict[str, Any]:
    return {"clips": [c.clip_id for c in clips], "frames_per_clip": int(args.frames_per_clip),
            "seed": int(args.seed), "held_out_clips": list(data.HELD_OUT_CLIPS)}


def run_train(args: argparse.Namespace) -> int:
    """``train``: fit the 3D stage on the CMU training clips (and optionally the part detector); save."""
    say = _progress(not args.no_progress)
    out = checkpoint_or_default("selfocc", args.out, must_exist=False)
    try:
        if args.frames_per_clip < 1 or args.components < 1:
            raise CliError("--frames-per-clip and --components must be >= 1")
        if args.classifier_noise_px < 0:
            raise CliError("--classifier-noise-px must be >= 0")
        train_clips, _ = data.split_clips(data.discover_clips())
        if args.clips:
            unknown = sorted(set(args.clips) - {c.clip_id for c in train_clips})
            if unknown:
                raise CliError(f"--clips: {', '.join(unknown)} not among the training clips (held out: "
                               f"{', '.join(data.HELD_OUT_CLIPS)}; known: {', '.join(c.clip_id for c in train_clips)})")
            train_clips = [c for c in train_clips if c.clip_id in set(args.clips)]
        config = SelfOcc3DConfig(n_components=int(args.components), seed=int(args.seed),
                                 classifier_noise_px=float(args.classifier_noise_px))
        request = _training_request(args, train_clips)
        npz, js = model_files(out)
        if not args.force and stage3d_matches(out, config, {"request": request}):
            say(f"3D stage: {js} matches the requested config and training data; skipped (--force refits)")
        else:
            t0 = time.perf_counter()
            say(f"3D stage: {len(train_clips)} training clips x {args.frames_per_clip} frames x {data.N_VIEWS} views "
                f"(held out: {', '.join(data.HELD_OUT_CLIPS)})")
            train = data.build_view_set(train_clips, args.frames_per_clip, seed=args.seed)
            t1 = time.perf_counter()
            say(f"3D stage: {train.n_poses} poses in {t1 - t0:.1f} s; fitting the view classifier "
                f"({config.n_components} mixtures x {train.n_views} classes) and {2 * train.n_views} twin GPs")
            model = SelfOcc3D(config).fit(train)
            t2 = time.perf_counter()
            save_stage3d(model, out, training={"request": request, "n_poses": int(train.n_poses),
                                               "n_views": int(train.n_views), "seconds_data": round(t1 - t0, 2),
                                               "seconds_fit": round(t2 - t1, 2)})
            say(f"3D stage: fitted in {t2 - t1:.1f} s; wrote {npz} ({npz.stat().st_size / 1e6:.1f} MB) and {js}")
        if args.detector_data:
            from pipeline.selfocc.front_end.part_detector_training import train_part_detector

            missing = [str(d) for d in args.detector_data if not Path(d).is_dir()]
            if missing:
                raise CliError(f"--detector-data: no dataset folder {', '.join(missing)}")
            kw: dict[str, Any] = {}
            if args.detector_batch_size is not None:
                kw["batch_size"] = int(args.detector_batch_size)
            if args.detector_lr is not None:
                kw["lr"] = float(args.detector_lr)
            say(f"part detector: {args.detector_steps} steps on {', '.join(map(str, args.detector_data))}")
            path = train_part_detector([Path(d) for d in args.detector_data], out / "part_detector.pt",
                                       steps=int(args.detector_steps), seed=int(args.seed),
                                       progress=not args.no_progress, **kw)
            say(f"part detector: wrote {path}")
    except (CliError, ModelFileError, FileNotFoundError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"trained estimator A into {out}")
    return 0


# --------------------------------------------------------------------------- evaluate


def add_evaluate_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``evaluate``."""
    p.add_argument("--checkpoint", type=Path, default=None,
                   help=f"model folder (default {default_checkpoint('selfocc')})")
    p.add_argument("--test-frames-per-clip", type=int, default=5, help="held-out CMU frames per clip")
    p.add_argument("--views", type=int, nargs="+", default=None, help="view classes to evaluate (default all 16)")
    p.add_argument("--noise-px", type=float, default=5.0,
                   help="std. dev. (pixels, per coordinate) of the Gaussian noise added to ground-truth 2D in the "
                        "noise setting: a stand-in for detector noise, on the 1000 px training camera")
    p.add_argument("--no-ablation", action="store_true", help="skip the settings without synthetic views")
    p.add_argument("--data", type=Path, default=None,
                   help="also evaluate on this rendered PoseSynth dataset (e.g. out/selfocc_test)")
    p.add_argument("--front-ends", nargs="*", default=list(FRONT_ENDS), choices=FRONT_ENDS,
                   help="2D front ends to run on --data images (default: all; mediapipe only if installed)")
    p.add_argument("--max-samples", type=int, default=None, help="--data: at most this many samples")
    p.add_argument("--report", type=Path, default=None,
                   help="write report.md, results.csv, per_view.csv and per_joint.png into this folder")
    p.add_argument("--seed", type=int, default=1, help="seed of the held-out frames and of the pixel noise")
    p.add_argument("--device", default="cpu", help="accepted for symmetry with other estimators; A runs on CPU")
    p.add_argument("--no-progress", action="store_true")


def run_evaluate(args: argparse.Namespace) -> int:
    """``evaluate``: MPJPE (mm) of the 3D stage on held-out CMU clips and, with ``--data``, on renders."""
    from pipeline.selfocc.evaluation.evaluate import evaluate_dataset, evaluate_mocap, heldout_view_set
    from pipeline.selfocc.evaluation.report import write_report

    say = _progress(not args.no_progress)
    ckpt = checkpoint_or_default("selfocc", args.checkpoint, must_exist=False)
    try:
        if args.data is not None and not (Path(args.data) / "manifest.json").is_file():
            raise CliError(f"--data {args.data}: not a PoseSynth dataset (no manifest.json)")
        if args.noise_px < 0:
            raise CliError("--noise-px must be >= 0")
        model = load_stage3d(ckpt)
        views = args.views
        if views is not None and any(not 0 <= v < model.n_views_ for v in views):
            raise CliError(f"--views must be in 0..{model.n_views_ - 1}")
        t0 = time.perf_counter()
        test = heldout_view_set(model, args.test_frames_per_clip, seed=args.seed)
        say(f"held-out: {test.n_poses} poses x {len(views or range(test.n_views))} views")
        kw = {"views": views, "seed": args.seed, "progress": say}
        results = [evaluate_mocap(model, test, "mocap_gt2d", "held-out CMU, exact ground-truth 2D",
                                  short="ground-truth 2D", **kw)]
        tall = float(np.ptp(test.pixels[..., 1], axis=-1).mean())
        noise = f"ground-truth 2D + Gaussian noise {args.noise_px:g} px per coordinate (a stand-in for detector " \
                f"noise, not a detector; the person is {tall:.0f} px tall on average in these views)"
        if args.noise_px > 0:
            results.append(evaluate_mocap(model, test, "mocap_gt2d_noise", f"held-out CMU, {noise}",
                                          noise_px=args.noise_px, short=f"ground truth + {args.noise_px:g} px noise",
                                          **kw))
        if not args.no_ablation:
            results.append(evaluate_mocap(model, test, "mocap_gt2d_noviews", "held-out CMU, exact ground-truth 2D, "
                                          "ablation: no synthetic views (input view only)", synthetic_views=False,
                                          short="ground-truth 2D, no synthetic views", **kw))
            if args.noise_px > 0:
                results.append(evaluate_mocap(model, test, "mocap_gt2d_noise_noviews",
                                              f"held-out CMU, {noise}, ablation: no synthetic views",
                                              noise_px=args.noise_px, synthetic_views=False,
                                              short=f"ground truth + {args.noise_px:g} px noise, no synthetic views",
                                              **kw))
        notes: list[str] = []
        if args.data is not None:
            fes = list(args.front_ends or [])
            res, notes = evaluate_dataset(model, args.data, fes, front_end_dir=ckpt, max_samples=args.max_samples,
                                          progress=say)
            results += res
        elapsed = time.perf_counter() - t0
    except (CliError, ModelFileError, FileNotFoundError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{'setting':28s} {'n':>5s} {'abs mm':>8s} {'aligned':>8s} {'view=':>6s} {'s/img 3D':>9s} {'s/img all':>9s}")
    for r in results:
        s = r.summary()
        print(f"{r.name:28s} {s['n']:5d} {s['mpjpe_mm']:8.1f} {s['aligned_mm']:8.1f} {s['view_exact']:6.2f} "
              f"{s['seconds_3d']:9.3f} {s['seconds_total']:9.3f}" + (f"  ({s['failures']} failed)" if s['failures']
                                                                     else ""))
    for n in notes:
        print(f"note: {n}")
    if args.report is not None:
        meta = {"checkpoint": str(ckpt), "command": _command_line(args),
                "model_summary": _model_summary(ckpt, args.noise_px), "seconds": round(elapsed, 1)}
        try:
            paths = write_report(results, args.report, meta, notes)
        except OSError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(f"wrote {', '.join(str(p) for p in paths)}")
    return 0


def _command_line(args: argparse.Namespace) -> str:
    parts = ["python -m pipeline evaluate --estimator selfocc"]
    for key in ("checkpoint", "test_frames_per_clip", "noise_px", "data", "max_samples", "report", "seed"):
        v = getattr(args, key, None)
        if v is not None:
            parts.append(f"--{key.replace('_', '-')} {shlex.quote(str(v))}")
    if args.views:
        parts.append("--views " + " ".join(map(str, args.views)))
    if args.no_ablation:
        parts.append("--no-ablation")
    return " ".join(parts)


def _model_summary(ckpt: Path, test_noise_px: float = 0.0) -> str:
    try:
        meta = json.loads(model_files(ckpt)[1].read_text())
        t = meta.get("training", {})
        req = t.get("request", {})
        noise = float(meta["config"].get("classifier_noise_px", 0.0))
        return (f"{t.get('n_poses', '?')} CMU poses from {len(req.get('clips', []))} clips x "
                f"{meta['sizes']['n_views']} views, {meta['config']['n_components']} mixtures per view class"
                + (f"; the view classifier is also fitted on a copy of the training views with {noise:g} px "
                   "Gaussian 2D noise (not in the paper)" if noise else "")
                + (" — the same sigma as the noise setting below, so that setting is not independent of it"
                   if noise and noise == test_noise_px else ""))
    except (OSError, ValueError, KeyError, TypeError):
        return ""


# --------------------------------------------------------------------------- estimate


def add_estimate_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``estimate``."""
    from pipeline.cli.video_args import IMAGE_HELP, add_video_arguments

    p.add_argument("--image", required=True, type=input_file, help=IMAGE_HELP)
    p.add_argument("--out", required=True, type=Path,
                   help="estimate JSON to write (a folder for a folder or glob; the sequence JSON for a video)")
    p.add_argument("--checkpoint", type=Path, default=None,
                   help=f"model folder (default {default_checkpoint('selfocc')})")
    p.add_argument("--camera", type=Path, default=None,
                   help="pinhole camera of the image (datagen.cameras spec JSON, pixels); default: a pinhole with "
                        f"{DEFAULT_HFOV_DEG:g} deg horizontal field of view centred on the image (camera_assumed)")
    p.add_argument("--front-end", choices=FRONT_ENDS, default=DEFAULT_FRONT_END,
                   help=f"2D front end (default {DEFAULT_FRONT_END}: measured best, docs/selfocc_report/pck.md)")
    p.add_argument("--box", type=float, nargs=4, metavar=("X0", "Y0", "X1", "Y1"), default=None,
                   help="person box in pixels (default: the whole image)")
    p.add_argument("--joints-2d", type=Path, default=None,
                   help="use these 2D joints instead of a front end: JSON with 'joints_2d' (15 x 2 pixels, "
                        "HumanEva-15 order or named by 'joint_names'; null = missing) and optional 'scores'")
    p.add_argument("--device", default="cpu", help="accepted for the add-on's command line; A runs on CPU")
    add_video_arguments(p, batch_size=16)
    p.add_argument("--workers", type=int, default=2,
                   help="folders and videos: processes that run the 3D stage while the front end detects the next "
                        "frames (default %(default)s; 1 = all in this process)")


class _Estimator:
    """Estimator A loaded once: the 3D stage and (for the part front ends) the detector; one image at a time."""

    def __init__(self, args: argparse.Namespace, ckpt: Path) -> None:
        self.args, self.ckpt = args, ckpt
        self.model = load_stage3d(ckpt)
        if self.model.n_joints_ != NUM_JOINTS:
            raise ModelFileError(f"has {self.model.n_joints_} joints, the front ends give {NUM_JOINTS}",
                                 model_files(ckpt)[1], "joint_names")
        box = tuple(args.box) if args.box is not None else None
        if box is not None and not (box[2] > box[0] and box[3] > box[1]):
            raise CliError(f"--box {' '.join(map(str, box))}: needs X1 > X0 and Y1 > Y0")
        self.box = box
        self.det_model = self.pic = None
        if args.joints_2d is None and args.front_end != "mediapipe":
            from pipeline.selfocc.front_end import detect as frontend

            self.det_model, self.pic = frontend.load_front_end(ckpt)
        self.cameras: dict[tuple[int, int], tuple[dict[str, Any], bool]] = {}
        self.lifter: Any = None

    def start_workers(self, workers: int) -> None:
        """Lift in ``workers`` processes (:class:`pipeline.selfocc.estimate.LiftPool`); call before detecting."""
        from pipeline.selfocc.estimate import LiftPool

        if workers > 1:
            self.lifter = LiftPool(self.model, workers)

    def close(self) -> None:
        """Stop the worker processes."""
        if self.lifter is not None:
            self.lifter.close()
            self.lifter = None

    def camera(self, W: int, H: int) -> tuple[dict[str, Any], bool]:
        """(camera, assumed) of a W x H image: ``--camera`` or the default pinhole."""
        if (W, H) not in self.cameras:
            cam = self.args.camera
            self.cameras[(W, H)] = (_read_camera(Path(cam), W, H), False) if cam is not None else (
                default_camera(W, H), True)
        return self.cameras[(W, H)]

    def detect(self, rgb: np.ndarray, image: str | None, name: str) -> tuple[Any, ...]:
        """2D joints of one (H, W, 3) RGB image: :func:`estimate_dict`'s arguments after the model;
        CliError when no person is found."""
        H, W = rgb.shape[:2]
        camera, assumed = self.camera(W, H)
        t0 = time.perf_counter()
        occluded, reasons, box = None, [], self.box
        if self.args.joints_2d is not None:
            pixels, scores = read_joints_2d(Path(self.args.joints_2d), self.model.joint_names_)
            front_end = "joints-2d-file"
        else:
            from pipeline.selfocc.front_end import detect as frontend

            front_end = self.args.front_end
            try:
                det = frontend.detect_2d(rgb, front_end, box=box, detector=self.det_model, pictorial=self.pic)
            except ImportError as exc:
                raise CliError(f"front end {front_end!r} is not available: {exc}") from None
            if det is None:
                raise CliError(f"no person found in {name} by front end {front_end!r}")
            pixels, scores, occluded, box = det.joints_2d, det.scores, det.occluded, det.box
            if det.low_confidence:
                reasons.append(det.reason or "the front end flagged the detection")
            if not np.all(np.isfinite(pixels)):
                found = int(np.isfinite(pixels).all(axis=1).sum())
                raise CliError(f"no person found in {name}: front end {front_end!r} placed {found} of "
                               f"{NUM_JOINTS} joints" + (f" ({det.reason})" if det.reason else ""))
        return ((H, W), pixels, scores, camera, assumed, front_end, image, occluded, reasons, box,
                time.perf_counter() - t0)

    def __call__(self, rgb: np.ndarray, image: str | None, name: str) -> dict[str, Any]:
        """The estimate dict of one (H, W, 3) RGB image; CliError when no person is found."""
        return estimate_dict(self.model, *self.detect(rgb, image, name))

    def batch(self, rgbs: list[np.ndarray], names: list[str | None]) -> list[Any]:
        """Per image an estimate dict, or the reason (str) why there is none (no person, a camera that does not
        fit); with a :attr:`lifter` pool, each frame's 3D lifting overlaps the next frame's detection."""
        out: list[Any] = []
        for rgb, image in zip(rgbs, names, strict=True):
            try:
                job = self.detect(rgb, image, image or "this frame")
            except CliError as exc:
                out.append(str(exc))
                continue
            out.append(self.lifter.submit(job) if self.lifter is not None else estimate_dict(self.model, *job))
        return [r.get() if hasattr(r, "get") and not isinstance(r, dict) else r for r in out]


def _run_many(args: argparse.Namespace, inputs: Any, ckpt: Path) -> int:
    """``estimate`` on a folder, glob or video: models loaded once, then frame by frame (3D in worker processes)."""
    from pipeline.cli.video_args import sequence_options

    opts = sequence_options(args)
    est = _Estimator(args, ckpt)
    est.start_workers(int(args.workers))
    try:
        return _run_many_with(args, inputs, ckpt, est, opts)
    finally:
        est.close()


def _run_many_with(args: argparse.Namespace, inputs: Any, ckpt: Path, est: _Estimator, opts: Any) -> int:
    from pipeline.cli.video_args import report_images, report_sequence
    from pipeline.common.video import run_images, run_sequence

    if inputs.kind == "images":
        written, skipped, errors = run_images(inputs, args.out, est.batch, batch_size=opts.batch_size,
                                              progress=opts.progress, desc="selfocc")
        return report_images(written, skipped, errors, args.out)

    def clip_camera(records: list[dict[str, Any]]) -> tuple[dict[str, Any], str]:
        cam = records[0]["camera"]
        return cam, "given (--camera)" if args.camera is not None else "assumed pinhole (camera_assumed)"

    key = {"checkpoint": str(Path(ckpt).resolve()), "front_end": args.front_end, "box": args.box,
           "camera": str(args.camera) if args.camera else None, "fps": args.fps,
           "joints_2d": str(args.joints_2d) if args.joints_2d else None}
    seq = run_sequence(inputs, args.out, est.batch, estimator="selfocc", clip_camera=clip_camera, run_key=key,
                       options=opts, extra={"front_end": args.front_end if args.joints_2d is None else
                                            "joints-2d-file"})
    return report_sequence(seq, args.out)


def run_estimate(args: argparse.Namespace) -> int:
    """``estimate``: one image -> 2D joints (front end or ``--joints-2d``) -> 3D stage -> estimate file;
    a folder / glob -> one estimate file each; a video -> a sequence file."""
    from datagen.dataset.estimate_file import EstimateFileError, write_estimate
    from datagen.dataset.layout import DatasetError
    from datagen.dataset.reader import read_image
    from pipeline.common.video import resolve_inputs

    ckpt = checkpoint_or_default("selfocc", args.checkpoint, must_exist=False)
    try:
        inputs = resolve_inputs(args.image)
        if inputs.kind != "image":
            return _run_many(args, inputs, ckpt)
        rgb = read_image(args.image)
        est = _Estimator(args, ckpt)(rgb, str(Path(args.image).resolve()), str(args.image))
        write_estimate(args.out, est)
    except (CliError, ModelFileError, DatasetError, EstimateFileError, FileNotFoundError, ValueError,
            OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    flag = f" (low confidence: {est['reason']})" if est["low_confidence"] else ""
    print(f"wrote {args.out}: view class {est['view']['class']} ({est['view']['azimuth_deg']:.1f} deg){flag}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m pipeline.cli.selfocc {train,evaluate,estimate} ...`` (same as ``python -m pipeline``)."""
    parser = argparse.ArgumentParser(prog="python -m pipeline.cli.selfocc", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, add in (("train", add_train_arguments), ("evaluate", add_evaluate_arguments),
                      ("estimate", add_estimate_arguments)):
        add(sub.add_parser(name))
    args = parser.parse_args(argv)
    return {"train": run_train, "evaluate": run_evaluate, "estimate": run_estimate}[args.command](args)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())


__all__ = [
    "DEFAULT_FRAMES_PER_CLIP", "add_estimate_arguments", "add_evaluate_arguments", "add_train_arguments", "main",
    "run_estimate", "run_evaluate", "run_train"
]
