"""Many inputs per ``estimate`` run (both estimators): folders, globs, videos and image-sequence patterns.

``python -m pipeline estimate --image SPEC`` takes (:func:`resolve_inputs`):

* an image file: one estimate file, as before (the estimator CLIs keep that path);
* a folder (its images, sorted by name) or a glob (``frames/*.png``): one estimate file per image,
  ``OUT/<image stem>.estimate.json`` (``--out`` is a folder);
* a video (whatever ``cv2.VideoCapture`` reads: ``.mp4``, ``.avi``, ``.mov``, ...) or an image
  sequence pattern (``frames/%04d.png``, printf style; frame k is the k-th number from the first):
  one **sequence file** (:mod:`datagen.dataset.sequence_file`), ``--out clip.sequence.json``.

The model is loaded once; frames go to the estimator in batches (``estimate_batch``); a tqdm
progress bar on stderr shows frames per second.

Nothing already done is lost (:func:`run_sequence`): every finished batch of frames is appended
to ``OUT.partial.jsonl`` (one JSON line per frame, flushed and fsynced), a killed run started
again with the same command skips the frames that are there (a torn last line is dropped and
redone), and the sequence file is written atomically at the end, after which the partial file
is removed. For folders each estimate file is written atomically and existing ones are skipped.

Bad input: a missing path, a folder or glob with no images, a video cv2 cannot open or that has no
frame raise :class:`InputError` naming the file. Per frame: a frame the decoder cannot give
(corrupt data mid-video) is ``unreadable``, one of another size than the clip ``bad_size``, one
where the estimator finds nobody ``no_person``; each with a ``reason`` naming the frame (and
file). Those frames are gaps in the sequence.
"""

from __future__ import annotations

import glob
import json
import os
import re
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from datagen.dataset.estimators import VIDEO_SUFFIXES  # file suffixes read as videos (cv2.VideoCapture)
from pipeline.common.temporal import DEFAULT_POLYORDER, DEFAULT_WINDOW, savgol_runs

#: File suffixes read as single images (folders and globs keep only these).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
#: Frames per second of an image-sequence pattern when ``--fps`` is not given.
DEFAULT_PATTERN_FPS = 30.0
#: Consecutive failed decodes after which a video is taken to end there (the rest: unreadable).
MAX_FAILED_READS = 16
_PATTERN = re.compile(r"%(0?)(\d*)d")

#: ``estimate_batch(rgbs, image_names) -> per frame an estimate dict, or a str saying why there is none``.
BatchFn = Callable[[list[np.ndarray], list[str | None]], list[Any]]


class InputError(ValueError):
    """An ``--image`` input cannot be used; the message names the file (and frame)."""


@dataclass(frozen=True)
class Inputs:
    """What ``--image`` names: ``kind`` is ``image``, ``images`` (folder / glob) or ``video`` (container or
    pattern); ``paths``: the image files (images), the one file (image, video container) or the
    pattern's files by frame index (None where a number is missing)."""

    kind: str
    source: str
    paths: tuple[Path | None, ...]
    pattern: bool = False


def _pattern_files(spec: str) -> list[Path | None]:
    """The files of a printf pattern (``frames/%04d.png``) by frame index from the first number found."""
    m = _PATTERN.search(spec)
    assert m is not None
    head, tail = spec[:m.start()], spec[m.end():]
    found: dict[int, Path] = {}
    width = int(m.group(2)) if m.group(2) else 0
    folder_text, prefix = os.path.split(head)
    rx = re.compile(re.escape(prefix) + r"(\d+)" + re.escape(tail) + "$")
    folder = Path(folder_text or ".")
    if folder.is_dir():
        for p in folder.iterdir():
            r = rx.match(p.name)
            if r and (not width or not m.group(1) or len(r.group(1)) == width):
                found[int(r.group(1))] = p
    if not found:
        return []
    first, last = min(found), max(found)
    return [found.get(n) for n in range(first, last + 1)]


