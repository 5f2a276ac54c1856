"""Where the trained models that ship with PoseSynth live, and how the CLIs find them.

    from pipeline.common.models import default_checkpoint
    default_checkpoint("fisheye")   # models/fisheye/fisheye_r18.pt (+ .json next to it)
    default_checkpoint("selfocc")   # models/selfocc/ (a folder: 3D stage, part detector, pictorial model)

``python -m pipeline estimate|evaluate --estimator X`` use these when ``--checkpoint`` is not
given; the add-on runs ``python -m pipeline estimate`` without ``--checkpoint`` unless its
preferences name one. The environment variable ``POSESYNTH_MODELS`` replaces the ``models``
folder (e.g. for models trained on a GPU machine).
"""

from __future__ import annotations

import os
from pathlib import Path

#: The repository's ``models`` folder (committed, small trained models).
MODELS_DIR = Path(__file__).resolve().parents[2] / "models"

#: Default checkpoint of each estimator, relative to the models folder.
DEFAULT_CHECKPOINTS = {
    "fisheye": Path("fisheye") / "fisheye_r18.pt",
    "selfocc": Path("selfocc"),
}


def models_dir() -> Path:
    """``$POSESYNTH_MODELS`` if set, else :data:`MODELS_DIR`."""
    env = os.environ.get("POSESYNTH_MODELS")
    return Path(env).expanduser() if env else MODELS_DIR


def default_checkpoint(estimator: str) -> Path:
    """The shipped checkpoint (file or folder) of ``"fisheye"`` or ``"selfocc"``; it may not exist yet."""
    try:
        rel = DEFAULT_CHECKPOINTS[estimator]
    except KeyError:
        raise ValueError(f"unknown estimator {estimator!r}; known: {', '.join(sorted(DEFAULT_CHECKPOINTS))}") from None
    return models_dir() / rel


def checkpoint_or_default(estimator: str, given: str | Path | None, must_exist: bool = True) -> Path:
    """``given`` (``--checkpoint``), else the shipped checkpoint of ``estimator``.

    With ``must_exist``, a missing shipped checkpoint raises FileNotFoundError naming it.
    """
    if given is not None:
        return Path(given)
    default = default_checkpoint(estimator)
    if must_exist and not default.exists():
        raise FileNotFoundError(f"no --checkpoint given and the shipped model {default} does not exist")
    return default


__all__ = ["DEFAULT_CHECKPOINTS", "MODELS_DIR", "checkpoint_or_default", "default_checkpoint", "models_dir"]
