"""The mannequin's mesh: lofted shells per body part, skinned to the BodyModel bones (bpy-free)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from datagen.bodies.body_model import JOINT_NAMES, MATERIAL_GROUPS, PART_IDS, BodyModel, mirror_name
from datagen.bodies.landmarks import Landmark, surface_point_weights, triangulate

# =========================================================================== mesh


@dataclass(frozen=True, eq=False)
class BodyMesh:
    """The mannequin's skinned rest mesh (world frame, metres).

    Attributes:
        vertices: ``(V, 3)`` float64 rest positions.
        faces: list of vertex-index tuples (quads and triangles), outward winding.
        part_ids: ``(V,)`` int32 body part of each vertex, :data:`PART_IDS` (1-based; 0 = background).
        face_materials: ``(F,)`` int32 material slot of each face, index into :data:`MATERIAL_GROUPS`.
        weights: ``(V, 31)`` skin weights per bone of :data:`JOINT_NAMES`; each row sums to 1.
        bone_names: the weight columns' bone names.
        landmarks: the face landmarks (COCO's nose, eyes, ears) as points of the head's surface
            (barycentric combinations of one triangle's vertices; :func:`face_landmarks`).
    """

    vertices: np.ndarray
    faces: list[tuple[int, ...]]
    part_ids: np.ndarray
    face_materials: np.ndarray
    weights: np.ndarray
    bone_names: tuple[str, ...] = JOINT_NAMES
    landmarks: dict[str, Landmark] = field(default_factory=dict)


def _unit(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _smooth_interp(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Piecewise cosine interpolation (C1, flat at the knots), clamped outside."""
    x = np.clip(x, xp[0], xp[-1])
    if len(xp) == 1:
        return np.full_like(x, fp[0], dtype=float)
    k = np.clip(np.searchsorted(xp, x, side="right") - 1, 0, len(xp) - 2)
    t = (x - xp[k]) / (xp[k + 1] - xp[k])
    t = 0.5 - 0.5 * np.cos(np.pi * t)
    return fp[k] + (fp[k + 1] - fp[k]) * t


@dataclass
class _Shell:
    vertices: np.ndarray
    faces: list[tuple[int, ...]]
    s: np.ndarray          # per-vertex axial coordinate (metres from the part origin along its axis)


def _loft(origin: np.ndarray, axis: np.ndarray, side: np.ndarray, stations: np.ndarray, n_around: int,
          spacing: float, cap0: float, cap1: float, exponent: float = 2.0) -> _Shell:
    """A closed tube along ``axis`` with rounded (elliptic) end caps.

    ``stations`` rows are ``(s, a, b, cv, cw)``: axial coordinate from ``origin`` (metres, increasing),
    half-extent ``a`` along ``side``, half-extent ``b`` along ``axis x side``, and the section centre's
    offset along those two directions. Sections are superellipses of ``exponent`` (2 = ellipse). The caps
    extend ``cap0`` before the first and ``cap1`` past the last station.
    """
    u = _unit(axis)
    v = _unit(side - np.dot(side, u) * u)
    w = np.cross(u, v)
    st = np.asarray(stations, dtype=float)
    s_lo, s_hi = st[0, 0], st[-1, 0]
    n_body = max(2, math.ceil((s_hi - s_lo) / spacing) + 1) if s_hi > s_lo else 1
    body_s = np.linspace(s_lo, s_hi, n_body)
    prof = [_smooth_interp(body_s, st[:, 0], st[:, c]) for c in range(1, 5)]
    rings_s, rings_a, rings_b, rings_cv, rings_cw = [], [], [], [], []

    def cap_rings(length: float, end: int) -> list[tuple[float, float, float, float, float]]:
        n_cap = max(3, math.ceil(length * math.pi / 2.0 / spacing))
        phis = np.linspace(0.0, math.pi / 2.0, n_cap + 1)[1:-1]
        row = st[0] if end == 0 else st[-1]
        out = []
        for phi in phis:
            ds = length * math.cos(phi)
            s = row[0] - ds if end == 0 else row[0] + ds
            out.append((s, row[1] * math.sin(phi), row[2] * math.sin(phi), row[3], row[4]))
        return out if end == 0 else out[::-1]

    for ring in cap_rings(cap0, 0):
        for lst, val in zip((rings_s, rings_a, rings_b, rings_cv, rings_cw), ring, strict=True):
            lst.append(val)
    rings_s += list(body_s)
    rings_a += list(prof[0])
    rings_b += list(prof[1])
    rings_cv += list(prof[2])
    rings_cw += list(prof[3])
    for ring in cap_rings(cap1, 1):
        for lst, val in zip((rings_s, rings_a, rings_b, rings_cv, rings_cw), ring, strict=True):
            lst.append(val)
    rs, ra, rb, rcv, rcw = (np.asarray(x) for x in (rings_s, rings_a, rings_b, rings_cv, rings_cw))

    theta = 2.0 * np.pi * np.arange(n_around) / n_around
    c, s_ = np.cos(theta), np.sin(theta)
    if n_around % 2 == 0:  # make the section exactly symmetric about the ``axis x side`` plane
        m = (n_around // 2 - np.arange(n_around)) % n_around
        c, s_ = 0.5 * (c - c[m]), 0.5 * (s_ + s_[m])
    e = 2.0 / exponent
    cx = np.sign(c) * np.abs(c) ** e
    sy = np.sign(s_) * np.abs(s_) ** e
    n_r = len(rs)
    X = ra[:, None] * cx[None, :] + rcv[:, None]
    Y = rb[:, None] * sy[None, :] + rcw[:, None]
    ring_pts = (origin[None, None, :] + rs[:, None, None] * u + X[..., None] * v + Y[..., None] * w)
    pole0 = origin + (st[0, 0] - cap0) * u + st[0, 3] * v + st[0, 4] * w
    pole1 = origin + (st[-1, 0] + cap1) * u + st[-1, 3] * v + st[-1, 4] * w
    verts = np.vstack([pole0[None], ring_pts.reshape(-1, 3), pole1[None]])
    s_vals = np.concatenate([[st[0, 0] - cap0], np.repeat(rs, n_around), [st[-1, 0] + cap1]])

    j = np.arange(n_around)
    j1 = (j + 1) % n_around
    ring = 1 + np.arange(n_r)[:, None] * n_around  # index of (ring i, column 0)
    first = np.stack([np.zeros(n_around, dtype=np.int64), 1 + j1, 1 + j], axis=1)
    quads = np.stack([ring[:-1] + j, ring[:-1] + j1, ring[1:] + j1, ring[1:] + j], axis=-1).reshape(-1, 4)
    last = len(verts) - 1
    end = np.stack([ring[-1] + j, ring[-1] + j1, np.full(n_around, last)], axis=1)
    faces: list[tuple[int, ...]] = [*map(tuple, first.tolist()), *map(tuple, quads.tolist()),
                                    *map(tuple, end.tolist())]
    return _Shell(verts, faces, s_vals)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _chain_weights(s: np.ndarray, base: str, joints: list[tuple[float, str, float]]) -> dict[str, np.ndarray]:
    """Weights along a chain of bones: ``base`` before the first joint, then each joint's ``bone``.

    ``joints`` are ``(s_joint, bone_after, half_width)``: around ``s_joint`` the weight moves from the
    previous bone to ``bone_after`` along a smoothstep over ``[s_joint - hw, s_joint + hw]``. The weights
    of a vertex sum to 1.
    """
    out: dict[str, np.ndarray] = {}
    carried = np.ones_like(s, dtype=float)
    prev = base
    for s_j, bone, hw in joints:
        t = _smoothstep((s - (s_j - hw)) / (2.0 * hw))
        out[prev] = out.get(prev, 0.0) + carried * (1.0 - t)
        carried = carried * t
        prev = bone
    out[prev] = out.get(prev, 0.0) + carried
    return out


@dataclass
class _Part:
    name: str
    shell: _Shell
    weights: dict[str, np.ndarray]
    materials: np.ndarray   # per face


def _part(name: str, shell: _Shell, weights: dict[str, np.ndarray], material: str) -> _Part:
    mats = np.full(len(shell.faces), MATERIAL_GROUPS.index(material), dtype=np.int32)
    return _Part(name, shell, weights, mats)


def _mirror_part(part: _Part) -> _Part:
    verts = part.shell.vertices * np.array([-1.0, 1.0, 1.0])
    faces = [tuple(reversed(f)) for f in part.shell.faces]
    weights = {mirror_name(b): w for b, w in part.weights.items()}
    return _Part(mirror_name(part.name), _Shell(verts, faces, part.shell.s), weights, part.materials.copy())


_X = np.array([1.0, 0.0, 0.0])
_Y = np.array([0.0, 1.0, 0.0])
_Z = np.array([0.0, 0.0, 1.0])


def build_body_mesh(body: BodyModel, detail: float = 1.0) -> BodyMesh:
    """The skinned rest mesh of ``body``: smooth per-part shells (head, neck, torso, limbs, hands, feet).

    Args:
        body: from :func:`make_body_model`.
        detail: resolution multiplier (1.0 gives about 10k vertices; rings every ~1.1 % of H).

    Returns:
        A :class:`BodyMesh` in the body's world frame (metres). Weights blend linearly-smoothly
        (smoothstep) between a bone and its child over a short region around each joint; the right side is
        the exact mirror of the left.
    """
    if not detail > 0:
        raise ValueError(f"detail must be positive, got {detail}")
    spacing = 0.011 * body.height / detail

    def n(k: int) -> int:
        return max(8, 2 * round(k * detail / 2))

    parts: list[_Part] = []
    parts += _head_parts(body, spacing, n)
    parts.append(_neck_part(body, spacing, n))
    parts.append(_torso_part(body, spacing, n))
    parts += _left_arm_parts(body, spacing, n)
    parts += _left_hand_parts(body, spacing, n)
    parts += _left_leg_parts(body, spacing, n)

    # ---- mirror the left limbs
    left_parts = [p for p in parts if p.name.startswith("left_")]
    parts += [_mirror_part(p) for p in left_parts]
    mesh = _assemble(parts)
    return BodyMesh(mesh.vertices, mesh.faces, mesh.part_ids, mesh.face_materials, mesh.weights,
                    landmarks=face_landmarks(body, mesh))


def face_landmark_targets(body: BodyModel) -> dict[str, np.ndarray]:
    """Where the mannequin's face landmarks are meant to be (world metres, rest), from the head's shape.

    The head is an ellipsoid (centre ``c``, radii rx, ry, rz along X, Y, Z) with a nose in front
    (:func:`_head_parts`). Nose: the front of the nose's middle section. Eyes: on the ellipsoid's
    front at x = +-0.4 rx (an adult's 6 cm between the pupils for rx = 7.5 cm) and 2 % of rz above
    its centre (the eyes sit at half the head's height). Ears: the ellipsoid's lateral extremes
    (x = +-rx) at the centre's depth, 10 % of rz below its centre.
    """
    sh = body.shape
    rx, ry, rz = sh["head_rx"], sh["head_ry"], sh["head_rz"]
    c = np.array([0.0, -sh["head_forward"], body.height - rz])
    nose_c = c + np.array([0.0, -ry + 0.3 * sh["nose_r"], -0.12 * rz])
    out = {"nose": nose_c + np.array([0.0, -1.8 * sh["nose_r"], 0.0])}
    ex, ez = 0.4, 0.02
    ey = -ry * math.sqrt(1.0 - ex * ex - ez * ez)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        out[f"{side}_eye"] = c + np.array([sign * ex * rx, ey, ez * rz])
    for side, sign in (("left", 1.0), ("right", -1.0)):
        out[f"{side}_ear"] = c + np.array([sign * rx, 0.0, -0.1 * rz])
    return out


def face_landmarks(body: BodyModel, mesh: BodyMesh) -> dict[str, Landmark]:
    """The mannequin's face landmarks: the points of the head part's surface nearest to
    :func:`face_landmark_targets` (vertex ids of ``mesh`` with barycentric weights)."""
    head = mesh.part_ids == PART_IDS["head"]
    faces = [f for f in mesh.faces if all(head[v] for v in f)]
    tris = triangulate(faces)
    out = {}
    for name, target in face_landmark_targets(body).items():
        ids, weights, _ = surface_point_weights(mesh.vertices, tris, target)
        out[name] = Landmark(name, ids, weights)
    return out


def _head_parts(body: BodyModel, spacing: float, n: Callable[[int], int]) -> list[_Part]:
    """The head (an ellipsoid) and the nose, all weighted to ``Head``."""
    H = body.height
    sh = body.shape
    c_head = np.array([0.0, -sh["head_forward"], H - sh["head_rz"]])
    head = _loft(c_head, _Z, _X, np.array([[0.0, sh["head_rx"], sh["head_ry"], 0.0, 0.0]]), n(32), spacing,
                 sh["head_rz"], sh["head_rz"])
    nose_c = c_head + np.array([0.0, -sh["head_ry"] + 0.3 * sh["nose_r"], -0.12 * sh["head_rz"]])
    nose = _loft(nose_c, _Z, _X, np.array([[0.0, sh["nose_r"], 1.4 * sh["nose_r"], 0.0, -0.4 * sh["nose_r"]]]),
                 n(10), spacing, 1.8 * sh["nose_r"], 1.2 * sh["nose_r"])
    return [_part("head", shell, {"Head": np.ones(len(shell.vertices))}, "skin") for shell in (head, nose)]


def _neck_part(body: BodyModel, spacing: float, n: Callable[[int], int]) -> _Part:
    """The neck: from inside the torso to inside the head."""
    H = body.height
    J = body.joint
    z_s1, z_n1, z_hd = J("Spine1")[2], J("Neck1")[2], J("Head")[2]
    r = body.shape["neck_r"]
    neck_lo, neck_hi = z_s1 - 0.02 * H, z_hd + 0.005 * H
    neck = _loft(np.array([0.0, 0.0, 0.0]), _Z, _X,
                 np.array([[neck_lo, 1.05 * r, r, 0.0, 0.0], [neck_hi, 0.95 * r, 0.95 * r, 0.0, -0.2 * r]]),
                 n(20), spacing, 0.5 * r, 0.5 * r)
    w_neck = _chain_weights(neck.s, "Spine1", [(z_s1, "Neck", 0.012 * H), (z_n1, "Neck1", 0.015 * H),
                                               (z_hd, "Head", 0.012 * H)])
    return _part("neck", neck, w_neck, "skin")


def _torso_part(body: BodyModel, spacing: float, n: Callable[[int], int]) -> _Part:
    """The torso: superelliptic sections along z, blended into the shoulders and thighs; clothing below the waist."""
    H = body.height
    sh = body.shape
    lm = body.landmarks
    J = body.joint
    z_s1 = J("Spine1")[2]
    rows = [
        (lm["crotch"], "crotch", 0.0),
        (J("LeftUpLeg")[2], "hip", 0.004 * H),
        (J("Hips")[2], "pelvis", 0.002 * H),
        (lm["waist"], "waist", 0.0),
        (J("Spine")[2], "spine", -0.002 * H),
        (lm["chest"], "chest", -0.005 * H),
        (lm["armpit"], "armpit", -0.003 * H),
        (lm["shoulder"], "shoulder", 0.0),
        (lm["torso_top"] + 0.01 * H, "top", 0.003 * H),
    ]
    stations = np.array([[zz, sh[f"torso_{k}_hw"], sh[f"torso_{k}_hd"], 0.0, cy] for zz, k, cy in rows])
    torso = _loft(np.zeros(3), _Z, _X, stations, n(40), spacing, 0.03 * H, 0.02 * H, exponent=2.4)
    zt = torso.s
    w_torso = _chain_weights(zt, "Hips", [(J("Hips")[2], "LowerBack", 0.02 * H),
                                          (J("Spine")[2], "Spine", 0.03 * H),
                                          (z_s1, "Spine1", 0.02 * H)])
    xt = torso.vertices[:, 0]
    ax = np.abs(xt)
    f_sh = _smoothstep((ax - 0.035 * H) / (0.06 * H)) * _smoothstep((zt - lm["chest"]) / (0.06 * H))
    f_leg = 0.5 * _smoothstep((J("LeftUpLeg")[2] - zt) / (0.05 * H)) * _smoothstep((ax - 0.01 * H) / (0.04 * H))
    left = xt > 0
    for key in list(w_torso):
        w_torso[key] = w_torso[key] * (1.0 - f_sh) * (1.0 - f_leg)
    for bone, f, side in (("LeftShoulder", f_sh, left), ("RightShoulder", f_sh, ~left)):
        w_torso[bone] = w_torso.get(bone, 0.0) + np.where(side, f * (1.0 - f_leg), 0.0)
    for bone, side in (("LeftUpLeg", left), ("RightUpLeg", ~left)):
        w_torso[bone] = w_torso.get(bone, 0.0) + np.where(side, f_leg, 0.0)
    torso_part = _part("torso", torso, w_torso, "upper_clothing")
    face_z = np.empty(len(torso.faces))
    for n in {len(fc) for fc in torso.faces}:  # the mean height of each face's corners, by corner count
        rows = [k for k, fc in enumerate(torso.faces) if len(fc) == n]
        face_z[rows] = torso.vertices[np.array([torso.faces[k] for k in rows]), 2].mean(axis=1)
    torso_part.materials[face_z < lm["waist"]] = MATERIAL_GROUPS.index("lower_clothing")
    return torso_part


def _left_arm_parts(body: BodyModel, spacing: float, n: Callable[[int], int]) -> list[_Part]:
    """The left upper arm and forearm (along +X); the right ones are their mirror."""
    parts: list[_Part] = []
    H = body.height
    sh = body.shape
    J = body.joint
    sh_j, el_j, wr_j = J("LeftArm"), J("LeftForeArm"), J("LeftHand")
    l_up = el_j[0] - sh_j[0]
    l_fa = wr_j[0] - el_j[0]
    arm_joints = [(0.0, "LeftArm", 0.03 * H), (l_up, "LeftForeArm", 0.025 * H),
                  (l_up + l_fa, "LeftHand", 0.015 * H)]
    r0, r1, r2 = sh["upper_arm_r_top"], sh["upper_arm_r_mid"], sh["upper_arm_r_elbow"]
    upper = _loft(sh_j, _X, _Z, np.array([[0.0, r0, r0, 0.0, 0.0], [0.45 * l_up, r1, 1.05 * r1, 0.0, 0.0],
                                          [l_up, r2, r2, 0.0, 0.0]]), n(20), spacing, 0.9 * r0, 0.8 * r2)
    parts.append(_part("left_upper_arm", upper, _chain_weights(upper.s, "LeftShoulder", arm_joints),
                       "upper_clothing"))
    q0, q1, qw, qt = sh["forearm_r_elbow"], sh["forearm_r_mid"], sh["forearm_wrist_hw"], sh["forearm_wrist_ht"]
    fore = _loft(el_j, _X, _Z, np.array([[0.0, q0, q0, 0.0, 0.0], [0.3 * l_fa, q1, 1.08 * q1, 0.0, 0.0],
                                         [l_fa, qt, qw, 0.0, 0.0]]), n(20), spacing, 0.8 * q0, 0.6 * qt)
    fore_s = fore.s + l_up
    parts.append(_part("left_forearm", fore, _chain_weights(fore_s, "LeftShoulder", arm_joints), "skin"))
    return parts


def _left_hand_parts(body: BodyModel, spacing: float, n: Callable[[int], int]) -> list[_Part]:
    """The left hand: palm, fingers (one mitten block), thumb; s measured from the wrist."""
    parts: list[_Part] = []
    H = body.height
    sh = body.shape
    J = body.joint
    wr_j = J("LeftHand")
    kn_j = J("LeftHandIndex1")
    l_palm = kn_j[0] - wr_j[0]
    l_fing = body.tail("LeftHandIndex1")[0] - kn_j[0]
    hand_joints = [(0.0, "LeftHand", 0.015 * H), (0.45 * l_palm, "LeftFingerBase", 0.2 * l_palm),
                   (l_palm, "LeftHandIndex1", 0.012 * H)]
    ph, pt = sh["palm_hw"], sh["palm_ht"]
    palm = _loft(wr_j, _X, _Z, np.array([[0.0, 0.9 * pt, 0.8 * ph, 0.0, 0.0], [0.5 * l_palm, pt, ph, 0.0, 0.0],
                                         [l_palm, 0.9 * pt, ph, 0.0, 0.0]]), n(16), spacing, 0.012 * H,
                 0.01 * H, exponent=2.6)
    fh, ft = sh["fingers_hw"], sh["fingers_ht"]
    fingers = _loft(kn_j, _X, _Z, np.array([[-0.005 * H, ft, fh, 0.0, 0.0],
                                            [0.6 * l_fing, 0.9 * ft, 0.95 * fh, 0.0, 0.0],
                                            [l_fing - 0.6 * fh, 0.7 * ft, 0.85 * fh, 0.0, 0.0]]),
                    n(16), spacing, 0.4 * ft, 0.6 * fh, exponent=2.4)
    thumb_dir = body.tail("LThumb") - wr_j
    l_thumb = float(np.linalg.norm(thumb_dir))
    tr = sh["thumb_r"]
    thumb = _loft(wr_j, thumb_dir, _Z, np.array([[0.3 * l_thumb, 1.2 * tr, 1.3 * tr, 0.0, 0.0],
                                                 [l_thumb - tr, 0.9 * tr, tr, 0.0, 0.0]]),
                  n(10), spacing, tr, tr)
    hand_parts = [
        (palm, _chain_weights(palm.s, "LeftForeArm", hand_joints)),
        (fingers, _chain_weights(fingers.s + l_palm, "LeftForeArm", hand_joints)),
        (thumb, _chain_weights(thumb.s, "LeftHand", [(0.45 * l_thumb, "LThumb", 0.08 * l_thumb)])),
    ]
    for shell, wts in hand_parts:
        parts.append(_part("left_hand", shell, wts, "skin"))
    return parts


def _left_leg_parts(body: BodyModel, spacing: float, n: Callable[[int], int]) -> list[_Part]:
    """The left thigh, shin (down -Z) and foot; the right ones are their mirror."""
    parts: list[_Part] = []
    H = body.height
    sh = body.shape
    lm = body.landmarks
    J = body.joint
    hip_j, knee_j, ank_j = J("LeftUpLeg"), J("LeftLeg"), J("LeftFoot")
    l_th = hip_j[2] - knee_j[2]
    l_sh = knee_j[2] - ank_j[2]
    leg_joints = [(0.0, "LeftUpLeg", 0.03 * H), (l_th, "LeftLeg", 0.025 * H), (l_th + l_sh, "LeftFoot", 0.015 * H)]
    down = -_Z
    t0, t1, t2 = sh["thigh_r_top"], sh["thigh_r_mid"], sh["thigh_r_knee"]
    # side = +X: a = lateral half width, b along (-Z) x X = -Y (front); cw > 0 is forward
    thigh = _loft(hip_j, down, _X, np.array([[-0.02 * H, t0, 0.95 * t0, 0.008 * H, 0.0],
                                             [0.35 * l_th, t1, t1, 0.003 * H, 0.002 * H],
                                             [l_th, t2, 1.05 * t2, 0.0, 0.0]]), n(24), spacing, 0.7 * t0, 0.8 * t2)
    parts.append(_part("left_thigh", thigh, _chain_weights(thigh.s, "LHipJoint", leg_joints), "lower_clothing"))
    k0, k1, k2 = sh["shin_r_knee"], sh["shin_r_calf"], sh["shin_r_ankle"]
    shin = _loft(knee_j, down, _X, np.array([[0.0, k0, 1.05 * k0, 0.0, 0.0],
                                             [0.28 * l_sh, k1, 1.1 * k1, 0.0, -0.006 * H],
                                             [l_sh, k2, 1.1 * k2, 0.0, 0.0]]), n(24), spacing, 0.8 * k0, k2)
    parts.append(_part("left_shin", shin, _chain_weights(shin.s + l_th, "LHipJoint", leg_joints),
                       "lower_clothing"))
    # foot: along -Y from the heel, sections resting on the floor (centre at half height)
    toe = J("LeftToeBase")
    toe_tip = body.tail("LeftToeBase")
    y_heel = lm["heel_y"]
    fw, fhw = sh["foot_hw"], sh["heel_hw"]

    def fs(y: float, hw: float, h: float, cx: float = 0.0) -> list[float]:
        return [y_heel - y, hw, 0.5 * h, cx, 0.5 * h]

    cap_heel, cap_toe = 0.012 * H, 0.010 * H
    foot_rows = np.array([
        fs(y_heel - cap_heel, fhw, sh["foot_h_heel"]),
        fs(ank_j[1], 0.85 * fw, sh["foot_h_ankle"]),
        fs(0.5 * (ank_j[1] + toe[1]), 0.95 * fw, sh["foot_h_instep"], 0.002 * H),
        fs(toe[1], fw, sh["foot_h_ball"], 0.003 * H),
        fs(toe_tip[1] + cap_toe, 0.85 * fw, sh["foot_h_toe"], 0.002 * H),
    ])
    foot = _loft(np.array([hip_j[0], y_heel, 0.0]), -_Y, _X, foot_rows, n(24), spacing, cap_heel, cap_toe,
                 exponent=2.6)
    s_ball = y_heel - toe[1]
    foot_w = _chain_weights(foot.s, "LeftFoot", [(s_ball, "LeftToeBase", 0.012 * H)])
    parts.append(_part("left_foot", foot, foot_w, "shoes"))
    return parts


def _assemble(parts: list[_Part]) -> BodyMesh:
    """One :class:`BodyMesh` from the parts: stacked vertices and faces, weight rows pruned and normalised."""
    verts, faces, pids, mats, wrows = [], [], [], [], []
    offset = 0
    bone_index = {b: i for i, b in enumerate(JOINT_NAMES)}
    for p in parts:
        nv = len(p.shell.vertices)
        verts.append(p.shell.vertices)
        faces.extend(tuple(map(offset.__add__, fc)) for fc in p.shell.faces)
        pids.append(np.full(nv, PART_IDS[p.name], dtype=np.int32))
        mats.append(p.materials)
        W = np.zeros((nv, len(JOINT_NAMES)))
        for b, w in p.weights.items():
            W[:, bone_index[b]] += w
        wrows.append(W)
        offset += nv
    weights = np.vstack(wrows)
    weights[weights < 1e-3] = 0.0
    weights /= weights.sum(axis=1, keepdims=True)
    return BodyMesh(vertices=np.vstack(verts), faces=faces, part_ids=np.concatenate(pids),
                    face_materials=np.concatenate(mats), weights=weights)