def resolve_inputs(spec: str | Path) -> Inputs:
    """Classify ``--image`` (module docstring); raises :class:`InputError` naming it when there is nothing to read."""
    text = str(spec)
    path = Path(text).expanduser()
    if _PATTERN.search(text):
        files = _pattern_files(text)
        if not files:
            raise InputError(f"--image {text}: no file matches the image-sequence pattern")
        return Inputs("video", str(Path(text).resolve()), tuple(files), pattern=True)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise InputError(f"--image {text}: the folder holds no images ({', '.join(IMAGE_SUFFIXES)})")
        return Inputs("images", str(path.resolve()), tuple(files))
    if any(c in text for c in "*?["):
        files = sorted(Path(p) for p in glob.glob(text) if Path(p).suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise InputError(f"--image {text}: no image matches the glob")
        return Inputs("images", text, tuple(files))
    if not path.is_file():
        raise InputError(f"--image {text}: file not found")
    kind = "video" if path.suffix.lower() in VIDEO_SUFFIXES else "image"
    return Inputs(kind, str(path.resolve()), (path,))


# --------------------------------------------------------------------------- frames of a video


@dataclass
class Frame:
    """One source frame: 0-based ``index``, ``rgb`` (H, W, 3 uint8) or None with ``status``/``reason``."""

    index: int
    rgb: np.ndarray | None
    status: str = "ok"
    reason: str = ""
    image: str | None = None


@dataclass
class VideoSource:
    """A video container or image-sequence pattern: its fps, frame count and frame size (pixels)."""

    inputs: Inputs
    fps: float
    frame_count: int
    width: int
    height: int
    extra: dict[str, Any] = field(default_factory=dict)

    def frames(self, skip: set[int] = frozenset()) -> Iterator[Frame]:  # type: ignore[assignment]
        """Every frame in order (those in ``skip`` are decoded past but not returned)."""
        if self.inputs.pattern:
            yield from self._pattern_frames(skip)
        else:
            yield from self._container_frames(skip)

    def _checked(self, k: int, rgb: np.ndarray | None, what: str, image: str | None = None) -> Frame:
        if rgb is None:
            return Frame(k, None, "unreadable", f"frame {k} of {what}: cannot be decoded (corrupt or missing)",
                         image)
        if rgb.shape[:2] != (self.height, self.width):
            return Frame(k, None, "bad_size", f"frame {k} of {what}: is {rgb.shape[1]}x{rgb.shape[0]}, the clip "
                                              f"{self.width}x{self.height}", image)
        return Frame(k, rgb, image=image)

    def _pattern_frames(self, skip: set[int]) -> Iterator[Frame]:
        for k, p in enumerate(self.inputs.paths):
            if k in skip:
                continue
            rgb = _imread_rgb(p) if p is not None else None
            what = str(p) if p is not None else f"{self.inputs.source} (file missing)"
            yield self._checked(k, rgb, what, str(p) if p is not None else None)

    def _container_frames(self, skip: set[int]) -> Iterator[Frame]:
        cap = cv2.VideoCapture(self.inputs.source)
        try:
            failed, k = 0, 0
            while k < self.frame_count:
                if k in skip:
                    ok, bgr = cap.grab(), None
                else:
                    ok, bgr = cap.read()
                if ok:
                    failed = 0
                    if k not in skip:
                        yield self._checked(k, bgr[..., ::-1].copy(), self.inputs.source)
                else:
                    failed += 1
                    if k not in skip:
                        yield self._checked(k, None, self.inputs.source)
                    if failed >= MAX_FAILED_READS:  # the decoder has stopped: the rest cannot be read either
                        for j in range(k + 1, self.frame_count):
                            if j not in skip:
                                yield self._checked(j, None, self.inputs.source)
                        return
                k += 1
        finally:
            cap.release()


def _imread_rgb(path: Path) -> np.ndarray | None:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    return None if bgr is None else bgr[..., ::-1].copy()


def open_video(inputs: Inputs, fps: float | None = None) -> VideoSource:
    """Open a video container or pattern; :class:`InputError` (naming the file) if it has no readable frame."""
    if inputs.pattern:
        first = next(((k, p) for k, p in enumerate(inputs.paths) if p is not None and _imread_rgb(p) is not None),
                     None)
        if first is None:
            raise InputError(f"--image {inputs.source}: none of the {len(inputs.paths)} files is a readable image")
        H, W = _imread_rgb(first[1]).shape[:2]  # type: ignore[union-attr]
        return VideoSource(inputs, float(fps or DEFAULT_PATTERN_FPS), len(inputs.paths), int(W), int(H))
    src = inputs.source
    if Path(src).stat().st_size == 0:
        raise InputError(f"--image {src}: the video file is empty (0 bytes)")
    cap = cv2.VideoCapture(src)
    try:
        if not cap.isOpened():
            raise InputError(f"--image {src}: cv2.VideoCapture cannot open it (not a video, or corrupt)")
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        rate = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        ok, bgr = cap.read()
        if not ok or bgr is None:
            raise InputError(f"--image {src}: the video has no readable frame (empty or corrupt)")
        H, W = bgr.shape[:2]
        if count <= 0:  # no frame count in the header: count by decoding
            count = 1
            while cap.grab():
                count += 1
    finally:
        cap.release()
    return VideoSource(inputs, float(fps or (rate if rate > 0 else DEFAULT_PATTERN_FPS)), count, int(W), int(H))


# --------------------------------------------------------------------------- resumable runs


def partial_path(out: str | Path) -> Path:
    """Where a sequence run keeps its finished frames: ``OUT.partial.jsonl``."""
    out = Path(out)
    return out.with_name(out.name + ".partial.jsonl")


def _read_partial(path: Path, run: Mapping[str, Any]) -> dict[int, dict[str, Any]]:
    """Frames recorded by an earlier run of the same command (a torn last line is ignored)."""
    if not path.is_file():
        return {}
    lines = path.read_text(encoding="utf-8").splitlines()
    try:
        header = json.loads(lines[0]) if lines else None
    except json.JSONDecodeError:
        header = None
    if header is None or header.get("run") != json.loads(json.dumps(run)):
        raise InputError(f"{path}: left by a run with other inputs or options ({(header or {}).get('run')}); "
                         "delete it to start again")
    done: dict[int, dict[str, Any]] = {}
    for line in lines[1:]:
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            break  # torn write of a killed run: redo from here
        done[int(rec["frame"])] = rec
    return done


def _append(fh: Any, records: Sequence[Mapping[str, Any]]) -> None:
    for rec in records:
        fh.write(json.dumps(rec, separators=(",", ":")) + "\n")
    fh.flush()
    os.fsync(fh.fileno())


def _progress(total: int, initial: int, enabled: bool, desc: str) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="frame", desc=desc, disable=not enabled, file=sys.stderr,
                dynamic_ncols=True)


