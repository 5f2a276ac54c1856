"""Acclaim ASF skeleton reader (CMU's ``SS.asf``; numpy only).

:func:`parse_asf` reads the units, root, bone data (direction, length, axis, dof, limits) and
hierarchy into an :class:`AsfSkeleton` in the file's own frame and units; the AMC motion and
the kinematics that turn both into a ``Motion`` are in :mod:`datagen.mocap.asfamc`, whose
docstring gives the conventions.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from datagen.mocap._text import parse_float, read_lines
from datagen.mocap.errors import MocapError
from datagen.mocap.rotations import euler_product

_ROT_DOFS = {"rx": "X", "ry": "Y", "rz": "Z"}


@dataclass
class AsfBone:
    """One ``:bonedata`` entry (source units and frame, angles in radians)."""

    name: str
    line: int
    direction: np.ndarray | None = None
    length: float | None = None
    axis: np.ndarray | None = None
    axis_order: str = "XYZ"
    dof: list[str] = field(default_factory=list)
    limits: list[tuple[float, float]] = field(default_factory=list)


@dataclass
class AsfSkeleton:
    """A parsed ASF file (source units, source Y-up frame, radians)."""

    path: Path
    length_unit: float = 1.0
    angle_deg: bool = True
    root_order: list[str] = field(default_factory=lambda: ["TX", "TY", "TZ", "RX", "RY", "RZ"])
    root_axis_order: str = "XYZ"
    root_position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    root_orientation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    bones: dict[str, AsfBone] = field(default_factory=dict)
    children: dict[str, list[str]] = field(default_factory=dict)
    order: list[str] = field(default_factory=list)  # "root" + bones, depth first
    parent: dict[str, str] = field(default_factory=dict)


def _floats(path: Path, ln: int, toks: list[str], n: int, what: str) -> np.ndarray:
    if len(toks) < n:
        raise MocapError(f"{what} needs {n} numbers, got {len(toks)}", path, line=ln, field=what)
    return np.array([parse_float(t, path, ln, what) for t in toks[:n]])


def parse_asf(path: str | Path) -> AsfSkeleton:
    """Parse an ASF file.

    Raises:
        MocapError: malformed file (names the file, line and field).
    """
    path = Path(path)
    lines = read_lines(path)
    sk = AsfSkeleton(path=path)
    section = None
    bone: AsfBone | None = None
    in_hier = False
    hier_lines: list[tuple[int, list[str]]] = []
    seen_sections = set()
    for i, raw in enumerate(lines):
        ln = i + 1
        s = raw.split("#", 1)[0].strip()
        if not s:
            continue
        toks = s.split()
        key = toks[0].lower()
        if key.startswith(":"):
            section = key
            seen_sections.add(section)
            if bone is not None:
                raise MocapError(f"bone {bone.name!r} has no 'end'", path, line=bone.line)
            continue
        if section == ":units":
            _asf_units_line(sk, path, ln, key, toks)
        elif section == ":root":
            _asf_root_line(sk, path, ln, key, toks)
        elif section == ":bonedata":
            bone = _asf_bonedata_line(sk, bone, path, ln, key, toks, s)
        elif section == ":hierarchy":
            if key == "begin":
                in_hier = True
            elif key == "end":
                in_hier = False
            elif in_hier:
                hier_lines.append((ln, toks))
    if bone is not None:
        raise MocapError(f"bone {bone.name!r} has no 'end'", path, line=bone.line)
    if ":bonedata" not in seen_sections:
        raise MocapError("no ':bonedata' section (not an ASF file?)", path, line=1)
    if ":hierarchy" not in seen_sections:
        raise MocapError("no ':hierarchy' section", path, line=len(lines))
    _asf_link_hierarchy(sk, path, hier_lines)
    sk.order = _asf_depth_first_order(sk, path)
    return sk


def _asf_units_line(sk: AsfSkeleton, path: Path, ln: int, key: str, toks: list[str]) -> None:
    """Apply one ``:units`` line (``length``, ``angle``; other keys are ignored) to ``sk``."""
    if key == "length" and len(toks) > 1:
        sk.length_unit = parse_float(toks[1], path, ln, "length")
        if sk.length_unit <= 0:
            raise MocapError("':units length' must be positive", path, line=ln, field="length")
    elif key == "angle" and len(toks) > 1:
        a = toks[1].lower()
        if a not in ("deg", "rad"):
            raise MocapError(
                f"angle unit {toks[1]!r} (expected deg or rad)", path, line=ln, field="angle"
            )
        sk.angle_deg = a == "deg"


def _asf_root_line(sk: AsfSkeleton, path: Path, ln: int, key: str, toks: list[str]) -> None:
    """Apply one ``:root`` line (``order``, ``axis``, ``position``, ``orientation``) to ``sk``."""
    if key == "order":
        order = [t.upper() for t in toks[1:]]
        okset = {"TX", "TY", "TZ", "RX", "RY", "RZ"}
        badt = [t for t in order if t not in okset]
        if badt or len(set(order)) != len(order):
            raise MocapError(f"bad ':root order' entries {toks[1:]}", path, line=ln, field="order")
        sk.root_order = order
    elif key == "axis":
        if len(toks) < 2 or sorted(toks[1].upper()) != ["X", "Y", "Z"]:
            raise MocapError("':root axis' must be a permutation of XYZ", path, line=ln, field="axis")
        sk.root_axis_order = toks[1].upper()
    elif key == "position":
        sk.root_position = _floats(path, ln, toks[1:], 3, "position")
    elif key == "orientation":
        sk.root_orientation = _floats(path, ln, toks[1:], 3, "orientation")


def _asf_bonedata_line(
    sk: AsfSkeleton, bone: AsfBone | None, path: Path, ln: int, key: str, toks: list[str], s: str
) -> AsfBone | None:
    """Handle one ``:bonedata`` line; returns the bone block still open after it (None after ``end``)."""
    if key == "begin":
        if bone is not None:
            raise MocapError(f"'begin' inside bone {bone.name!r}", path, line=ln)
        return AsfBone(name="", line=ln)
    if bone is None:
        raise MocapError(f"{toks[0]!r} outside a begin/end block", path, line=ln)
    if key == "end":
        _check_bone(path, bone)
        if bone.name in sk.bones or bone.name == "root":
            raise MocapError(f"duplicate bone name {bone.name!r}", path, line=bone.line, field="name")
        sk.bones[bone.name] = bone
        return None
    _asf_bone_field(bone, path, ln, key, toks, s)
    return bone


def _asf_bone_field(bone: AsfBone, path: Path, ln: int, key: str, toks: list[str], s: str) -> None:
    """Apply one field line (``name``, ``direction``, ``length``, ``axis``, ``dof``, limits) to ``bone``."""
    if key == "name":
        if len(toks) < 2:
            raise MocapError("bone 'name' without a value", path, line=ln, field="name")
        bone.name = toks[1]
    elif key == "direction":
        d = _floats(path, ln, toks[1:], 3, "direction")
        nrm = np.linalg.norm(d)
        bone.direction = d / nrm if nrm > 0 else d
    elif key == "length":
        bone.length = float(_floats(path, ln, toks[1:], 1, "length")[0])
    elif key == "axis":
        bone.axis = _floats(path, ln, toks[1:], 3, "axis")
        order = toks[4].upper() if len(toks) > 4 else "XYZ"
        if sorted(order) != ["X", "Y", "Z"]:
            raise MocapError(
                f"axis order {order!r} is not a permutation of XYZ", path, line=ln, field="axis"
            )
        bone.axis_order = order
    elif key == "dof":
        dofs = [t.lower() for t in toks[1:]]
        for d in dofs:
            if d not in _ROT_DOFS:
                raise MocapError(
                    f"unsupported dof {d!r} for bone {bone.name or '?'} (rx, ry, rz are supported)",
                    path,
                    line=ln,
                    field="dof",
                )
        if len(set(dofs)) != len(dofs):
            raise MocapError(f"repeated dof in {toks[1:]}", path, line=ln, field="dof")
        bone.dof = dofs
    elif key == "limits" or key.startswith("("):
        nums = re.findall(r"[-+]?(?:inf|\d*\.?\d+(?:[eE][-+]?\d+)?)", s.lower())
        for a, b in zip(nums[0::2], nums[1::2], strict=False):
            bone.limits.append((float(a), float(b)))
    # id, bodymass, cofmass and unknown keys are ignored


def _asf_link_hierarchy(sk: AsfSkeleton, path: Path, hier_lines: list[tuple[int, list[str]]]) -> None:
    """Fill ``sk.parent``/``sk.children`` from the ``:hierarchy`` lines; every bone needs a parent."""
    for ln, toks in hier_lines:
        par = toks[0]
        if par != "root" and par not in sk.bones:
            raise MocapError(f"hierarchy names unknown bone {par!r}", path, line=ln, field=par)
        for ch in toks[1:]:
            if ch not in sk.bones:
                raise MocapError(f"hierarchy names unknown bone {ch!r}", path, line=ln, field=ch)
            if ch in sk.parent:
                raise MocapError(f"bone {ch!r} has two parents in ':hierarchy'", path, line=ln, field=ch)
            sk.parent[ch] = par
            sk.children.setdefault(par, []).append(ch)
    orphans = [b for b in sk.bones if b not in sk.parent]
    if orphans:
        raise MocapError(f"bones missing from ':hierarchy': {', '.join(orphans)}", path, field=orphans[0])


def _asf_depth_first_order(sk: AsfSkeleton, path: Path) -> list[str]:
    """``"root"`` and every bone, parents before children (depth first); refuses cycles."""
    order = []
    stack = ["root"]
    while stack:
        b = stack.pop()
        order.append(b)
        stack.extend(reversed(sk.children.get(b, [])))
    if len(order) != len(sk.bones) + 1:
        lost = [b for b in sk.bones if b not in set(order)]
        raise MocapError(f"':hierarchy' has a cycle or unreachable bones: {', '.join(lost)}", path)
    return order


def _check_bone(path: Path, bone: AsfBone) -> None:
    if not bone.name:
        raise MocapError("bone block without 'name'", path, line=bone.line, field="name")
    for fld in ("direction", "length", "axis"):
        if getattr(bone, fld) is None:
            raise MocapError(f"bone {bone.name!r} has no {fld!r}", path, line=bone.line, field=fld)


def _axis_matrix(angles: np.ndarray, order: str, deg: bool) -> np.ndarray:
    a = np.deg2rad(angles) if deg else np.asarray(angles, float)
    vals = dict(zip("XYZ", a, strict=True))
    # first listed applied first -> matrix product in reversed order
    rev = order[::-1]
    return euler_product(np.array([vals[ax] for ax in rev]), rev)
