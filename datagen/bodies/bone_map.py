"""Bone maps: which rig bone realises which canonical segment; the one BoneMap and its strict parser (bpy-free)."""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from datagen import mocap
from datagen.bodies.assets import asset_path
from datagen.bodies.landmarks import Landmark, parse_landmarks
from datagen.core.files import load_json

#: Custom property (on a body's armature object) with the body kind.
BODY_PROP = "posesynth_body"
#: Custom property (on a body's armature object) with the bone-map name.
BONE_MAP_PROP = "posesynth_bone_map"

#: Folder of the built-in bone maps.
BONE_MAP_DIR = Path(__file__).resolve().parent / "bone_maps"

#: Bone-map value of a bone that realises no canonical segment and keeps its rest pose relative to its parent.
FOLLOW_PARENT = "follow_parent"

_BONE_MAP_KEYS = {"kind", "name", "description", "body", "rig", "root", "rest_pose", "unrealised", "bones", "joints",
                  "detect", "landmarks"}
_DETECT_KEYS = {"strip", "required"}


class BoneMapError(ValueError):
    """A bone-map file is invalid; the message lists every problem found."""


# --------------------------------------------------------------------------- bone maps


class Segment(NamedTuple):
    """A canonical segment realised by a bone: the bone's head sits at ``head``, it points towards ``tail``."""

    head: str
    tail: str


#: A weighted bone end: (weight, ``"head"`` | ``"tail"``, bone name).
JointTerm = tuple[float, str, str]


