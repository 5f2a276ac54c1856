"""Running the pose estimators out of process (``python -m pipeline estimate``) and checking that they can run."""

from __future__ import annotations

import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from datagen.core.files import atomic_write_json, load_json
from datagen.dataset.estimate_file import read_estimate

# --------------------------------------------------------------------------- running estimators

#: Estimators the add-on offers: UI key -> name passed to ``python -m pipeline estimate --estimator``.
ESTIMATORS = {"A": "selfocc", "B": "fisheye"}
#: Suffixes of the video files ``python -m pipeline estimate`` turns into sequence files (pipeline.common.video).
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv", ".ogv")


def is_video(path: str | Path) -> bool:
    """Whether ``path`` names a video file (by its suffix): the estimator writes a sequence file for it."""
    return Path(path).suffix.lower() in VIDEO_SUFFIXES


class EstimatorError(RuntimeError):
    """An estimator cannot run (none installed, bad environment) or failed; the message says why."""


def estimator_command(python: str, estimator: str, image: str | Path, out: str | Path, device: str = "cpu",
                      camera: str | Path | None = None, checkpoint: str | Path | None = None) -> list[str]:
    """The argument list that runs an estimator out of process (no shell)::

        PYTHON -m pipeline estimate --estimator NAME --image IMAGE --out OUT.json --device cpu|cuda
               [--checkpoint CKPT] [--camera CAMERA.json]

    (the pipeline's CLI, ``pipeline/__main__.py``); it writes an estimate file (this module's
    format) to ``OUT.json``. ``camera``: a known camera of the image (spec JSON file).
    """
    cmd = [str(python), "-m", "pipeline", "estimate", "--estimator", estimator, "--image", str(image),
           "--out", str(out), "--device", device.lower()]
    if checkpoint:
        cmd += ["--checkpoint", str(checkpoint)]
    if camera is not None:
        cmd += ["--camera", str(camera)]
    return cmd


def _python_env(extra_path: str | Path | None) -> dict[str, str]:
    import os

    env = dict(os.environ)
    env.pop("PYTHONHOME", None)  # Blender's own Python home must not leak into another interpreter
    if extra_path is not None:
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(extra_path), env.get("PYTHONPATH", "")) if p)
    return env


def _last_line(proc: Any) -> str:
    lines = (proc.stderr or proc.stdout or "").strip().splitlines()
    return lines[-1] if lines else f"exit status {proc.returncode}"


def check_estimator(python: str | None, estimator: str, search_path: str | Path | None = None,
                    timeout: float = 180.0, cwd: str | Path | None = None) -> None:
    """Raise EstimatorError unless ``python`` can run ``estimator``.

    Runs ``PYTHON -m pipeline estimate --estimator NAME --help`` (exit status 0 when the
    estimator is installed). ``search_path`` is prepended to the child's PYTHONPATH (e.g. a
    PoseSynth checkout); ``cwd``: its working directory (default: the system's temporary folder,
    so that ``-m`` does not pick up packages from the caller's working directory).
    """
    import subprocess

    if not python:
        raise EstimatorError("no estimator Python set: choose the Python executable of the environment where the "
                             "PoseSynth estimators are installed (add-on preferences)")
    if not Path(python).is_file():
        raise EstimatorError(f"estimator Python {python} does not exist (add-on preferences)")
    cmd = [str(python), "-m", "pipeline", "estimate", "--estimator", estimator, "--help"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=_python_env(search_path),
                              cwd=str(cwd or tempfile.gettempdir()), check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise EstimatorError(f"cannot run the estimator Python {python}: {exc}") from None
    if proc.returncode != 0:
        raise EstimatorError(f"no estimator is installed: {python} cannot run 'python -m pipeline estimate "
                             f"--estimator {estimator}' ({_last_line(proc)}); install the PoseSynth estimators "
                             "(pipeline) into that environment")


def run_estimator(python: str | None, estimator: str, image: str | Path, out: str | Path, device: str = "cpu",
                  camera: Mapping[str, Any] | None = None, checkpoint: str | Path | None = None,
                  search_path: str | Path | None = None, timeout: float | None = None) -> dict[str, Any]:
    """Run ``estimator`` on ``image`` in the estimator environment; return the validated estimate
    (for a video, :func:`is_video`, the validated sequence file).

    ``camera``: a known camera (spec dict) passed as ``--camera`` (a JSON file next to ``out``);
    ``checkpoint``: the estimator's weights. The child runs in ``out``'s folder with absolute paths.
    Raises EstimatorError (not installed, failed, no
    output) or EstimateFileError (bad output).
    """
    import subprocess

    image = Path(image).expanduser().resolve()
    if not image.is_file():
        raise EstimatorError(f"image {image} not found")
    out = Path(out).expanduser().resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    check_estimator(python, estimator, search_path, cwd=out.parent)
    cam_file = None
    if camera is not None:
        cam_file = out.with_name(out.stem + ".camera.json")
        atomic_write_json(cam_file, dict(camera))
    cmd = estimator_command(str(python), estimator, image, out, device, cam_file, checkpoint)
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=_python_env(search_path),
                              cwd=str(out.parent), check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise EstimatorError(f"estimator {estimator} did not finish: {exc}") from None
    if proc.returncode != 0:
        hint = " (set the estimator's checkpoint in the add-on preferences)" if (
            "--checkpoint" in (proc.stderr or "") and not checkpoint) else ""
        raise EstimatorError(f"estimator {estimator} failed (exit status {proc.returncode}): {_last_line(proc)}{hint}")
    if not out.is_file():
        raise EstimatorError(f"estimator {estimator} wrote no estimate file {out}")
    if is_video(image):
        from datagen.dataset.sequence_file import read_sequence

        return read_sequence(out)
    return read_estimate(out)


def camera_file_of(image: str | Path) -> Path:
    """The camera file written next to a PoseSynth render (``NAME.camera.json``)."""
    image = Path(image)
    return image.with_name(image.stem + ".camera.json")


def pipeline_checkout() -> Path | None:
    """The PoseSynth checkout this ``datagen`` runs from when it holds the estimators (``pipeline/``),
    to be put on the estimator Python's path; None for an installed add-on (its copy has no pipeline)."""
    from datagen.core.paths import REPO_ROOT

    return REPO_ROOT if (REPO_ROOT / "pipeline" / "__init__.py").is_file() else None


def known_camera_of(image: str | Path) -> dict[str, Any] | None:
    """The camera spec written next to a PoseSynth render (:func:`render_preview`), or None."""
    path = camera_file_of(image)
    if not path.is_file():
        return None
    return load_json(path)

__all__ = [
    "ESTIMATORS",
    "VIDEO_SUFFIXES",
    "EstimatorError",
    "check_estimator",
    "estimator_command",
    "is_video",
    "known_camera_of",
    "pipeline_checkout",
    "run_estimator",
]
