"""The user's own rigged character (``body.files``): finding its bone map, auto-detection, fitting (bpy-free).

Lookup of the bone map of a character file ``DIR/char.glb`` (first hit wins; grammar: docs/bodies.md):

1. ``DIR/char.posesynth.json`` or ``DIR/char.bone_map.json`` next to the file;
2. ``char.json`` / ``char.bone_map.json`` on the bone-map search path: ``dirs=``, then the folders of
   ``$POSESYNTH_BONE_MAP_DIR`` (``os.pathsep``-separated), then the built-in ``datagen/bodies/bone_maps``;
3. auto-detection from the rig's bone names (:func:`detect_bone_map`) among the maps on the search path
   that have a ``"detect"`` entry (Mixamo, Rigify, MakeHuman default / game_engine / cmu_mb, Quaternius,
   VRM humanoid are built in).

Bone names are compared after removing the map's ``detect.strip`` regular expression from the rig's
names (``"^mixamorig[0-9]*[:_]"`` turns ``mixamorig:Hips``, ``mixamorig_Hips`` and ``mixamorig1:Hips``
into ``Hips``). Rig bones a map does not list follow their parents; every bone the map requires (its
``detect.required``, by default the mapped bones, the root and the bones of ``joints``) must exist.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from datagen.bodies.bone_map import BONE_MAP_DIR, BoneMap, BoneMapError, load_bone_map
from datagen.core.paths import search_path

#: Environment variable naming extra bone-map folders (os.pathsep-separated).
BONE_MAP_DIR_ENV = "POSESYNTH_BONE_MAP_DIR"

#: Character file formats :mod:`datagen.blender.user_rig` imports.
USER_RIG_SUFFIXES = (".glb", ".gltf", ".fbx", ".blend")

DirsArg = str | Path | Sequence[str | Path] | None


class UserRigError(ValueError):
    """A user's character file cannot be used as a body; the message names the file and says why."""


def bone_map_dirs(dirs: DirsArg = None) -> list[Path]:
    """The bone-map search path: ``dirs``, then ``$POSESYNTH_BONE_MAP_DIR``, then the built-in folder."""
    return search_path(dirs, BONE_MAP_DIR_ENV, BONE_MAP_DIR)


def bone_map_file_for(path: str | Path, dirs: DirsArg = None) -> Path | None:
    """The bone-map file for character file ``path`` by lookup steps 1 and 2 (module docstring), or ``None``."""
    path = Path(path)
    for cand in (path.with_name(f"{path.stem}.posesynth.json"), path.with_name(f"{path.stem}.bone_map.json")):
        if cand.is_file():
            return cand
    for d in bone_map_dirs(dirs):
        for cand in (d / f"{path.stem}.json", d / f"{path.stem}.bone_map.json"):
            if cand.is_file():
                return cand
    return None


def rig_names(bone_map: BoneMap, rig_bones: Sequence[str]) -> dict[str, str]:
    """Rig bone -> the map's name for it (after ``bone_map.strip``), for the rig bones the map names (in
    ``bones``, ``joints`` or ``detect.required``)."""
    pattern = re.compile(bone_map.strip) if bone_map.strip else None
    known = {*bone_map.bones, *bone_map.required, *(b for ts in bone_map.joints.values() for _, _, b in ts)}
    out: dict[str, str] = {}
    for b in rig_bones:
        name = pattern.sub("", b, count=1) if pattern is not None else b
        if name in known and name not in out.values():
            out[b] = name
    return out


@dataclass(frozen=True)
class FittedMap:
    """A bone map fitted to one rig.

    Attributes:
        bone_map: the map with exactly the rig's bones (renamed to the map's names; bones the map does
            not list follow their parents), rig order.
        rename: rig bone name -> map name, for the bones whose names change.
        missing: bones the map requires that the rig lacks (map names); empty when it fits.
        coverage: how many of the map's bones the rig has.
    """

    bone_map: BoneMap
    rename: dict[str, str]
    missing: list[str]
    coverage: int


def fit_bone_map(bone_map: BoneMap, rig_bones: Sequence[str]) -> FittedMap:
    """Fit ``bone_map`` to a rig with the bones ``rig_bones`` (see :class:`FittedMap`)."""
    names = rig_names(bone_map, rig_bones)
    present = set(names.values())
    missing = [b for b in bone_map.required if b not in present]
    bones = {names.get(b, b): bone_map.bones.get(names.get(b, b)) for b in rig_bones}
    fitted = replace(bone_map, bones=bones)
    return FittedMap(fitted, {r: m for r, m in names.items() if r != m}, missing, len(present))


def detect_bone_map(rig_bones: Sequence[str], dirs: DirsArg = None, where: str = "") -> FittedMap:
    """The map with a ``"detect"`` entry on the search path whose required bones the rig all has; the best
    coverage of the map's bones wins, then the first on the search path. :class:`UserRigError` listing each
    candidate's missing bones when none fits."""
    fits: list[tuple[int, int, FittedMap]] = []
    misses: list[tuple[int, str]] = []
    seen: set[str] = set()
    order = 0
    for d in bone_map_dirs(dirs):
        if not d.is_dir():
            continue
        for p in sorted(d.glob("*.json")):
            if p.stem in seen:
                continue
            seen.add(p.stem)
            try:
                m = load_bone_map(p)
            except BoneMapError:
                continue
            if not m.detect:
                continue
            fitted = fit_bone_map(m, rig_bones)
            order += 1
            if not fitted.missing:
                fits.append((fitted.coverage, -order, fitted))
            else:
                shown = ", ".join(fitted.missing[:6]) + (", ..." if len(fitted.missing) > 6 else "")
                misses.append((len(fitted.missing), f"{m.name} lacks {len(fitted.missing)} bones ({shown})"))
    if fits:
        return max(fits, key=lambda t: (t[0], t[1]))[2]
    misses.sort()
    bones = ", ".join(rig_bones[:8]) + (", ..." if len(rig_bones) > 8 else "")
    raise UserRigError(
        f"{where}no bone map found for this rig ({len(rig_bones)} bones: {bones}) and none of the known rigs fits: "
        f"{'; '.join(t for _, t in misses) or 'no bone maps with a detect rule'}. Write a bone map next to the "
        f"file (<stem>.posesynth.json) or on ${BONE_MAP_DIR_ENV} (docs/bodies.md, 'Your own character')")


def choose_bone_map(path: str | Path, rig_bones: Sequence[str], dirs: DirsArg = None) -> FittedMap:
    """The bone map of character file ``path`` with rig bones ``rig_bones``: a file found by lookup steps 1-2,
    else auto-detection; :class:`UserRigError` naming ``path`` when the map does not fit (bones listed) or is
    invalid."""
    where = f"{path}: "
    found = bone_map_file_for(path, dirs)
    if found is None:
        return detect_bone_map(rig_bones, dirs, where)
    try:
        m = load_bone_map(found)
    except BoneMapError as exc:
        raise UserRigError(f"{where}{exc}") from None
    fitted = fit_bone_map(m, rig_bones)
    if fitted.missing:
        raise UserRigError(f"{where}the rig lacks bones that bone map {m.name!r} ({found}) maps: {fitted.missing} "
                           f"(rig bones: {list(rig_bones)[:12]}{' ...' if len(rig_bones) > 12 else ''})")
    return fitted
