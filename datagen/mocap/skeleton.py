"""Skeleton mappings: source namings -> canonical joints -> estimator joint sets (numpy only).

Mappings are JSON data files (grammar in ``datagen/mocap/skeletons/README.md``):

* ``canonical.json`` (kind ``"canonical"``): the canonical joint list, with
  parents and which joints are virtual. Always the built-in file.
* kind ``"source"``: how to compute every canonical joint from one source
  naming (``cmu_bvh_mb.json``, ``cmu_asf.json``, ...).
* kind ``"target"``: an estimator's joint set computed from canonical joints
  (``xr_egopose16.json``, ``humaneva15.json``).

Search path for mapping files, first hit wins: directories passed as
``dirs=``, then the directories in the environment variable
``POSESYNTH_SKELETON_DIR`` (``os.pathsep``-separated), then the built-in
``datagen/mocap/skeletons``. A user adds a naming by dropping a JSON file into one
of them; no code changes.

All positions are metres in the WORLD frame (Z up), as returned by
:meth:`datagen.mocap.motion.Motion.positions`.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from datagen.core.files import load_json
from datagen.core.paths import search_path
from datagen.mocap.errors import SkeletonError
from datagen.mocap.motion import Motion
from datagen.mocap.rotations import Y_UP_TO_Z_UP

#: Environment variable naming extra mapping directories (os.pathsep-separated).
SKELETON_DIR_ENV = "POSESYNTH_SKELETON_DIR"

#: The built-in mapping directory.
BUILTIN_DIR = Path(__file__).resolve().parent / "skeletons"

DirsArg = str | Path | Sequence[str | Path] | None


@dataclass(frozen=True)
class Term:
    """One weighted point of a joint spec.

    ``kind`` is ``"joint"`` or ``"end_site"``; ``offset`` (file units, file
    axes, in the joint's rest frame) is added after rotating it with the joint.
    """

    weight: float
    kind: str
    name: str
    offset: tuple[float, float, float] | None = None


def skeleton_dirs(dirs: DirsArg = None) -> list[Path]:
    """The mapping search path: ``dirs``, then ``$POSESYNTH_SKELETON_DIR``, then the built-in folder."""
    return search_path(dirs, SKELETON_DIR_ENV, BUILTIN_DIR)


def _read_json(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise SkeletonError("mapping file not found", path)

    def fail(kind: str, _path: Path, exc: Exception) -> None:
        if isinstance(exc, json.JSONDecodeError):
            raise SkeletonError(f"invalid JSON: {exc.msg} (column {exc.colno})", path, line=exc.lineno) from None
        if isinstance(exc, UnicodeDecodeError):
            raise SkeletonError("not UTF-8 text", path) from None

    data = load_json(path, fail)
    if not isinstance(data, dict):
        raise SkeletonError("top level must be a JSON object", path, line=1)
    return data


def _find(name_or_path: str | Path, dirs: DirsArg) -> Path:
    s = str(name_or_path)
    p = Path(s).expanduser()
    if s.endswith(".json") or os.sep in s or (os.altsep and os.altsep in s):
        if p.is_file():
            return p
        raise SkeletonError("mapping file not found", p)
    for d in skeleton_dirs(dirs):
        cand = d / f"{s}.json"
        if cand.is_file():
            return cand
    avail = ", ".join(list_mappings(dirs=dirs)) or "none"
    raise SkeletonError(
        f"no skeleton mapping named {s!r} in {', '.join(str(d) for d in skeleton_dirs(dirs))} "
        f"(available: {avail})",
        s,
    )


def _mapping_files(dirs: DirsArg) -> dict[str, Path]:
    """Mapping name -> file, in search-path order (first directory first); earlier files shadow later ones."""
    names: dict[str, Path] = {}
    for d in skeleton_dirs(dirs):
        if not d.is_dir():
            continue
        for p in sorted(d.glob("*.json")):
            names.setdefault(p.stem, p)
    return names


def _kind_of(path: Path) -> str | None:
    try:
        k = _read_json(path).get("kind")
    except SkeletonError:
        return None
    return k if isinstance(k, str) else None


def list_mappings(kind: str | None = None, dirs: DirsArg = None) -> list[str]:
    """Sorted names of the mapping files on the search path (optionally only one ``kind``).

    Files that cannot be parsed are listed too when ``kind`` is None; with a
    ``kind`` they are skipped (loading them by name reports the error).
    """
    files = _mapping_files(dirs)
    if kind is None:
        return sorted(files)
    return sorted(n for n, p in files.items() if _kind_of(p) == kind)


# ----------------------------------------------------------------- specs
_SPEC_KEYS = {"joint", "end_site", "mean", "offset"}


def _parse_spec(spec: Any, path: Path, fld: str, allow: set[str]) -> list[Term]:
    """Compile a joint spec into weighted terms (see the README grammar)."""
    if isinstance(spec, str):
        if not spec:
            raise SkeletonError("empty joint name", path, field=fld)
        return [Term(1.0, "joint", spec)]
    if not isinstance(spec, dict):
        raise SkeletonError(f"spec must be a string or an object, got {json.dumps(spec)}", path, field=fld)
    keys = set(spec)
    bad = keys - _SPEC_KEYS
    if bad:
        raise SkeletonError(
            f"unknown key(s) {sorted(bad)} (allowed: {sorted(_SPEC_KEYS & allow)})", path, field=fld
        )
    if keys - allow:
        raise SkeletonError(f"key(s) {sorted(keys - allow)} are not allowed here", path, field=fld)
    main = keys & {"joint", "end_site", "mean"}
    if len(main) != 1:
        raise SkeletonError("spec needs exactly one of 'joint', 'end_site', 'mean'", path, field=fld)
    if "mean" in spec:
        if "offset" in spec:
            raise SkeletonError("'offset' cannot be combined with 'mean'", path, field=fld)
        items = spec["mean"]
        if not isinstance(items, list) or not items:
            raise SkeletonError("'mean' needs a non-empty list", path, field=fld)
        terms: list[Term] = []
        for it in items:
            for t in _parse_spec(it, path, fld, allow):
                terms.append(Term(t.weight / len(items), t.kind, t.name, t.offset))
        return terms
    kind = "joint" if "joint" in spec else "end_site"
    name = spec[kind]
    if not isinstance(name, str) or not name:
        raise SkeletonError(f"'{kind}' must be a joint name", path, field=fld)
    off = spec.get("offset")
    if off is not None:
        if (
            not isinstance(off, list)
            or len(off) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in off)
        ):
            raise SkeletonError("'offset' must be a list of 3 numbers", path, field=fld)
        off = tuple(float(v) for v in off)
    return [Term(1.0, kind, name, off)]


# ------------------------------------------------------------- canonical
@dataclass(frozen=True)
class Canonical:
    """The canonical joint set: names, parent indices (-1 root), virtual flags, descriptions."""

    names: list[str]
    parents: list[int]
    virtual: list[bool]
    descriptions: list[str]


_CANON: Canonical | None = None


def _canonical() -> Canonical:
    global _CANON
    if _CANON is None:
        path = BUILTIN_DIR / "canonical.json"
        data = _read_json(path)
        joints = data.get("joints")
        if data.get("kind") != "canonical" or not isinstance(joints, list):
            raise SkeletonError("canonical.json needs kind 'canonical' and a 'joints' list", path)
        names = [j["name"] for j in joints]
        idx = {n: i for i, n in enumerate(names)}
        parents = [-1 if j.get("parent") is None else idx[j["parent"]] for j in joints]
        _CANON = Canonical(
            names=names,
            parents=parents,
            virtual=[bool(j.get("virtual", False)) for j in joints],
            descriptions=[str(j.get("description", "")) for j in joints],
        )
    return _CANON


def canonical_joints() -> list[str]:
    """The canonical joint names, in label order."""
    return list(_canonical().names)


def canonical_parents() -> list[int]:
    """Parent index of each canonical joint (-1 for the root ``pelvis``)."""
    return list(_canonical().parents)


# ---------------------------------------------------------------- source
@dataclass(frozen=True)
class SourceMapping:
    """A source naming -> canonical joints mapping (kind ``"source"``)."""

    name: str
    path: Path
    description: str
    joints: dict[str, list[Term]]
    skeleton: tuple[str, ...] | None = None
    raw: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def canonical_names(self) -> list[str]:
        """Canonical joint names in label order."""
        return list(self.joints)

    def referenced(self) -> tuple[set[str], set[str]]:
        """``(joint names, end-site joint names)`` this mapping reads."""
        js = {t.name for ts in self.joints.values() for t in ts if t.kind == "joint"}
        es = {t.name for ts in self.joints.values() for t in ts if t.kind == "end_site"}
        return js, es

    def missing(self, motion: Motion) -> tuple[list[str], list[str]]:
        """Joints, and joints-with-end-site, that the mapping needs but ``motion`` lacks."""
        js, es = self.referenced()
        have = set(motion.joint_names)
        have_end = {motion.joint_names[p] for p in motion.end_site_parents}
        return sorted(js - have), sorted(es - have_end)

    def fits(self, motion: Motion) -> bool:
        """True when every joint/end site the mapping reads exists in ``motion``."""
        mj, me = self.missing(motion)
        return not mj and not me

    def score(self, motion: Motion) -> float:
        """Name overlap with ``motion`` (Jaccard of the declared skeleton, or of the referenced joints)."""
        have = set(motion.joint_names)
        ref = set(self.skeleton) if self.skeleton else self.referenced()[0]
        union = have | ref
        return len(have & ref) / len(union) if union else 0.0

    def apply(self, motion: Motion) -> tuple[list[str], np.ndarray]:
        """Canonical positions ``(F, K, 3)`` (metres, world Z up) for ``motion``.

        Raises:
            SkeletonError: listing every joint/end site the motion lacks.
        """
        mj, me = self.missing(motion)
        if mj or me:
            parts = []
            if mj:
                parts.append(f"joints missing from the motion: {', '.join(mj)}")
            if me:
                parts.append(f"joints without an end site in the motion: {', '.join(me)}")
            raise SkeletonError(
                f"mapping {self.name!r} does not fit {motion.source or 'the motion'}: " + "; ".join(parts),
                self.path,
            )
        P = motion.positions()
        E = motion.end_site_positions()
        G = None
        jidx = {n: i for i, n in enumerate(motion.joint_names)}
        eidx = {motion.joint_names[p]: k for k, p in reversed(list(enumerate(motion.end_site_parents)))}
        out = np.zeros((motion.num_frames, len(self.joints), 3))
        for c, terms in enumerate(self.joints.values()):
            for t in terms:
                j = jidx[t.name]
                pt = P[:, j] if t.kind == "joint" else E[:, eidx[t.name]]
                if t.offset is not None:
                    if G is None:
                        G = motion.global_rotations()
                    off = Y_UP_TO_Z_UP @ np.asarray(t.offset) * motion.scale
                    pt = pt + G[:, j] @ off
                out[:, c] += t.weight * pt
        return self.canonical_names, out


def _load_source(path: Path, data: dict[str, Any], dirs: DirsArg, chain: tuple[Path, ...]) -> SourceMapping:
    canon = _canonical()
    name = str(data.get("name") or path.stem)
    joints_raw: dict[str, Any] = {}
    skeleton = data.get("skeleton")
    base = data.get("extends")
    if base is not None:
        bpath = _find(base, dirs)
        if bpath.resolve() in {c.resolve() for c in chain}:
            raise SkeletonError(f"'extends' cycle through {bpath}", path, field="extends")
        bdata = _read_json(bpath)
        if bdata.get("kind") != "source":
            raise SkeletonError(
                f"'extends' names {base!r}, which is not a source mapping", path, field="extends"
            )
        parent = _load_source(bpath, bdata, dirs, (*chain, path))
        joints_raw.update(parent.raw.get("_resolved_joints", {}))
        if skeleton is None and parent.skeleton is not None:
            skeleton = list(parent.skeleton)
    own = data.get("joints", {})
    if not isinstance(own, dict):
        raise SkeletonError("'joints' must be an object {canonical name: spec}", path, field="joints")
    joints_raw.update(own)
    unknown = [k for k in joints_raw if k not in canon.names]
    unmapped = [k for k in canon.names if k not in joints_raw]
    problems = []
    if unmapped:
        problems.append(f"leaves canonical joints unmapped: {', '.join(unmapped)}")
    if unknown:
        problems.append(f"names joints that are not canonical: {', '.join(unknown)}")
    if problems:
        raise SkeletonError(f"mapping {name!r} " + "; ".join(problems), path, field="joints")
    joints = {k: _parse_spec(joints_raw[k], path, k, _SPEC_KEYS) for k in canon.names}
    bad_skel = skeleton is not None and (
        not isinstance(skeleton, list) or not all(isinstance(s, str) for s in skeleton)
    )
    if bad_skel:
        raise SkeletonError("'skeleton' must be a list of joint names", path, field="skeleton")
    raw = dict(data)
    raw["_resolved_joints"] = joints_raw
    return SourceMapping(
        name=name,
        path=path,
        description=str(data.get("description", "")),
        joints=joints,
        skeleton=None if skeleton is None else tuple(skeleton),
        raw=raw,
    )


# ---------------------------------------------------------------- target
@dataclass(frozen=True)
class TargetSet:
    """An estimator joint set computed from canonical joints (kind ``"target"``)."""

    name: str
    path: Path
    description: str
    joint_names: list[str]
    parents: list[int]
    terms: list[list[Term]]

    def apply(
        self, canonical_positions: np.ndarray, canonical_names: Sequence[str] | None = None
    ) -> tuple[list[str], np.ndarray]:
        """Target positions ``(..., T, 3)`` from canonical positions ``(..., K, 3)`` (same units/frame)."""
        names = list(canonical_names) if canonical_names is not None else canonical_joints()
        x = np.asarray(canonical_positions, dtype=np.float64)
        if x.ndim < 2 or x.shape[-1] != 3 or x.shape[-2] != len(names):
            raise SkeletonError(
                f"canonical positions must have shape (..., {len(names)}, 3), got {x.shape}", self.path
            )
        idx = {n: i for i, n in enumerate(names)}
        missing = sorted({t.name for ts in self.terms for t in ts if t.name not in idx})
        if missing:
            raise SkeletonError(
                f"target {self.name!r} needs canonical joints that are not given: {', '.join(missing)}",
                self.path,
            )
        out = np.zeros((*x.shape[:-2], len(self.joint_names), 3))
        for k, ts in enumerate(self.terms):
            for t in ts:
                out[..., k, :] += t.weight * x[..., idx[t.name], :]
        return list(self.joint_names), out


def _load_target(path: Path, data: dict[str, Any]) -> TargetSet:
    canon = _canonical()
    name = str(data.get("name") or path.stem)
    joints = data.get("joints")
    if not isinstance(joints, list) or not joints:
        raise SkeletonError("'joints' must be a non-empty list of {name, from, parent}", path, field="joints")
    names, parents_raw, terms = [], [], []
    for k, j in enumerate(joints):
        if not isinstance(j, dict) or "name" not in j or "from" not in j:
            raise SkeletonError(f"entry {k} needs 'name' and 'from'", path, field=f"joints[{k}]")
        names.append(str(j["name"]))
        parents_raw.append(j.get("parent"))
        terms.append(_parse_spec(j["from"], path, str(j["name"]), {"joint", "mean"}))
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise SkeletonError(f"duplicate target joints: {', '.join(dup)}", path, field="joints")
    unknown = sorted({t.name for ts in terms for t in ts if t.name not in canon.names})
    if unknown:
        raise SkeletonError(
            f"target {name!r} names joints that are not canonical: {', '.join(unknown)}", path, field="joints"
        )
    idx = {n: i for i, n in enumerate(names)}
    bad_par = [str(p) for p in parents_raw if p is not None and p not in idx]
    if bad_par:
        raise SkeletonError(f"unknown parent(s): {', '.join(bad_par)}", path, field="parent")
    return TargetSet(
        name=name,
        path=path,
        description=str(data.get("description", "")),
        joint_names=names,
        parents=[-1 if p is None else idx[p] for p in parents_raw],
        terms=terms,
    )


# ------------------------------------------------------------ public API
def load_mapping(
    name_or_path: str | Path | SourceMapping | TargetSet, dirs: DirsArg = None
) -> SourceMapping | TargetSet:
    """Load a source mapping or target set by name (search path) or by file path.

    Raises:
        SkeletonError: file missing/invalid, or a source mapping that leaves
            canonical joints unmapped or names non-canonical ones (all listed).
    """
    if isinstance(name_or_path, (SourceMapping, TargetSet)):
        return name_or_path
    path = _find(name_or_path, dirs)
    data = _read_json(path)
    kind = data.get("kind")
    if kind == "source":
        return _load_source(path, data, dirs, ())
    if kind == "target":
        return _load_target(path, data)
    if kind == "canonical":
        raise SkeletonError("canonical.json is the canonical joint list, not a mapping", path, field="kind")
    raise SkeletonError(f"'kind' must be 'source' or 'target', got {kind!r}", path, field="kind")


def load_target(name_or_path: str | Path | TargetSet, dirs: DirsArg = None) -> TargetSet:
    """Load a target set (kind ``"target"``)."""
    m = load_mapping(name_or_path, dirs)
    if not isinstance(m, TargetSet):
        raise SkeletonError(f"{m.name!r} is a source mapping, not a target set", m.path, field="kind")
    return m


def _load_source_mapping(mapping: str | Path | SourceMapping, dirs: DirsArg) -> SourceMapping:
    m = load_mapping(mapping, dirs)
    if not isinstance(m, SourceMapping):
        raise SkeletonError(f"{m.name!r} is a target set, not a source mapping", m.path, field="kind")
    return m


def detect_mapping(motion: Motion, dirs: DirsArg = None) -> SourceMapping:
    """The source mapping that fits ``motion`` best, by joint names.

    Among the source mappings on the search path whose every referenced
    joint/end site exists in the motion, the one with the highest
    :meth:`SourceMapping.score` wins (first on the search path on a tie).

    Raises:
        SkeletonError: none fits; the message lists the closest mappings and
            the joints each one misses.
    """
    fits: list[tuple[float, int, SourceMapping]] = []
    misses: list[tuple[int, str, str]] = []
    sources = [n for n, p in _mapping_files(dirs).items() if _kind_of(p) == "source"]
    for order, name in enumerate(sources):
        m = _load_source_mapping(name, dirs)
        mj, me = m.missing(motion)
        if not mj and not me:
            fits.append((m.score(motion), -order, m))
        else:
            desc = ", ".join(mj + [f"{e} (end site)" for e in me])
            misses.append((len(mj) + len(me), m.name, desc))
    if fits:
        return max(fits, key=lambda t: (t[0], t[1]))[2]
    misses.sort()
    near = "; ".join(f"{n} lacks {d}" for _, n, d in misses[:3]) or "no source mappings found"
    raise SkeletonError(
        f"no skeleton mapping fits this motion ({motion.num_joints} joints: "
        f"{', '.join(motion.joint_names[:8])}{', ...' if motion.num_joints > 8 else ''}); closest: {near}. "
        f"Add a JSON mapping to {BUILTIN_DIR} or ${SKELETON_DIR_ENV}",
        motion.source or None,
    )


def to_canonical(
    motion: Motion, mapping: str | Path | SourceMapping | None = None, dirs: DirsArg = None
) -> tuple[list[str], np.ndarray]:
    """Canonical joint names and positions ``(F, K, 3)`` (metres, world Z up).

    Args:
        motion: the motion.
        mapping: mapping name, path or object; ``None`` auto-detects.
        dirs: extra mapping directories searched first.
    """
    m = detect_mapping(motion, dirs) if mapping is None else _load_source_mapping(mapping, dirs)
    return m.apply(motion)


def to_target(
    canonical_positions: np.ndarray,
    target: str | Path | TargetSet,
    canonical_names: Sequence[str] | None = None,
    dirs: DirsArg = None,
) -> tuple[list[str], np.ndarray]:
    """Target joint names and positions ``(..., T, 3)`` from canonical positions ``(..., K, 3)``."""
    return load_target(target, dirs).apply(canonical_positions, canonical_names)


_FEET = ("l_toe_tip", "r_toe_tip", "l_toe", "r_toe", "l_ankle", "r_ankle")


def standing_height(motion: Motion, mapping: SourceMapping | None) -> tuple[float, str]:
    """Standing height in metres and a sentence saying how it was measured.

    With a mapping: the 95th percentile over all frames of ``z(head_top) - min z(l/r
    toe_tip, toe, ankle)``, i.e. the clip's most upright poses (a median is too low for
    walks, where the head leans forward, and for cartwheels); without one, the 95th
    percentile over frames of the vertical extent of all joints and end sites.
    """
    how = "95th percentile over frames"
    if motion.num_frames == 0:
        motion, how = motion.rest_pose(), "rest pose"
    if mapping is not None:
        names, C = mapping.apply(motion)
        top = C[:, names.index("head_top"), 2]
        low = C[:, [names.index(n) for n in _FEET], 2].min(axis=1)
        how += f" of z(head_top) - min z(toes, ankles), mapping {mapping.name}"
        return float(np.percentile(top - low, 95)), how
    P = motion.positions(end_sites=True)
    ext = P[..., 2].max(axis=1) - P[..., 2].min(axis=1)
    how += " of the vertical extent of all joints and end sites (no mapping)"
    return float(np.percentile(ext, 95)), how
