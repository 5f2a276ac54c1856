"""bpy-free motion-capture I/O: BVH and ASF/AMC readers, forward kinematics, skeleton mappings.

Everything here imports numpy only (never ``bpy``). Output convention: metres,
WORLD = Blender world, Z up (source Y-up vectors ``(x, y, z)`` become
``(x, -z, y)``, as Blender's BVH importer does with its default axes).

Typical use::

    from datagen import mocap
    m = mocap.load("01_01.bvh")              # or "01_01.amc" (ASF found next to it)
    xyz = m.positions()                      # (frames, joints, 3) metres, Z up
    names, can = mocap.to_canonical(m)       # mapping auto-detected by joint names
    names16, ego = mocap.to_target(can, "xr_egopose16")

Command line: ``python -m datagen.mocap info FILE [--mapping NAME]``.
"""

from __future__ import annotations

from pathlib import Path

from datagen.mocap.asfamc import AMC_DEFAULT_FPS, find_asf, load_asf_amc
from datagen.mocap.bvh import load_bvh
from datagen.mocap.errors import MocapError, SkeletonError
from datagen.mocap.motion import CMU_SCALE, UNIT_SCALES, Motion, guess_scale
from datagen.mocap.skeleton import (
    SKELETON_DIR_ENV,
    SourceMapping,
    TargetSet,
    canonical_joints,
    canonical_parents,
    detect_mapping,
    list_mappings,
    load_mapping,
    load_target,
    skeleton_dirs,
    standing_height,
    to_canonical,
    to_target,
)

__all__ = [
    "AMC_DEFAULT_FPS",
    "CMU_SCALE",
    "SKELETON_DIR_ENV",
    "UNIT_SCALES",
    "MocapError",
    "Motion",
    "SkeletonError",
    "SourceMapping",
    "TargetSet",
    "canonical_joints",
    "canonical_parents",
    "detect_mapping",
    "find_asf",
    "guess_scale",
    "list_mappings",
    "load",
    "load_asf_amc",
    "load_bvh",
    "load_mapping",
    "load_target",
    "skeleton_dirs",
    "standing_height",
    "to_canonical",
    "to_target",
]


def load(
    path: str | Path,
    asf: str | Path | None = None,
    amc: str | Path | None = None,
    *,
    scale: float | str | None = None,
    fps: float | None = None,
) -> Motion:
    """Read a motion file, dispatching on the extension.

    * ``.bvh``: :func:`load_bvh`.
    * ``.amc``: :func:`load_asf_amc` with ``asf`` or, when ``asf`` is None, the
      ASF found by :func:`find_asf` (``07_05-walk.amc`` -> ``07.asf`` or
      ``07-walk.asf`` in the same folder).
    * ``.asf``: with ``amc=...`` the motion; without, a one-frame rest pose.

    Args:
        path: the file.
        asf: skeleton for an AMC file.
        amc: motion for an ASF file.
        scale: metres per file unit. Default (None): CMU units, 0.0254 / 0.45 =
            0.056444 m, for BVH; ``0.0254 / (:units length)`` for ASF (= CMU for
            CMU files). A float, ``"auto"`` (guess from the skeleton's height)
            or a unit name (``"cm"``, ``"m"``, ...; see :data:`UNIT_SCALES`).
        fps: override the frame rate (BVH: from ``Frame Time``; AMC: 120).

    Returns:
        A :class:`Motion` in metres, world Z up.

    Raises:
        MocapError: unreadable/malformed input; the message names file and line.
    """
    p = Path(path)
    ext = p.suffix.lower()
    if ext == ".bvh":
        if asf is not None or amc is not None:
            raise MocapError("asf=/amc= only apply to ASF/AMC files", p)
        return load_bvh(p, scale=scale, fps=fps)
    if ext == ".amc":
        if amc is not None:
            raise MocapError("amc= given for an .amc path (pass the ASF as asf=)", p)
        if not p.exists():
            raise MocapError("file not found", p)
        skel = Path(asf) if asf is not None else find_asf(p)
        return load_asf_amc(skel, p, scale=scale, fps=fps)
    if ext == ".asf":
        if asf is not None:
            raise MocapError("asf= given for an .asf path (pass the motion as amc=)", p)
        return load_asf_amc(p, amc, scale=scale, fps=fps)
    if not p.exists():
        raise MocapError("file not found", p)
    raise MocapError(f"unknown motion file type {p.suffix!r} (expected .bvh, .amc or .asf)", p)