def _record(frame: Frame, fps: float, result: Any | None) -> dict[str, Any]:
    rec: dict[str, Any] = {"frame": frame.index, "time_s": frame.index / fps, "status": frame.status,
                           "reason": frame.reason}
    if frame.status != "ok":
        return rec
    if isinstance(result, str):
        rec.update(status="no_person", reason=f"frame {frame.index}: {result}")
        return rec
    est = dict(result)
    est.pop("parents", None)
    est.pop("estimate_version", None)
    rec.update(est)
    rec["frame"], rec["time_s"] = frame.index, frame.index / fps
    rec["status"] = "low_confidence" if est.get("low_confidence") else "ok"
    rec["reason"] = est.get("reason", "") or ""
    return rec


def _estimate_frames(video: VideoSource, done: dict[int, dict[str, Any]], estimate_batch: BatchFn,
                     batch_size: int, fh: Any, progress: bool, desc: str) -> None:
    """Estimate every frame not in ``done``, appending records to ``fh`` batch by batch (and to ``done``)."""
    bar = _progress(video.frame_count, len(done), progress, desc)
    pending: list[Frame] = []

    def flush() -> None:
        good = [f for f in pending if f.rgb is not None]
        results = estimate_batch([f.rgb for f in good], [f.image for f in good]) if good else []  # type: ignore[misc]
        by_index = {f.index: r for f, r in zip(good, results, strict=True)}
        recs = [_record(f, video.fps, by_index.get(f.index)) for f in pending]
        _append(fh, recs)
        done.update({r["frame"]: r for r in recs})
        bar.update(len(pending))
        pending.clear()

    try:
        for frame in video.frames(skip=set(done)):
            pending.append(frame)
            if len(pending) >= batch_size:
                flush()
        if pending:
            flush()
    finally:
        bar.close()


