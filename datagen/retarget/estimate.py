"""An estimate's 3D joints as a motion to retarget (bpy-free): missing canonical joints filled in, rotations."""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from datagen import mocap
from datagen.core.geometry import unit_or_none
from datagen.mocap.skeleton import SourceMapping, Term
from datagen.retarget.transfer import rotation_between

#: Canonical joints an estimate must have (directly or through its joint set) to drive a body.
REQUIRED_JOINTS = ("head", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist",
                   "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle")
#: Fraction along ankle -> toe tip used for a rig's toe base when its rig has no toe bone (Quaternius).
RIG_TOE_FRACTION = 0.7
_EPS = 1e-6


class EstimateRetargetError(ValueError):
    """The estimate cannot drive a body (joints missing, unknown joint names); the message says which."""


# =========================================================================== joint names


def canonical_names_of(names: Sequence[str]) -> dict[str, str]:
    """Estimate joint name -> canonical joint name, for the joints that are one canonical joint.

    Canonical names map to themselves; other names through the first target set
    (``datagen/mocap/skeletons``, e.g. ``humaneva15``, ``xr_egopose16``) that has them all. Joints defined as a
    mean of canonical joints are left out. Raises EstimateRetargetError for names no set knows.
    """
    canon = set(mocap.canonical_joints())
    if all(n in canon for n in names):
        return {n: n for n in names}
    for set_name in mocap.list_mappings("target"):
        target = mocap.load_target(set_name)
        if all(n in target.joint_names for n in names):
            out = {}
            for n in names:
                terms = target.terms[target.joint_names.index(n)]
                if len(terms) == 1:
                    out[n] = terms[0].name
            return out
    unknown = [n for n in names if n not in canon]
    raise EstimateRetargetError(f"joint names {unknown} are neither canonical nor of one target joint set "
                                f"({', '.join(mocap.list_mappings('target'))})")


# =========================================================================== filling (numpy)


def _unit(v: np.ndarray) -> np.ndarray | None:
    return unit_or_none(v, _EPS)


def kabsch(rest: np.ndarray, posed: np.ndarray) -> np.ndarray | None:
    """The rotation R (3x3) minimising sum |R rest_i - posed_i|^2 over vectors (N, 3); None when the rest
    vectors do not span a plane (collinear or zero)."""
    rest, posed = np.asarray(rest, float), np.asarray(posed, float)
    if len(rest) < 2 or np.linalg.matrix_rank(rest, tol=1e-4 * max(1e-9, float(np.abs(rest).max()))) < 2:
        return None
    U, _, Vt = np.linalg.svd(posed.T @ rest)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    return U @ D @ Vt


def _chain_fraction(template: Mapping[str, np.ndarray], chain: Sequence[str], upto: str) -> float:
    """Rest length of ``chain`` from its start to ``upto`` over its whole rest length (0..1)."""
    lengths = [float(np.linalg.norm(template[b] - template[a])) for a, b in itertools.pairwise(chain)]
    total = sum(lengths)
    if total < _EPS:
        return 0.0
    return sum(lengths[:list(chain).index(upto)]) / total