@dataclass(frozen=True)
class BoneMap:
    """Which bone of a body rig realises which canonical segment (grammar: ``docs/bodies.md``).

    Attributes:
        name: the map's name (file name without ``.json`` unless the file says otherwise).
        path: the file it was read from.
        bones: every bone of the rig, in file order -> :class:`Segment`, or ``None`` for ``"follow_parent"``.
        root: the bone that receives the root (pelvis) translation.
        rest_pose: pose file (relative to the data directory) that brings the rest pose to a T-pose, or ``None``.
        unrealised: canonical joints that no bone end realises.
        joints: explicit canonical joint positions on the rig (``"joints"`` in the file): joint -> terms
            (weights sum to 1); see :meth:`joint_terms` for the derived ones.
        landmarks: face landmarks as mesh-vertex combinations (``"landmarks"``, optional;
            :mod:`datagen.bodies.landmarks`), COCO order; empty when the file has none.
        body, rig, description: free-form metadata.
        detect: ``None`` unless the file has a ``"detect"`` entry (then the map takes part in auto-detection
            of user rigs, :func:`datagen.bodies.user_rigs.detect_bone_map`).
        strip: regular expression removed (first match) from a rig's bone names before they are compared with
            the map's (``"detect": {"strip": "^mixamorig[0-9]*[:_]"}``); ``None``: names compared as they are.
        required: bones a rig must have for the map to fit (``"detect": {"required": [...]}``); default: every
            bone that realises a segment, the root and the bones named in ``joints``.
    """

    name: str
    path: Path
    bones: dict[str, Segment | None]
    root: str
    rest_pose: str | None = None
    unrealised: tuple[str, ...] = ()
    joints: dict[str, tuple[JointTerm, ...]] = field(default_factory=dict)
    landmarks: dict[str, Landmark] = field(default_factory=dict)
    body: str | None = None
    rig: str | None = None
    description: str = ""
    detect: bool = False
    strip: str | None = None
    required: tuple[str, ...] = ()

    @cached_property
    def mapped(self) -> dict[str, Segment]:
        """Bones that realise a segment (file order)."""
        return {b: s for b, s in self.bones.items() if s is not None}

    @cached_property
    def terms(self) -> dict[str, tuple[JointTerm, ...]]:
        """:meth:`joint_terms`, computed once."""
        return self.joint_terms()

    @property
    def follow_parent(self) -> list[str]:
        """Bones that keep their rest pose relative to their parent."""
        return [b for b, s in self.bones.items() if s is None]

    def bone_with_head(self, joint: str) -> str | None:
        """The first mapped bone whose head is canonical ``joint`` (``None`` if none)."""
        return next((b for b, s in self.mapped.items() if s.head == joint), None)

    def bone_with_tail(self, joint: str) -> str | None:
        """The mapped bone that points to canonical ``joint`` (at most one; ``None`` if none)."""
        return next((b for b, s in self.mapped.items() if s.tail == joint), None)

    def joint_terms(self) -> dict[str, tuple[JointTerm, ...]]:
        """Where each realised canonical joint is on the rig, canonical order.

        An explicit ``"joints"`` entry wins; otherwise the head of the first
        mapped bone whose head is the joint, else the tail of the bone that
        points to it.
        """
        out: dict[str, tuple[JointTerm, ...]] = {}
        for joint in mocap.canonical_joints():
            if joint in self.joints:
                out[joint] = self.joints[joint]
            elif (b := self.bone_with_head(joint)) is not None:
                out[joint] = ((1.0, "head", b),)
            elif (b := self.bone_with_tail(joint)) is not None:
                out[joint] = ((1.0, "tail", b),)
        return out

    def canonical_positions(self, heads: Mapping[str, Sequence[float]],
                            tails: Mapping[str, Sequence[float]]) -> dict[str, np.ndarray]:
        """Canonical joint positions from bone heads/tails (any frame, e.g. armature space, metres)."""
        return {j: sum(w * np.asarray(heads[b] if end == "head" else tails[b], dtype=np.float64)
                       for w, end, b in terms)
                for j, terms in self.joint_terms().items()}

    def positions(self, bone_names: Sequence[str], heads: np.ndarray,
                  tails: np.ndarray) -> tuple[list[str], np.ndarray]:
        """Canonical joint positions (..., K, 3), canonical order, from the heads/tails (..., B, 3) of the
        rig bones ``bone_names`` (B); the names of the K joints the map realises."""
        names = [c for c in mocap.canonical_joints() if c in self.terms]
        index = {b: i for i, b in enumerate(bone_names)}
        out = np.zeros((*heads.shape[:-2], len(names), 3))
        for k, c in enumerate(names):
            for w, end, bone in self.terms[c]:
                b = index[bone]
                out[..., k, :] += w * (heads[..., b, :] if end == "head" else tails[..., b, :])
        return names, out

    def check_bones(self, bone_names: Iterable[str], where: str = "") -> None:
        """Raise :class:`BoneMapError` unless the map lists exactly the bones ``bone_names`` (lists both ways).

        Bones named in ``joints`` must be rig bones too.
        """
        rig = list(bone_names)
        missing = [b for b in rig if b not in self.bones]
        extra = [b for b in self.bones if b not in set(rig)]
        extra += sorted({b for terms in self.joints.values() for _, _, b in terms} - set(rig) - set(extra))
        if missing or extra:
            parts = []
            if missing:
                parts.append(f"rig bones not in the bone map: {missing}")
            if extra:
                parts.append(f"bone-map bones not in the rig: {extra}")
            raise BoneMapError(f"{where}bone map {self.name!r} ({self.path}): {'; '.join(parts)}")

    def rest_pose_path(self, data_dir: str | Path | None = None) -> Path | None:
        """Absolute path of ``rest_pose`` in the data directory (``None`` when the rest pose is already a T-pose)."""
        return None if self.rest_pose is None else asset_path(self.rest_pose, data_dir)


def list_bone_maps() -> list[str]:
    """Names of the built-in bone maps."""
    return sorted(p.stem for p in BONE_MAP_DIR.glob("*.json"))