def smooth_records(records: list[dict[str, Any]], window: int, polyorder: int) -> None:
    """Add ``joints_2d_smoothed`` / ``joints_3d_cam_smoothed`` to every ``ok`` frame (null elsewhere), in place."""
    good = [r["status"] == "ok" for r in records]
    if not any(good):
        return
    J = len(next(r for r in records if r["status"] == "ok")["joints_3d_cam"])
    for key, dim in (("joints_2d", 2), ("joints_3d_cam", 3)):
        raw = np.full((len(records), J, dim), np.nan)
        for i, r in enumerate(records):
            if good[i] and r.get(key) is not None:
                raw[i] = r[key]
        have = [g and bool(np.all(np.isfinite(raw[i]))) for i, g in enumerate(good)]
        sm = savgol_runs(raw, have, window, polyorder)
        for i, r in enumerate(records):
            if r["status"] in ("ok", "low_confidence"):
                r[f"{key}_smoothed"] = sm[i].tolist() if have[i] else None


@dataclass
class SequenceOptions:
    """How :func:`run_sequence` runs: frames per batch, smoothing (``window`` 0 = off), progress bar, fps."""

    batch_size: int = 8
    window: int = DEFAULT_WINDOW
    polyorder: int = DEFAULT_POLYORDER
    progress: bool = True
    fps: float | None = None


