"""Body asset files in the data directory: where they are, and the errors when they are missing or broken (bpy-free)."""

from __future__ import annotations

from pathlib import Path

from datagen.core.paths import DATA_DIR_ENV
from datagen.core.paths import data_dir as default_data_dir

# --------------------------------------------------------------------------- errors


class BodyAssetError(ValueError):
    """A body asset file is malformed or inconsistent (names the file and what is wrong)."""


class MissingAssetError(FileNotFoundError):
    """A body asset file is not in the data directory (names the file and the directory)."""


def asset_path(relative: str, data_dir: str | Path | None = None) -> Path:
    """Absolute path of an asset file inside the data directory; :class:`MissingAssetError` if absent.

    ``data_dir`` defaults to :func:`datagen.core.paths.data_dir` (``$POSESYNTH_DATA_DIR`` or ``../shared/data``).
    """
    root = Path(data_dir).expanduser().resolve() if data_dir is not None else default_data_dir()
    path = root / relative
    if not path.is_file():
        raise MissingAssetError(
            f"body asset file {relative!r} not found: {path} is missing from the PoseSynth data directory {root} "
            f"(pass data_dir= or set {DATA_DIR_ENV}; the files are listed in the data directory's SOURCES.md)"
        )
    return path
