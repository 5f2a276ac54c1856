"""Where PoseSynth finds its data files.

The data directory holds the mocap, body, photo and calibration files PoseSynth
reads but never ships; ``python -m datagen.data fetch`` downloads them (pinned
by commit and checked by size and sha256, see ``docs/data.md``). It is, in order
of precedence:

1. the ``POSESYNTH_DATA_DIR`` environment variable;
2. ``<repository root>/../shared/data`` if that folder exists (the development
   and CI copy);
3. the per-user data folder ``$XDG_DATA_HOME/posesynth/data`` (default
   ``~/.local/share/posesynth/data``), where ``fetch`` puts the files by default.
   When no folder exists at all, this is the one returned, so that errors name
   the place ``fetch`` would fill.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

#: Repository root (the folder that holds ``datagen/``).
REPO_ROOT = Path(__file__).resolve().parents[2]

#: Environment variable that overrides the data directory.
DATA_DIR_ENV = "POSESYNTH_DATA_DIR"

#: The development / CI data directory next to the repository.
SHARED_DATA_DIR = REPO_ROOT.parent / "shared" / "data"

#: Command that downloads the data directory (named in error messages).
FETCH_COMMAND = "python -m datagen.data fetch"


def xdg_data_dir() -> Path:
    """The per-user data directory: ``$XDG_DATA_HOME/posesynth/data`` (default ``~/.local/share/...``).

    A relative ``XDG_DATA_HOME`` is ignored, as the XDG base directory specification asks.
    """
    home = os.environ.get("XDG_DATA_HOME", "")
    base = Path(home) if home and Path(home).is_absolute() else Path.home() / ".local" / "share"
    return (base / "posesynth" / "data").resolve()


def data_dir_origin() -> tuple[Path, str]:
    """The data directory and why it was chosen: ``"env"``, ``"shared"`` or ``"xdg"``."""
    env = os.environ.get(DATA_DIR_ENV)
    if env:
        return Path(env).expanduser().resolve(), "env"
    if SHARED_DATA_DIR.is_dir():
        return SHARED_DATA_DIR.resolve(), "shared"
    return xdg_data_dir(), "xdg"


def data_dir() -> Path:
    """Return the data directory (``$POSESYNTH_DATA_DIR`` > ``../shared/data`` > XDG; not checked further)."""
    return data_dir_origin()[0]


def data_path(*parts: str) -> Path:
    """Return a path inside the data directory, raising a clear error if missing."""
    root = data_dir()
    path = root.joinpath(*parts)
    if not path.exists():
        raise FileNotFoundError(
            f"{path} not found in the PoseSynth data directory {root}: run `{FETCH_COMMAND}` to download "
            f"the data set (or set {DATA_DIR_ENV} to point at a copy)"
        )
    return path


def input_file(path: str | Path) -> Path:
    """A user-given input file: as given if it exists, else (if relative) inside the data directory.

    So ``mocap/cmu_bvh_mb/02_01.bvh`` names the shared take wherever the data directory
    is (``../shared/data``, ``$POSESYNTH_DATA_DIR`` or the fetched per-user copy). A path
    found in neither place is returned as given, for the caller's "not found" error.
    Usable as an argparse ``type``.
    """
    given = Path(path).expanduser()
    if given.exists() or given.is_absolute():
        return given
    in_data = data_dir() / given
    return in_data if in_data.exists() else given


def search_path(dirs: str | Path | Sequence[str | Path] | None, env_var: str, builtin: Path) -> list[Path]:
    """A data-file search path, first hit wins: ``dirs``, then the ``os.pathsep``-separated folders of the
    environment variable ``env_var``, then ``builtin``; duplicates (same resolved folder) dropped.

    Used by the skeleton mappings (``$POSESYNTH_SKELETON_DIR``) and the bone maps
    (``$POSESYNTH_BONE_MAP_DIR``)."""
    out: list[Path] = []
    if dirs is not None:
        if isinstance(dirs, (str, Path)):
            dirs = [dirs]
        out.extend(Path(d).expanduser() for d in dirs)
    env = os.environ.get(env_var, "")
    out.extend(Path(d).expanduser() for d in env.split(os.pathsep) if d.strip())
    out.append(builtin)
    seen: set[Path] = set()
    uniq = []
    for d in out:
        r = d.resolve()
        if r not in seen:
            seen.add(r)
            uniq.append(d)
    return uniq
