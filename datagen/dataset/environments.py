"""Environment scenes (bpy-free part): names, the cache folder, the user .blend check, the per-sample draw.

``scene.blend`` of a config names the environment(s) a body stands in (docs/environments.md):
``""`` (the default) is PoseSynth's open world (a floor plane under a procedural sky); a
built-in name (:data:`BUILTIN_ENVIRONMENTS`) is built by :mod:`datagen.blender.environment_builders`
on first use and cached in :func:`environment_cache_dir`; anything else is a user's ``.blend``
file, which must hold a mesh object named :data:`PLACEMENT_AREA` (flat faces on the floor where
the body may stand; metres, Z up). A list draws one entry per sample.

The plan of a sample in an environment gets ``plan["scene"]`` = {``environment``, ``file``,
``candidates``}: :data:`PLACEMENT_TRIES` candidate placements as uniform numbers in [0, 1)
(``[area, barycentric a, barycentric b, heading]``), drawn from the sample's own stream
``default_rng([seed, 5])`` so that every other draw of the plan is as it was. The Blender
side (:mod:`datagen.blender.environment`) maps them into the placement area and takes the first
one where the body is free of collisions and the camera is not inside anything.
"""

from __future__ import annotations

import gzip
import os
from pathlib import Path
from typing import Any

import numpy as np

#: Environments the project builds itself (blend_templates/build_environments.py).
BUILTIN_ENVIRONMENTS = ("room", "outdoor")

#: Name of the mesh object that marks where the body may stand (its faces lie on the floor).
PLACEMENT_AREA = "PoseSynthPlacementArea"

#: Candidate placements drawn per sample (the first collision-free one is used).
PLACEMENT_TRIES = 48

#: The random stream of the placement draws (streams 1-4 are the shape, clothes, user file and others').
PLACEMENT_STREAM = 5


def environment_cache_dir() -> Path:
    """Where built-in environments are cached: ``$POSESYNTH_CACHE_DIR/environments``, else
    ``$XDG_CACHE_HOME/posesynth/environments`` (default ``~/.cache/posesynth/environments``)."""
    own = os.environ.get("POSESYNTH_CACHE_DIR", "")
    if own:
        return Path(own).expanduser() / "environments"
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return base / "posesynth" / "environments"


def blend_names(value: Any) -> list[str]:
    """``scene.blend`` as a list of entries (``""`` or ``[]``: none)."""
    if isinstance(value, str):
        return [value] if value else []
    return list(value)


def check_blend_file(path: Path) -> str | None:
    """Why the user's environment file ``path`` cannot be used, or None if it can (as far as a reader
    without Blender sees: it exists, is a .blend, and names a :data:`PLACEMENT_AREA` object).

    Uncompressed and gzip-compressed files are searched for the object's name; a zstd-compressed
    file (Blender 3.0+ "Compress") is checked when Blender loads it."""
    if not path.is_file():
        return "file not found"
    if path.suffix.lower() != ".blend":
        return f"not a .blend file (suffix {path.suffix!r})"
    data = path.read_bytes()
    if data[:2] == b"\x1f\x8b":
        data = gzip.decompress(data)
    elif data[:4] == b"\x28\xb5\x2f\xfd":
        return None  # zstd: Blender checks the placement area when it loads the file
    if not data.startswith(b"BLENDER"):
        return "not a Blender file (no BLENDER header)"
    if b"OB" + PLACEMENT_AREA.encode() not in data:
        return (f"no object named {PLACEMENT_AREA!r} (a mesh whose faces mark the floor area where the body "
                "may stand; docs/environments.md)")
    return None


def environment_entry(entry: str) -> dict[str, Any]:
    """``{"environment": name, "file": path or None}`` of one ``scene.blend`` entry (a built-in name or a
    .blend path; the file of a built-in one is found or built in Blender)."""
    if entry in BUILTIN_ENVIRONMENTS:
        return {"environment": entry, "file": None}
    return {"environment": Path(entry).stem, "file": str(entry)}


def draw_scene(scene_cfg: dict[str, Any], seed: int) -> dict[str, Any] | None:
    """The environment and candidate placements of the sample of seed ``seed`` (None: the open world).

    Drawn from ``default_rng([seed, PLACEMENT_STREAM])``: the entry of ``scene.blend`` (uniform), then
    :data:`PLACEMENT_TRIES` rows of 4 uniforms in [0, 1): area pick, two barycentric numbers, heading."""
    entries = blend_names(scene_cfg["blend"])
    if not entries:
        return None
    rng = np.random.default_rng([int(seed), PLACEMENT_STREAM])
    chosen = environment_entry(entries[int(rng.integers(len(entries)))] if len(entries) > 1 else entries[0])
    chosen["candidates"] = rng.uniform(0.0, 1.0, (PLACEMENT_TRIES, 4)).round(9).tolist()
    return chosen