def _pairs_no_duplicates(dups: list[str]) -> Any:
    def hook(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k, v in pairs:
            if k in out:
                dups.append(k)
            out[k] = v
        return out
    return hook


def _canonical_ancestors() -> dict[str, set[str]]:
    names = mocap.canonical_joints()
    parents = mocap.canonical_parents()
    out: dict[str, set[str]] = {}
    for i, n in enumerate(names):
        anc, p = set(), parents[i]
        while p >= 0:
            anc.add(names[p])
            p = parents[p]
        out[n] = anc
    return out


def load_bone_map(name_or_path: str | Path) -> BoneMap:
    """Load and validate a bone map: a built-in name (``"makehuman_cmu_mb"``, ``"quaternius"``) or a JSON path.

    Raises :class:`BoneMapError` listing every problem: unknown canonical
    joint names, duplicate bones, two bones realising the same segment or
    pointing to the same joint, a segment whose tail is not below its head in
    the canonical tree, a bad root, canonical joints neither realised nor listed
    in ``"unrealised"``, malformed entries, and malformed ``"landmarks"`` (unknown names, bad vertex ids
    or weights; the vertex ids are checked against the built body's meshes when it is built).
    """
    path = _bone_map_path(name_or_path)
    data, errors = _read_bone_map_json(path)
    bones, bones_raw = _parse_bones(data.get("bones"), errors)
    mapped = {b: s for b, s in bones.items() if s is not None}
    _check_segments(mapped, errors)
    joints = _parse_joints(data.get("joints", {}), errors)
    root = data.get("root")
    _check_root(root, bones_raw, bones, errors)
    rest_pose = data.get("rest_pose")
    if rest_pose is not None and (not isinstance(rest_pose, str) or Path(rest_pose).is_absolute()
                                  or ".." in Path(rest_pose).parts):
        errors.append(f"'rest_pose' must be null or a path relative to the data directory, got {rest_pose!r}")
    unrealised_raw = _parse_unrealised(data.get("unrealised", []), mapped, joints, errors)
    detect, strip, required = _parse_detect(data.get("detect"), errors)
    landmarks = parse_landmarks(data.get("landmarks", {}), errors)
    if errors:
        raise BoneMapError(f"{path}: invalid bone map:\n  - " + "\n  - ".join(errors))
    return BoneMap(
        name=str(data.get("name") or path.stem), path=path, bones=bones, root=root, rest_pose=rest_pose,
        unrealised=tuple(unrealised_raw), joints=joints, landmarks=landmarks, body=data.get("body"),
        rig=data.get("rig"), description=str(data.get("description", "")), detect=detect, strip=strip,
        required=required or tuple(dict.fromkeys([root, *mapped, *(b for ts in joints.values() for _, _, b in ts)])),
    )


def _parse_detect(raw: Any, errors: list[str]) -> tuple[bool, str | None, tuple[str, ...]]:
    """The optional ``"detect"`` entry: (present, strip regex, required bones); problems go to ``errors``."""
    if raw is None:
        return False, None, ()
    if not isinstance(raw, dict) or set(raw) - _DETECT_KEYS:
        errors.append(f"'detect' must be an object with keys from {sorted(_DETECT_KEYS)}, got {raw!r}")
        return False, None, ()
    strip = raw.get("strip")
    if strip is not None:
        try:
            re.compile(strip)
        except (re.error, TypeError) as exc:
            errors.append(f"'detect'.'strip' must be a regular expression, got {strip!r} ({exc})")
            strip = None
    required = raw.get("required", [])
    if not isinstance(required, list) or not all(isinstance(b, str) for b in required):
        errors.append(f"'detect'.'required' must be a list of bone names, got {required!r}")
        required = []
    return True, strip, tuple(required)


def _bone_map_path(name_or_path: str | Path) -> Path:
    """The file of a bone map given by built-in name or path; :class:`BoneMapError` if there is none."""
    p = Path(name_or_path)
    if p.suffix == ".json" or p.is_file() or len(p.parts) > 1:
        path = p.expanduser()
    else:
        path = BONE_MAP_DIR / f"{name_or_path}.json"
        if not path.is_file():
            raise BoneMapError(f"unknown bone map {str(name_or_path)!r}: built-in ones are {list_bone_maps()}")
    if not path.is_file():
        raise BoneMapError(f"bone map file {path} not found")
    return path


def _read_bone_map_json(path: Path) -> tuple[dict[str, Any], list[str]]:
    """The bone-map file's JSON object and the errors found so far (duplicate keys, ``kind``, unknown keys)."""
    dups: list[str] = []

    def fail(kind: str, _path: Path, exc: Exception) -> None:
        if kind == "invalid":
            raise BoneMapError(f"{path}: not valid JSON ({exc})") from exc

    data = load_json(path, fail, object_pairs_hook=_pairs_no_duplicates(dups))
    errors: list[str] = []
    if dups:
        errors.append(f"duplicate keys (bones listed twice?): {sorted(set(dups))}")
    if not isinstance(data, dict):
        raise BoneMapError(f"{path}: expected a JSON object")
    if data.get("kind") != "bone_map":
        errors.append(f"'kind' must be \"bone_map\", got {data.get('kind')!r}")
    unknown_keys = sorted(set(data) - _BONE_MAP_KEYS)
    if unknown_keys:
        errors.append(f"unknown keys {unknown_keys} (allowed: {sorted(_BONE_MAP_KEYS)})")
    return data, errors


def _parse_bones(bones_raw: Any, errors: list[str]) -> tuple[dict[str, Segment | None], dict[str, Any]]:
    """The ``"bones"`` entry as bone -> :class:`Segment` (``None`` for follow_parent), and the raw object;
    problems are appended to ``errors``."""
    canonical = mocap.canonical_joints()
    canon_set = set(canonical)
    ancestors = _canonical_ancestors()
    bones: dict[str, Segment | None] = {}
    unknown_joints: list[str] = []
    if not isinstance(bones_raw, dict) or not bones_raw:
        errors.append("'bones' must be a non-empty object "
                      "{bone: {\"head\": joint, \"tail\": joint} | \"follow_parent\"}")
        bones_raw = {}
    for bone, spec in bones_raw.items():
        if spec == FOLLOW_PARENT:
            bones[bone] = None
            continue
        if not isinstance(spec, dict) or set(spec) != {"head", "tail"} or not all(
                isinstance(spec[k], str) for k in ("head", "tail")):
            errors.append(f"bone {bone!r}: expected {{\"head\": joint, \"tail\": joint}} or \"{FOLLOW_PARENT}\", "
                          f"got {spec!r}")
            continue
        seg = Segment(spec["head"], spec["tail"])
        bad = [j for j in (seg.head, seg.tail) if j not in canon_set]
        if bad:
            unknown_joints.extend(f"{bone}: {j}" for j in bad)
            continue
        if seg.head not in ancestors[seg.tail]:
            errors.append(f"bone {bone!r}: {seg.tail!r} is not below {seg.head!r} in the canonical tree")
        bones[bone] = seg
    if unknown_joints:
        errors.append(f"unknown canonical joint names: {unknown_joints} (canonical: {canonical})")
    return bones, bones_raw


def _check_segments(mapped: dict[str, Segment], errors: list[str]) -> None:
    """Append to ``errors`` the segments and the canonical joints that more than one bone realises."""
    by_segment: dict[tuple[str, str], list[str]] = {}
    by_tail: dict[str, list[str]] = {}
    for b, s in mapped.items():
        by_segment.setdefault((s.head, s.tail), []).append(b)
        by_tail.setdefault(s.tail, []).append(b)
    dup_seg = {f"{h}->{t}": bs for (h, t), bs in by_segment.items() if len(bs) > 1}
    if dup_seg:
        errors.append(f"segments realised by more than one bone: {dup_seg}")
    dup_tail = {t: bs for t, bs in by_tail.items() if len(bs) > 1 and f"{mapped[bs[0]].head}->{t}" not in dup_seg}
    if dup_tail:
        errors.append(f"canonical joints pointed to by more than one bone: {dup_tail}")


def _parse_joints(joints_raw: Any, errors: list[str]) -> dict[str, tuple[JointTerm, ...]]:
    """The explicit ``"joints"`` entry as joint -> terms with equal weights; problems are appended to ``errors``."""
    canon_set = set(mocap.canonical_joints())
    joints: dict[str, tuple[JointTerm, ...]] = {}
    if not isinstance(joints_raw, dict):
        errors.append("'joints' must be an object {canonical joint: {\"head\" | \"tail\": bone} | {\"mean\": [...]}}")
        joints_raw = {}
    for joint, spec in joints_raw.items():
        if joint not in canon_set:
            errors.append(f"'joints': unknown canonical joint name {joint!r}")
            continue
        terms_raw = spec.get("mean") if isinstance(spec, dict) and set(spec) == {"mean"} else [spec]
        terms: list[JointTerm] = []
        if not isinstance(terms_raw, list) or not terms_raw:
            terms_raw = [None]
        for t in terms_raw:
            if not (isinstance(t, dict) and len(t) == 1 and next(iter(t)) in ("head", "tail")
                    and isinstance(next(iter(t.values())), str)):
                errors.append(f"'joints' {joint!r}: expected {{\"head\": bone}}, {{\"tail\": bone}} or "
                              f"{{\"mean\": [those]}}, got {spec!r}")
                break
            end, bone = next(iter(t.items()))
            terms.append((0.0, end, bone))
        else:
            joints[joint] = tuple((1.0 / len(terms), end, bone) for _, end, bone in terms)
    return joints


def _check_root(root: Any, bones_raw: dict[str, Any], bones: dict[str, Segment | None], errors: list[str]) -> None:
    """Append to ``errors`` what is wrong with the ``"root"`` bone."""
    if not isinstance(root, str):
        errors.append("'root' must name the bone that receives the root translation")
    elif root not in bones_raw:
        errors.append(f"root bone {root!r} is not in 'bones'")
    elif root in bones and bones[root] is None:
        errors.append(f"root bone {root!r} must realise a segment, not follow its parent")


def _parse_unrealised(unrealised_raw: Any, mapped: dict[str, Segment], joints: dict[str, tuple[JointTerm, ...]],
                      errors: list[str]) -> list[str]:
    """The ``"unrealised"`` list, checked against the joints the bones and ``"joints"`` realise (problems are
    appended to ``errors``)."""
    canonical = mocap.canonical_joints()
    canon_set = set(canonical)
    if not isinstance(unrealised_raw, list) or not all(isinstance(j, str) for j in unrealised_raw):
        errors.append("'unrealised' must be a list of canonical joint names")
        unrealised_raw = []
    bad_unrealised = [j for j in unrealised_raw if j not in canon_set]
    if bad_unrealised:
        errors.append(f"unknown canonical joint names in 'unrealised': {bad_unrealised}")
    realised = {j for s in mapped.values() for j in (s.head, s.tail)} | set(joints)
    not_listed = [j for j in canonical if j not in realised and j not in unrealised_raw]
    wrongly_listed = [j for j in unrealised_raw if j in realised]
    if not_listed:
        errors.append(f"canonical joints realised by no bone and not listed in 'unrealised': {not_listed}")
    if wrongly_listed:
        errors.append(f"joints listed in 'unrealised' but realised by a bone: {wrongly_listed}")
    return unrealised_raw


def bone_map_name(obj: Any) -> Any:
    """The bone-map name of a body's armature object (anything with ``.get``): its
    :data:`BONE_MAP_PROP`, else its :data:`BODY_PROP` (a body kind names its bone map); None when neither."""
    return obj.get(BONE_MAP_PROP) or obj.get(BODY_PROP)


#: Custom property (on a body's armature object): JSON ``{joint: [[weight, "head" | "tail", bone], ...]}`` of the
#: canonical joints derived for the body (``datagen.bodies.derived_joints``), ``{}`` when none.
DERIVED_PROP = "posesynth_derived_joints"


def with_joints(bone_map: BoneMap, extra: Mapping[str, Sequence[Sequence[Any]]]) -> BoneMap:
    """``bone_map`` with the canonical joints ``extra`` (joint -> weighted bone ends) added to its ``joints``
    and taken off ``unrealised`` (how derived joints join a body's map)."""
    if not extra:
        return bone_map
    joints = dict(bone_map.joints)
    for joint, terms in extra.items():
        joints[joint] = tuple((float(w), str(end), str(bone)) for w, end, bone in terms)
    return replace(bone_map, joints=joints, unrealised=tuple(j for j in bone_map.unrealised if j not in extra))


def body_bone_map(obj: Any) -> BoneMap:
    """The bone map of a body's armature object (anything with ``.get``): the map named by
    :data:`BONE_MAP_PROP` (a built-in name or a file path) with the joints of :data:`DERIVED_PROP` added."""
    name = bone_map_name(obj)
    if not name:
        raise BoneMapError(f"{getattr(obj, 'name', obj)!r} has no {BONE_MAP_PROP!r} custom property")
    return with_joints(load_bone_map(str(name)), json.loads(obj.get(DERIVED_PROP) or "{}"))


def derived_joint_names(obj: Any) -> list[str]:
    """Canonical order names of the joints derived for a body's armature object ([] when none)."""
    derived = json.loads(obj.get(DERIVED_PROP) or "{}")
    return [j for j in mocap.canonical_joints() if j in derived]