def fill_canonical(known: Mapping[str, np.ndarray], template: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """All canonical joints from the ``known`` ones (name -> (3,) world, metres) by the module's rules.

    ``template``: every canonical joint of the body's rest skeleton (world, metres), the source of the
    lengths and fractions used. Raises EstimateRetargetError naming the required joints that are missing.
    """
    missing = [j for j in REQUIRED_JOINTS if j not in known]
    if missing:
        raise EstimateRetargetError(f"the estimate lacks {', '.join(missing)}: a body needs at least "
                                    f"{', '.join(REQUIRED_JOINTS)}")
    T = {k: np.asarray(v, float) for k, v in template.items()}
    P = {k: np.asarray(v, float) for k, v in known.items()}

    def rest_len(a: str, b: str) -> float:
        return float(np.linalg.norm(T[b] - T[a]))

    if "pelvis" not in P:
        P["pelvis"] = 0.5 * (P["l_hip"] + P["r_hip"])
    if "spine_upper" not in P:
        if "neck" in P:
            chain = ["pelvis", "spine_lower", "spine_mid", "spine_upper", "neck"]
            P["spine_upper"] = P["pelvis"] + _chain_fraction(T, chain, "spine_upper") * (P["neck"] - P["pelvis"])
        else:
            P["spine_upper"] = 0.5 * (P["l_shoulder"] + P["r_shoulder"])
    chain = ["pelvis", "spine_lower", "spine_mid", "spine_upper"]
    for j in ("spine_lower", "spine_mid"):
        if j not in P:
            P[j] = P["pelvis"] + _chain_fraction(T, chain, j) * (P["spine_upper"] - P["pelvis"])
    if "neck" not in P:
        P["neck"] = P["spine_upper"] + _chain_fraction(T, ["spine_upper", "neck", "head"], "neck") * (
            P["head"] - P["spine_upper"])
    if "head_top" not in P:
        d = _unit(P["head"] - P["neck"])
        if d is None:
            d = _unit(P["head"] - P["spine_upper"])
        P["head_top"] = P["head"] + rest_len("head", "head_top") * (d if d is not None else np.array([0, 0, 1.0]))
    for s in "lr":
        if f"{s}_clavicle" not in P:
            t = _chain_fraction(T, ["spine_upper", f"{s}_clavicle", f"{s}_shoulder"], f"{s}_clavicle")
            P[f"{s}_clavicle"] = P["spine_upper"] + t * (P[f"{s}_shoulder"] - P["spine_upper"])
        if f"{s}_hand_tip" not in P:
            d = _unit(P[f"{s}_wrist"] - P[f"{s}_elbow"])
            P[f"{s}_hand_tip"] = P[f"{s}_wrist"] + rest_len(f"{s}_wrist", f"{s}_hand_tip") * (
                d if d is not None else np.zeros(3))
    # the pelvis rotation (rest -> posed), for the feet
    keys = ["l_hip", "r_hip", "spine_upper"]
    R_pelvis = kabsch(np.array([T[k] - T["pelvis"] for k in keys]), np.array([P[k] - P["pelvis"] for k in keys]))
    R_pelvis = np.eye(3) if R_pelvis is None else R_pelvis
    for s in "lr":
        ankle, knee = f"{s}_ankle", f"{s}_knee"
        shin_rest = R_pelvis @ (T[ankle] - T[knee])
        shin_now = P[ankle] - P[knee]
        ok = np.linalg.norm(shin_rest) > _EPS and np.linalg.norm(shin_now) > _EPS
        R_foot = (rotation_between(shin_rest, shin_now) if ok else np.eye(3)) @ R_pelvis
        if f"{s}_toe" not in P:
            P[f"{s}_toe"] = P[ankle] + R_foot @ (T[f"{s}_toe"] - T[ankle])
            if f"{s}_toe_tip" not in P:
                P[f"{s}_toe_tip"] = P[ankle] + R_foot @ (T[f"{s}_toe_tip"] - T[ankle])
        if f"{s}_toe_tip" not in P:
            d = _unit(P[f"{s}_toe"] - P[ankle])
            P[f"{s}_toe_tip"] = P[f"{s}_toe"] + rest_len(f"{s}_toe", f"{s}_toe_tip") * (
                d if d is not None else np.zeros(3))
    return {n: P[n] for n in mocap.canonical_joints()}


# =========================================================================== one-pose Motion (numpy)


def _rotations(P: np.ndarray, rest: np.ndarray, parents: Sequence[int]) -> np.ndarray:
    """World rotations (J, 3, 3) relative to rest that carry ``rest`` (J, 3) into ``P`` (J, 3); see step 3."""
    J = len(parents)
    children = [[c for c in range(J) if parents[c] == j] for j in range(J)]
    G = np.zeros((J, 3, 3))
    for j in range(J):
        Gp = G[parents[j]] if parents[j] >= 0 else np.eye(3)
        kids = children[j]
        R = None
        for group in (kids, kids + [g for c in kids for g in children[c]]):
            if len(group) >= 2:
                R = kabsch(rest[group] - rest[j], P[group] - P[j])
                if R is not None:
                    break
        if R is None:
            R = Gp
            for c in kids:  # a minimal swing from the parent's rotation along the first usable child
                r, v = Gp @ (rest[c] - rest[j]), P[c] - P[j]
                if np.linalg.norm(r) > _EPS and np.linalg.norm(v) > _EPS:
                    R = rotation_between(r, v) @ Gp
                    break
        G[j] = R
    return G


def pose_motion(names: Sequence[str], posed: np.ndarray, rest: np.ndarray, parents: Sequence[int],
                frames: int = 2, fps: float = 30.0, source: str = "estimate") -> mocap.Motion:
    """A Motion of ``frames`` identical frames over the skeleton (names, parents) at rest ``rest`` (J, 3)
    whose forward kinematics give exactly ``posed`` (J, 3) (world, metres); rotations as in step 3."""
    posed, rest = np.asarray(posed, float), np.asarray(rest, float)
    parents = [int(p) for p in parents]
    J = len(names)
    G = _rotations(posed, rest, parents)
    L = np.zeros((J, 3, 3))
    Tr = np.zeros((J, 3))
    offsets = np.zeros((J, 3))
    for j, p in enumerate(parents):
        if p < 0:
            L[j], Tr[j], offsets[j] = G[j], posed[j], rest[j]
        else:
            L[j] = G[p].T @ G[j]
            Tr[j] = G[p].T @ (posed[j] - posed[p])
            offsets[j] = rest[j] - rest[p]
    return mocap.Motion(joint_names=list(names), parents=np.array(parents), offsets=offsets,
                        local_rotations=np.repeat(L[None], frames, axis=0),
                        translations=np.repeat(Tr[None], frames, axis=0), fps=fps, source=source, scale=1.0,
                        format="estimate")


def identity_mapping(names: Sequence[str]) -> SourceMapping:
    """The source mapping that reads each canonical joint from the motion joint of the same name."""
    return SourceMapping(name="canonical_identity", path=Path("<canonical identity>"),
                         description="each canonical joint is the motion joint of the same name",
                         joints={n: [Term(1.0, "joint", n)] for n in names}, skeleton=tuple(names))

__all__ = [
    "REQUIRED_JOINTS",
    "EstimateRetargetError",
    "canonical_names_of",
    "fill_canonical",
    "identity_mapping",
    "kabsch",
    "pose_motion",
]