def run_sequence(inputs: Inputs, out: str | Path, estimate_batch: BatchFn, *, estimator: str,
                 clip_camera: Callable[[list[dict[str, Any]]], tuple[dict[str, Any], str]],
                 run_key: Mapping[str, Any], options: SequenceOptions | None = None,
                 extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Estimate every frame of a video (resumable, module docstring) and write the sequence file ``out``.

    ``clip_camera(records)`` gives the clip's camera and how it was obtained from the frames with an
    estimate (it may also rewrite their ``camera``); ``run_key``: what identifies the run (checkpoint,
    options) for resuming. Returns the sequence dict that was written.
    """
    from datagen.dataset.sequence_file import write_sequence

    opts = options or SequenceOptions()
    video = open_video(inputs, opts.fps)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    part = partial_path(out)
    run = {"estimator": estimator, "source": inputs.source, **run_key}
    done = _read_partial(part, run)
    if not done:
        with open(part, "w", encoding="utf-8") as fh:
            _append(fh, [{"run": run}])
    else:  # rewrite without a torn tail before appending
        with open(part, "w", encoding="utf-8") as fh:
            _append(fh, [{"run": run}, *[done[k] for k in sorted(done)]])
    with open(part, "a", encoding="utf-8") as fh:
        _estimate_frames(video, done, estimate_batch, max(1, int(opts.batch_size)), fh, opts.progress,
                         f"{estimator} {Path(inputs.source).name}")
    records = [done[k] for k in range(video.frame_count)]
    with_est = [r for r in records if r["status"] in ("ok", "low_confidence")]
    if not with_est:
        reasons = sorted({r["reason"].split(": ", 1)[-1] for r in records})[:3]
        raise InputError(f"--image {inputs.source}: no frame gave an estimate ({'; '.join(reasons)}); "
                         f"the frames done are kept in {part}")
    camera, camera_source = clip_camera(with_est)
    if opts.window and opts.window > 1:
        smooth_records(records, int(opts.window), int(opts.polyorder))
    first = with_est[0]
    seq = {
        "estimator": estimator, "source": inputs.source, "fps": video.fps, "width": video.width,
        "height": video.height, "frame_count": video.frame_count, "joint_names": first["joint_names"],
        "parents": first.get("parents"), "camera": camera, "camera_source": camera_source,
        "smoothing": ({"method": "savgol", "window": int(opts.window), "polyorder": int(opts.polyorder)}
                      if opts.window and opts.window > 1 else None),
        "frames": [{k: v for k, v in r.items() if k != "joint_names"} for r in records],
        "counts": {s: sum(r["status"] == s for r in records) for s in
                   ("ok", "low_confidence", "no_person", "unreadable", "bad_size")},
        **dict(extra or {}),
    }
    if seq["parents"] is None:
        from datagen.dataset.estimate_file import skeleton_parents

        seq["parents"] = skeleton_parents(seq["joint_names"])
    write_sequence(out, seq)
    part.unlink(missing_ok=True)
    return seq


def run_images(inputs: Inputs, out_dir: str | Path, estimate_batch: BatchFn, *, batch_size: int = 8,
               progress: bool = True, desc: str = "estimate") -> tuple[int, int, list[str]]:
    """One estimate file per image of a folder / glob into ``out_dir`` (``<stem>.estimate.json``).

    Existing estimate files are skipped (resume). Returns (written, skipped, errors), each error a
    line naming the file.
    """
    from datagen.dataset.estimate_file import write_estimate

    out_dir = Path(out_dir)
    if out_dir.suffix == ".json":
        raise InputError(f"--out {out_dir}: a folder or glob of images writes one estimate file per image; "
                         "give an output folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    stems: dict[str, int] = {}
    targets = []
    for p in inputs.paths:
        assert p is not None
        n = stems.get(p.stem, 0)
        stems[p.stem] = n + 1
        targets.append((p, out_dir / (f"{p.stem}.estimate.json" if n == 0 else f"{p.stem}_{n}.estimate.json")))
    todo = [(p, t) for p, t in targets if not t.is_file()]
    skipped, written, errors = len(targets) - len(todo), 0, []
    bar = _progress(len(targets), skipped, progress, desc)
    try:
        for i in range(0, len(todo), max(1, batch_size)):
            chunk = todo[i:i + max(1, batch_size)]
            good, rgbs = [], []
            for p, t in chunk:
                rgb = _imread_rgb(p)
                if rgb is None:
                    errors.append(f"{p}: not a readable image")
                else:
                    good.append((p, t))
                    rgbs.append(rgb)
            results = estimate_batch(rgbs, [str(p.resolve()) for p, _ in good]) if good else []
            for (p, t), res in zip(good, results, strict=True):
                if isinstance(res, str):
                    errors.append(f"{p}: {res}")
                    continue
                write_estimate(t, res)
                written += 1
            bar.update(len(chunk))
    finally:
        bar.close()
    return written, skipped, errors


__all__ = [
    "DEFAULT_PATTERN_FPS",
    "IMAGE_SUFFIXES",
    "VIDEO_SUFFIXES",
    "BatchFn",
    "Frame",
    "InputError",
    "Inputs",
    "SequenceOptions",
    "VideoSource",
    "open_video",
    "partial_path",
    "resolve_inputs",
    "run_images",
    "run_sequence",
    "smooth_records",
]
