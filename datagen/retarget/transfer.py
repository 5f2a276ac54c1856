"""Retargeting maths (bpy-free): a Motion onto any body rig that has a bone map.

Frames: world = Blender world (metres, Z up). A rig is given by its rest pose in
*armature space* (``bone.matrix_local``: each bone's rest frame, its Y axis along
the bone) and its armature object's ``matrix_world`` (rotation + translation, no
scale). Rotations are 3x3 matrices acting on column vectors.

Method (``retarget``):

1. Both skeletons are expressed through the canonical joints (the source through
   its skeleton mapping, the rig through its bone map: each mapped bone realises
   one canonical segment, head joint -> tail joint).
2. A common rest pose: the rig's rest is turned about Z to face the way the
   source's rest faces (facing = cross(left hip - right hip, up)), then each
   mapped bone gets the minimal rotation ``R_b`` that takes the source's rest
   direction of its segment onto the rig's rest direction. This brings the two rest
   poses into correspondence bone by bone, whatever each rest is (CMU BVH rests
   have the legs 20 degrees apart, ASF rests differ, bodies are T- or A-posed).
3. Rotations are transferred in world space: a mapped bone's world frame at frame
   ``f`` is ``S_b(f) G_j(f) R_b^T T0_b`` with ``G_j`` the world rotation (relative to
   rest) of the source joint that drives the segment, ``T0_b`` the bone's facing-
   aligned rest frame and ``S_b(f)`` the minimal swing that makes the bone point
   exactly along the source segment (it is the identity when the source segment
   is one rigid source bone). Twist comes from the source joint. Unmapped bones
   (fingers, face, helpers) keep their rest rotation relative to their parent.
4. The root translation is the source pelvis trajectory scaled by the leg-length
   ratio (rig thigh + shin over source thigh + shin), so the rig's pelvis height is
   exactly ``ratio * source pelvis height`` (heights and strides scale together);
   horizontally, the root is then shifted by a smoothed foot-contact offset that keeps
   the rig's grounded toes on the scaled source toes (see ``_contact_offset``).
5. ``Retargeted.local_rotations`` are Blender pose-bone rotations (``matrix_basis``,
   relative to the rest pose and the parent) and ``root_location`` the root pose
   bone's ``location``: bake them as keyframes and the rig moves with no
   constraints left behind.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from datagen.bodies.bone_map import BoneMap
from datagen.mocap import Motion, SourceMapping, canonical_joints, detect_mapping, load_mapping
from datagen.mocap import canonical_parents as mocap_canonical_parents
from datagen.mocap.errors import MocapError
from datagen.retarget.rig import RetargetError, TargetRig

#: Canonical chains whose overall direction is kept exact (the trunk and the neck): after the
#: per-bone transfer, the chain's bones turn together about its first joint so that the rig's
#: chain points where the source's does, whatever the two spines' proportions are.
CHAINS: tuple[tuple[str, str], ...] = (("pelvis", "spine_upper"), ("spine_upper", "head"))

_MIN_SEGMENT_M = 1e-3  # shorter source segments have no direction: no swing, no rest alignment


# ----------------------------------------------------------------------------------------------- rotations


def _normalize(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def rotation_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Minimal rotations (..., 3, 3) taking unit vectors ``u`` onto unit vectors ``v`` (..., 3).

    Antiparallel pairs turn by 180 degrees about an axis perpendicular to ``u``.
    """
    u = _normalize(np.asarray(u, dtype=np.float64))
    v = _normalize(np.asarray(v, dtype=np.float64))
    u, v = np.broadcast_arrays(u, v)
    axis = np.cross(u, v)
    s = np.linalg.norm(axis, axis=-1)
    c = np.sum(u * v, axis=-1)
    # a perpendicular axis for the (anti)parallel case
    helper = np.where(np.abs(u[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    perp = _normalize(np.cross(u, helper))
    k = np.where((s > 1e-9)[..., None], axis / np.maximum(s, 1e-12)[..., None], perp)
    angle = np.arctan2(s, c)
    K = np.zeros((*k.shape[:-1], 3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = k[..., 2], -k[..., 1], k[..., 0]
    sa, ca = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + sa * K + (1 - ca) * (K @ K)


def _yaw(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def matrices_to_quaternions(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (F, B, 3, 3) -> quaternions (F, B, 4) as (w, x, y, z), sign-continuous over F."""
    from scipy.spatial.transform import Rotation

    shape = R.shape[:-2]
    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat().reshape(*shape, 4)
    q = q[..., [3, 0, 1, 2]]
    if q.ndim >= 3:  # keep each bone's quaternion track on one hemisphere (no flips between frames)
        for f in range(1, q.shape[0]):
            flip = np.sum(q[f] * q[f - 1], axis=-1) < 0
            q[f, flip] *= -1
    return q


# ----------------------------------------------------------------------------------------------- result


@dataclass
class Retargeted:
    """A retargeted animation of a rig (see module docstring).

    Attributes:
        rig: the rig it animates.
        bone_map: the bone map used.
        fps: frames per second (the source's).
        local_rotations: ``(F, B, 3, 3)`` pose-bone rotations (Blender ``matrix_basis``).
        root_location: ``(F, 3)`` the root pose bone's ``location`` (its rest frame, metres).
        world_rotations: ``(F, B, 3, 3)`` bone world frames.
        world_heads, world_tails: ``(F, B, 3)`` posed bone ends in the world, metres.
        scale_ratio: rig leg length / source leg length.
        source_canonical: ``(F, K, 3)`` the source's canonical joints (world, metres).
        canonical_names: the K canonical joint names of ``source_canonical``.
    """

    rig: TargetRig
    bone_map: BoneMap
    fps: float
    local_rotations: np.ndarray
    root_location: np.ndarray
    world_rotations: np.ndarray
    world_heads: np.ndarray
    world_tails: np.ndarray
    scale_ratio: float
    source_canonical: np.ndarray
    canonical_names: list[str]

    @property
    def num_frames(self) -> int:
        return int(self.local_rotations.shape[0])

    def quaternions(self) -> np.ndarray:
        """``(F, B, 4)`` pose-bone rotations as (w, x, y, z), sign-continuous over frames."""
        return matrices_to_quaternions(self.local_rotations)

    def target_canonical(self, heads: np.ndarray | None = None,
                         tails: np.ndarray | None = None) -> tuple[list[str], np.ndarray]:
        """The rig's canonical joints (F, K, 3) from posed bone ends (ours, or e.g. Blender's)."""
        heads = self.world_heads if heads is None else heads
        tails = self.world_tails if tails is None else tails
        return self.bone_map.positions(self.rig.bone_names, heads, tails)


# ----------------------------------------------------------------------------------------------- retarget


def _lca(parents: np.ndarray, joints: list[int]) -> int:
    def chain(j: int) -> list[int]:
        out = [j]
        while parents[out[-1]] >= 0:
            out.append(int(parents[out[-1]]))
        return out

    common = set(chain(joints[0]))
    for j in joints[1:]:
        common &= set(chain(j))
    return next(j for j in chain(joints[0]) if j in common)


def _driving_joint(mapping: SourceMapping, motion: Motion, canonical: str) -> int:
    """Source joint whose rotation moves the segment that starts at ``canonical``."""
    terms = mapping.joints[canonical]
    idx = [motion.joint_index(t.name) for t in terms]
    return idx[0] if len(idx) == 1 else _lca(motion.parents, idx)


def _canonical_path(start: str, end: str) -> list[str]:
    """Canonical joints from ``start`` down the hierarchy to ``end`` (both included)."""
    names, parents = canonical_joints(), mocap_canonical_parents()
    path = [end]
    while path[-1] != start:
        p = parents[names.index(path[-1])]
        if p < 0:
            raise RetargetError(f"canonical joint {end!r} does not descend from {start!r}")
        path.append(names[p])
    return path[::-1]


#: Foot-contact root correction: a toe is in contact when within this height of the clip's lowest
#: toe point (metres, source scale), and the correction is smoothed with this time constant (s).
CONTACT_HEIGHT_M = 0.05
CONTACT_SMOOTHING_S = 0.04


def _contact_offset(C: np.ndarray, cnames: list[str], T: np.ndarray, tnames: list[str], ratio: float,
                    fps: float) -> np.ndarray:
    """Horizontal root offsets (F, 2) that keep the rig's grounded toes on the scaled source toes.

    Scaling the source pelvis by the leg ratio places the hips right, but a rig whose feet are
    proportioned differently pivots its toes elsewhere, which reads as foot skating. While a
    source toe is in contact, the rig's root is shifted horizontally by the (mean) gap between the
    scaled source toe and the rig's toe; between contacts the shift is interpolated, then smoothed.
    Heights and every bone direction are unchanged.
    """
    from scipy.ndimage import gaussian_filter1d

    toe = foot_joint(tnames)
    src = ratio * C[:, [cnames.index(f"l_{toe}"), cnames.index(f"r_{toe}")]]
    tgt = T[:, [tnames.index(f"l_{toe}"), tnames.index(f"r_{toe}")]]
    contact = src[..., 2] < src[..., 2].min() + ratio * CONTACT_HEIGHT_M
    n = contact.sum(axis=1)
    F = len(C)
    if not n.any():
        return np.zeros((F, 2))
    gap = ((src - tgt)[..., :2] * contact[..., None]).sum(axis=1)[n > 0] / n[n > 0, None]
    frames = np.flatnonzero(n > 0)
    offset = np.stack([np.interp(np.arange(F), frames, gap[:, i]) for i in range(2)], axis=1)
    return gaussian_filter1d(offset, sigma=max(CONTACT_SMOOTHING_S * fps, 1e-3), axis=0, mode="nearest")


def foot_joint(names: list[str]) -> str:
    """The canonical foot point used for contacts: ``toe`` (ball of the foot), else ``toe_tip``."""
    return "toe" if "l_toe" in names and "r_toe" in names else "toe_tip"


#: The foot-contact IK turns a thigh or shin by at most this much (radians): near-straight legs
#: would otherwise need large knee bends for millimetre corrections.
IK_MAX_TURN_RAD = float(np.radians(7.0))


def _limited(R: np.ndarray, max_angle: float) -> np.ndarray:
    """Rotations (..., 3, 3) with their angle clipped to ``max_angle`` (same axis)."""
    from scipy.spatial.transform import Rotation

    shape = R.shape
    rv = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec()
    angle = np.linalg.norm(rv, axis=1, keepdims=True)
    rv *= np.minimum(1.0, max_angle / np.maximum(angle, 1e-12))
    return Rotation.from_rotvec(rv).as_matrix().reshape(shape)


def _pin_feet(W: np.ndarray, heads: np.ndarray, tails: np.ndarray, rig: TargetRig, bone_map: BoneMap,
              C: np.ndarray, cnames: list[str], ratio: float, fps: float) -> bool:
    """Two-bone leg IK while a source toe is in contact: the rig's toe slides no more than the source's.

    For each leg, while the source toe is in contact (see ``_contact_offset``), the ankle is moved
    horizontally so that the rig's toe moves as ``ratio * source toe`` does, at the contact's mean
    offset between the two (the correction is smoothed over ``CONTACT_SMOOTHING_S``; the foot keeps
    its transferred orientation; the knee stays in its bend plane); thigh and shin world frames (``W``, updated
    in place) turn by the minimal rotations that realise it, each limited to ``IK_MAX_TURN_RAD``.
    Returns whether anything changed.
    """
    from scipy.ndimage import gaussian_filter1d

    tnames, T = bone_map.positions(rig.bone_names, heads, tails)
    toe = foot_joint(tnames)
    changed = False
    for side in "lr":
        names = [f"{side}_hip", f"{side}_knee", f"{side}_ankle", f"{side}_{toe}"]
        thigh = next((b for b, (h, _) in bone_map.mapped.items() if h == names[0]), None)
        shin = next((b for b, (h, _) in bone_map.mapped.items() if h == names[1]), None)
        if thigh is None or shin is None or not all(n in tnames for n in names):
            continue
        H, K, A, P = (T[:, tnames.index(n)] for n in names)
        src = ratio * C[:, cnames.index(names[3])]
        contact = (src[:, 2] < src[:, 2].min() + ratio * CONTACT_HEIGHT_M).astype(float)
        if not contact.any():
            continue
        # during each contact the rig's toe follows the source toe's motion, at the contact's mean
        # gap between the two (the smallest correction that removes the rig's extra sliding)
        corr = np.zeros_like(P)
        edges = np.flatnonzero(np.diff(np.concatenate([[0.0], contact, [0.0]])))
        for start, stop in zip(edges[::2], edges[1::2], strict=True):
            gap = (P - src)[start:stop]
            corr[start:stop] = gap.mean(axis=0) - gap
        corr[:, 2] = 0.0  # horizontal only: heights stay as transferred
        inside = contact > 0
        smooth = gaussian_filter1d(corr, sigma=max(CONTACT_SMOOTHING_S * fps, 1e-3), axis=0, mode="nearest")
        corr = np.where(inside[:, None], corr, smooth)  # exact in contact, eased in and out around it
        goal = A + corr
        a = np.linalg.norm(K - H, axis=1)
        b = np.linalg.norm(A - K, axis=1)
        d = goal - H
        L = np.clip(np.linalg.norm(d, axis=1), np.abs(a - b) + 1e-6, a + b - 1e-6)
        dn = _normalize(d)
        m = _normalize((K - H) - np.sum((K - H) * dn, axis=1, keepdims=True) * dn)
        cos_t = np.clip((a**2 + L**2 - b**2) / (2 * a * L), -1.0, 1.0)
        knee = H + a[:, None] * (cos_t[:, None] * dn + np.sqrt(1 - cos_t**2)[:, None] * m)
        ankle = H + L[:, None] * dn
        ti, si = rig.index(thigh), rig.index(shin)
        W[:, ti] = _limited(rotation_between(K - H, knee - H), IK_MAX_TURN_RAD) @ W[:, ti]
        W[:, si] = _limited(rotation_between(A - K, ankle - knee), IK_MAX_TURN_RAD) @ W[:, si]
        changed = True
    return changed


def _leg_length(names: list[str], P: np.ndarray) -> float:
    def seg(a: str, b: str) -> float:
        return float(np.linalg.norm(P[names.index(a)] - P[names.index(b)]))

    return 0.5 * sum(seg(f"{s}_hip", f"{s}_knee") + seg(f"{s}_knee", f"{s}_ankle") for s in "lr")


def _facing(names: list[str], P: np.ndarray) -> np.ndarray:
    left = P[names.index("l_hip")] - P[names.index("r_hip")]
    forward = np.cross(left, [0.0, 0.0, 1.0])
    forward[2] = 0.0
    if np.linalg.norm(forward) < 1e-9:
        raise RetargetError("cannot tell which way the skeleton faces (hips are vertical in its rest pose)")
    return forward / np.linalg.norm(forward)


def check_bone_map(bone_map: BoneMap, rig: TargetRig) -> None:
    """Raise RetargetError listing every mapped bone the rig lacks, or a leg/pelvis joint the map does not give."""
    used = {bone_map.root, *bone_map.mapped, *(b for terms in bone_map.terms.values() for _, _, b in terms)}
    missing = sorted(used - set(rig.bone_names))
    if missing:
        raise RetargetError(
            f"rig {rig.name!r} lacks bones named in bone map {bone_map.name!r}: {', '.join(missing)}"
        )
    for needed in ("pelvis", "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle"):
        if needed not in bone_map.terms:
            raise RetargetError(f"bone map {bone_map.name!r}: canonical joint {needed!r} is not on the rig")


def retarget(motion: Motion, rig: TargetRig, bone_map: BoneMap, mapping: SourceMapping | str | None = None,
             ) -> Retargeted:
    """Retarget ``motion`` onto ``rig`` (see the module docstring for the method)."""
    if motion.num_frames < 2:
        raise RetargetError(f"{motion.source or 'motion'}: {motion.num_frames} frame(s); retargeting needs at least 2")
    check_bone_map(bone_map, rig)
    mapping, cnames, C, C0 = _source_canonical(motion, bone_map, mapping)
    ci = {n: i for i, n in enumerate(cnames)}

    # rest of the rig in the world, canonical joints on it
    T0 = rig.world_rest_rotations
    h0, t0 = rig.world_heads, rig.world_tails
    tnames, tC0 = bone_map.positions(rig.bone_names, h0, t0)
    ratio = _leg_length(tnames, tC0) / max(_leg_length(cnames, C0), 1e-9)

    # facing alignment: turn the rig's rest to face like the source's rest
    fs, ft = _facing(cnames, C0), _facing(tnames, tC0)
    Yinv = _yaw(np.arctan2(fs[1], fs[0]) - np.arctan2(ft[1], ft[0]))
    T0a = Yinv @ T0
    h0a, t0a = h0 @ Yinv.T, t0 @ Yinv.T

    W, mapped = _transfer_rotations(motion, rig, bone_map, mapping, C, C0, ci, tnames, tC0, Yinv, T0a, h0a, t0a)

    def forward_kinematics() -> tuple[np.ndarray, np.ndarray]:
        """:func:`_forward_kinematics` of the current ``W``."""
        return _forward_kinematics(W, rig, mapped, T0a, h0a, t0a)

    heads, tails = forward_kinematics()
    heads, tails = _align_chains(W, rig, bone_map, C, ci, tnames, heads, tails, forward_kinematics)

    _, rel = bone_map.positions(rig.bone_names, heads, tails)
    root = rig.index(bone_map.root)
    subtree = _root_subtree(rig, bone_map, root)
    root_world = ratio * C[:, ci["pelvis"]] - rel[:, tnames.index("pelvis")]
    placed = rel - rel[:, [tnames.index("pelvis")]] + ratio * C[:, [ci["pelvis"]]]  # rig joints, world
    root_world[:, :2] += _contact_offset(C, cnames, placed, tnames, ratio, motion.fps)
    # the root bone's subtree moves with the root translation; bones above it (e.g. a floor-level
    # "Root" bone) keep their rest head, as in Blender where only the root bone gets location keys
    arm_root = root
    while rig.parents[arm_root] >= 0:
        arm_root = int(rig.parents[arm_root])
    shift = np.where(subtree[None, :, None], root_world[:, None], h0[arm_root])
    heads += shift
    tails += shift
    if _pin_feet(W, heads, tails, rig, bone_map, C, cnames, ratio, motion.fps):
        heads, tails = forward_kinematics()
        heads += shift
        tails += shift

    L, root_loc = _pose_bone_rotations(rig, W, heads, root)
    return Retargeted(rig=rig, bone_map=bone_map, fps=motion.fps, local_rotations=L, root_location=root_loc,
                      world_rotations=W, world_heads=heads, world_tails=tails, scale_ratio=float(ratio),
                      source_canonical=C, canonical_names=cnames)


def _source_canonical(motion: Motion, bone_map: BoneMap, mapping: SourceMapping | str | None,
                      ) -> tuple[SourceMapping, list[str], np.ndarray, np.ndarray]:
    """The source mapping (detected, loaded or given), the canonical joint names, their positions ``C``
    (F, K, 3) in ``motion`` and ``C0`` (K, 3) in its rest pose; RetargetError if the map needs joints it lacks."""
    if mapping is None:
        mapping = detect_mapping(motion)
    elif isinstance(mapping, str):
        mapping = load_mapping(mapping)
    try:
        cnames, C = mapping.apply(motion)
        _, C0 = mapping.apply(motion.rest_pose())
    except MocapError as exc:
        raise RetargetError(str(exc)) from None
    C0 = C0[0]
    missing = sorted({j for pair in bone_map.mapped.values() for j in pair} - set(cnames))
    if missing:
        raise RetargetError(f"source mapping {mapping.name!r} lacks canonical joints {missing}")
    return mapping, cnames, C, C0


def _transfer_rotations(motion: Motion, rig: TargetRig, bone_map: BoneMap, mapping: SourceMapping, C: np.ndarray,
                        C0: np.ndarray, ci: dict[str, int], tnames: list[str], tC0: np.ndarray, Yinv: np.ndarray,
                        T0a: np.ndarray, h0a: np.ndarray, t0a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Method step 3: world frames ``W`` (F, B, 3, 3) of the mapped bones (and of an unmapped armature root,
    which stays at rest), and which bones are mapped; the other bones' frames are left to FK."""
    G = motion.global_rotations()
    F, B = motion.num_frames, len(rig.bone_names)
    W = np.zeros((F, B, 3, 3))
    mapped = np.zeros(B, dtype=bool)
    for b, name in enumerate(rig.bone_names):
        if name not in bone_map.mapped:
            if rig.parents[b] < 0:  # an unmapped armature root (e.g. a floor-level "Root") stays at rest
                W[:, b] = T0a[b]
            continue
        mapped[b] = True
        head, tail = bone_map.mapped[name]
        j = _driving_joint(mapping, motion, head)
        seg0 = C0[ci[tail]] - C0[ci[head]]
        if np.linalg.norm(seg0) < _MIN_SEGMENT_M:
            W[:, b] = G[:, j] @ T0a[b]
            continue
        u_src = seg0 / np.linalg.norm(seg0)
        seg_t = t0a[b] - h0a[b]
        if head in tnames and tail in tnames:  # the segment as placed on the rig, if not along the bone
            cand = (tC0[tnames.index(tail)] - tC0[tnames.index(head)]) @ Yinv.T
            if np.linalg.norm(cand) > _MIN_SEGMENT_M:
                seg_t = cand
        Rb = rotation_between(u_src, _normalize(seg_t))
        current = np.einsum("fij,j->fi", G[:, j], u_src)
        d = C[:, ci[tail]] - C[:, ci[head]]
        ok = np.linalg.norm(d, axis=1) > _MIN_SEGMENT_M
        S = np.broadcast_to(np.eye(3), (F, 3, 3)).copy()
        S[ok] = rotation_between(current[ok], d[ok])
        W[:, b] = S @ G[:, j] @ Rb.T @ T0a[b]
    return W, mapped


def _forward_kinematics(W: np.ndarray, rig: TargetRig, mapped: np.ndarray, T0a: np.ndarray, h0a: np.ndarray,
                        t0a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fill in unmapped bones (rest relative to the parent); bone ends with the root head at 0."""
    F, B = W.shape[:2]
    heads = np.zeros((F, B, 3))
    for b in range(B):
        p = rig.parents[b]
        if p < 0:
            continue
        if not mapped[b]:
            W[:, b] = W[:, p] @ (T0a[p].T @ T0a[b])
        heads[:, b] = heads[:, p] + np.einsum("fij,j->fi", W[:, p], T0a[p].T @ (h0a[b] - h0a[p]))
    tails = heads + np.einsum("fbij,bj->fbi", W, np.einsum("bji,bj->bi", T0a, t0a - h0a))
    return heads, tails


def _align_chains(W: np.ndarray, rig: TargetRig, bone_map: BoneMap, C: np.ndarray, ci: dict[str, int],
                  tnames: list[str], heads: np.ndarray, tails: np.ndarray,
                  forward_kinematics: Callable[[], tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Turn each of :data:`CHAINS` (``W`` in place) to point where the source's does; the new bone ends."""
    F = W.shape[0]
    for start, end in CHAINS:
        path = _canonical_path(start, end)
        members = [b for b, n in enumerate(rig.bone_names) if n in bone_map.mapped
                   and bone_map.mapped[n][0] in path and bone_map.mapped[n][1] in path]
        if not members or start not in tnames or end not in tnames:
            continue
        _, tc = bone_map.positions(rig.bone_names, heads, tails)
        v_t = tc[:, tnames.index(end)] - tc[:, tnames.index(start)]
        v_s = C[:, ci[end]] - C[:, ci[start]]
        ok = (np.linalg.norm(v_t, axis=1) > _MIN_SEGMENT_M) & (np.linalg.norm(v_s, axis=1) > _MIN_SEGMENT_M)
        Q = np.broadcast_to(np.eye(3), (F, 3, 3)).copy()
        Q[ok] = rotation_between(v_t[ok], v_s[ok])
        for b in members:
            W[:, b] = Q @ W[:, b]
        heads, tails = forward_kinematics()
    return heads, tails


def _root_subtree(rig: TargetRig, bone_map: BoneMap, root: int) -> np.ndarray:
    """Which bones are in the root bone's subtree; RetargetError unless the pelvis bones are."""
    B = len(rig.bone_names)
    subtree = np.zeros(B, dtype=bool)
    for b in range(B):
        subtree[b] = b == root or (rig.parents[b] >= 0 and subtree[rig.parents[b]])
    pelvis_bones = {bone for _, _, bone in bone_map.terms["pelvis"]}
    if not all(subtree[rig.index(bone)] for bone in pelvis_bones):
        raise RetargetError(f"bone map {bone_map.name!r}: the pelvis is not below the root bone {bone_map.root!r}")
    return subtree


def _pose_bone_rotations(rig: TargetRig, W: np.ndarray, heads: np.ndarray, root: int) -> tuple[np.ndarray, np.ndarray]:
    """Method step 5: Blender pose-bone rotations (``matrix_basis``) of world frames ``W`` and the root bone's
    ``location`` that puts its head at ``heads[:, root]``."""
    B = len(rig.bone_names)
    # Blender pose-bone rotations: L_b = B_b^T B_p P_p^T P_b (armature space P = R_obj^T W)
    Robj = rig.object_matrix[:3, :3]
    P = np.einsum("ij,fbjk->fbik", Robj.T, W)
    Br = rig.rest_rotations
    L = np.zeros_like(P)
    for b in range(B):
        p = rig.parents[b]
        if p >= 0:
            L[:, b] = Br[b].T @ Br[p] @ np.swapaxes(P[:, p], -1, -2) @ P[:, b]
        else:
            L[:, b] = Br[b].T @ P[:, b]
    # the root bone's location: posed head = parent head + P_p B_p^T (h_b - h_p + B_b loc)
    head_arm = (heads[:, root] - rig.object_matrix[:3, 3]) @ Robj
    p = rig.parents[root]
    if p < 0:
        root_loc = (head_arm - rig.heads[root]) @ Br[root]
    else:
        parent_arm = (heads[:, p] - rig.object_matrix[:3, 3]) @ Robj
        d = np.einsum("ij,fkj,fk->fi", Br[p], P[:, p], head_arm - parent_arm)
        root_loc = (d - (rig.heads[root] - rig.heads[p])) @ Br[root]
    return L, root_loc
