"""3D pose from the initial view and the synthetic views (paper A, section 3.3), step by step.

Conventions: 3D in metres in the OpenCV camera frame (x right, y down, z forward). The input
2D joints are pixels of a pinhole camera with known intrinsics ``K`` (paper: "we assume the
internal camera parameters A to be known"). Every camera, real or synthetic, is assumed level
(no roll or pitch), like the 16 training views, so that changing the view is a rotation about
the camera y axis (:func:`pipeline.selfocc.stage3d.data.relative_view_rotation`).

Steps, with their functions:

0. :func:`centre_on_root` — the image is re-expressed in a *virtual* camera with the same
   intrinsics that is turned (a pure rotation, exact for a pinhole) to look straight at the
   pelvis while staying level: the training cameras all look at the pelvis, so the classifier,
   the regressors and the view rotations apply in this frame. The result is turned back at the
   end. Joints are then normalised image coordinates ``n = (x / z, y / z)`` with the pelvis at 0.
1. Ambiguous 3D pose of one view (3.3.1, Taylor / Wei and Chai with a unit camera scale):
   each bone ``b`` has 2D vector ``beta_b`` and 3D length ``L_b`` (same units); under weak
   perspective its relative depth has magnitude ``sqrt(L_b^2 - |beta_b|^2)`` and an unknown sign
   (towards or away from the camera): :func:`bone_candidates`. Kinematic constraints: the
   directions a bone takes in the training poses, in the body frame, learnt as bounds on its
   elevation and azimuth (:class:`BoneAngleLimits`, an occupancy grid of the sphere = lower and
   upper elevation bounds per azimuth sector); the body frame of a view is known from its view
   class. :func:`ambiguous_parts`: a bone is unambiguous in a view when its two candidates are
   within ``tol_deg`` of each other (it is nearly parallel to that view's image plane) or when
   only one of them is inside the limits.
2. Relative depths by factorisation (3.3.2 after Valmadre and Lucey, with known view
   rotations): :func:`scale_view` fixes each synthetic view's scale so that its bones match the
   initial view's (the vertical image components of the bones do not change under a rotation
   about the vertical, so bone lengths are the same in every view, the paper's constraint);
   :func:`factorise_depths` then solves, per bone, the linear least squares for its relative
   depth ``dz_b`` in the initial camera frame from all views, keeping the initial view's 2D
   components (camera scale 1), and gives the bone lengths ``L_b = sqrt(|beta_b|^2 + dz_b^2)``.
3. Sign disambiguation (3.3.2, "borrowing"): the initial view's ambiguous bones ``G`` are
   resolved one synthetic view at a time (in cascade order, nearest first): in each view the
   ambiguous 3D pose is formed with the same bone lengths; every bone of ``G`` that is
   unambiguous there lends its direction, turned back into the initial frame, and the initial
   candidate that agrees with it is kept (:func:`borrow_signs`). Views are added until ``G`` is
   empty; bones still ambiguous after the last view take the sign of the factorised depth.
4. Metric pose with known intrinsics (:func:`reconstruct_perspective`): the pelvis is put at the
   depth ``Z`` that gives the bone lengths the 3D model's size (mean training bone lengths,
   metres: a single image cannot tell a small near person from a large far one), and each child
   joint is placed on its camera ray at distance ``L_b`` from its parent, on the chosen side.
   Steps 2-3 use weak perspective; ``perspective_passes`` repeats them on 2D views corrected
   with the depths of the previous pass (each joint's image coordinates times its depth over the
   pelvis depth; the synthetic views are taken as seen from the input camera's distance).

:func:`lift` runs 0-4; :func:`procrustes_align` and :func:`mpjpe` evaluate.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from pipeline.selfocc.stage3d.data import N_VIEWS, relative_view_rotation, view_world_to_camera

# --------------------------------------------------------------------------- kinematic limits


def _sph(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-12)
    return np.arcsin(np.clip(d[..., 2], -1.0, 1.0)), np.arctan2(d[..., 1], d[..., 0])


@dataclass
class BoneAngleLimits:
    """Allowed directions of each bone in the body frame, learnt from training poses.

    The body frame is :mod:`pipeline.selfocc.stage3d.data`'s: pelvis-centred, facing -y, left +x, Z up.
    A bone direction has elevation ``asin(d_z)`` in [-90, 90] degrees and azimuth
    ``atan2(d_y, d_x)``; the sphere is cut into ``n_elevation x n_azimuth`` cells and a cell is
    allowed when a training bone fell in it or within ``dilate`` cells of one (azimuth wraps
    round). Per azimuth sector this is a set of elevation bounds, the "upper and lower bounds
    of bone angles" of Wei and Chai, without assuming the allowed set is one box.

    Attributes:
        occupancy: ``(B, n_elevation, n_azimuth)`` bool.
    """

    occupancy: np.ndarray

    @property
    def n_elevation(self) -> int:
        """Elevation cells."""
        return self.occupancy.shape[1]

    @property
    def n_azimuth(self) -> int:
        """Azimuth cells."""
        return self.occupancy.shape[2]

    @classmethod
    def fit(cls, poses_body: np.ndarray, bones: np.ndarray, n_elevation: int = 12, n_azimuth: int = 24,
            dilate: int = 1) -> BoneAngleLimits:
        """Learn from body-frame poses ``(N, J, 3)`` (metres) and bones ``(B, 2)``."""
        d = poses_body[:, bones[:, 1]] - poses_body[:, bones[:, 0]]
        el, az = _sph(d)
        ie, ia = cls._cells(el, az, n_elevation, n_azimuth)
        occ = np.zeros((len(bones), n_elevation, n_azimuth), dtype=bool)
        for b in range(len(bones)):
            occ[b, ie[:, b], ia[:, b]] = True
        for _ in range(dilate):
            grown = occ.copy()
            grown[:, 1:] |= occ[:, :-1]
            grown[:, :-1] |= occ[:, 1:]
            grown |= np.roll(occ, 1, axis=2) | np.roll(occ, -1, axis=2)
            occ = grown
        # at the poles the azimuth is meaningless: a polar row is all or nothing
        for row in (0, n_elevation - 1):
            occ[:, row] = occ[:, row].any(axis=-1, keepdims=True)
        return cls(occ)

    @staticmethod
    def _cells(el: np.ndarray, az: np.ndarray, n_el: int, n_az: int) -> tuple[np.ndarray, np.ndarray]:
        ie = np.clip(((el + np.pi / 2) / np.pi * n_el).astype(int), 0, n_el - 1)
        ia = np.clip(((az + np.pi) / (2 * np.pi) * n_az).astype(int), 0, n_az - 1)
        return ie, ia

    def allowed(self, directions_body: np.ndarray) -> np.ndarray:
        """``(..., B)`` bool: is each bone direction ``(..., B, 3)`` (body frame) inside its limits."""
        el, az = _sph(np.asarray(directions_body, dtype=np.float64))
        ie, ia = self._cells(el, az, self.n_elevation, self.n_azimuth)
        b = np.broadcast_to(np.arange(self.occupancy.shape[0]), ie.shape)
        return self.occupancy[b, ie, ia]

    def elevation_bounds_deg(self) -> np.ndarray:
        """``(B, n_azimuth, 2)`` lowest and highest allowed elevation (degrees) per azimuth sector (nan: none)."""
        edges = np.linspace(-90.0, 90.0, self.n_elevation + 1)
        out = np.full((self.occupancy.shape[0], self.n_azimuth, 2), np.nan)
        for b in range(self.occupancy.shape[0]):
            for a in range(self.n_azimuth):
                rows = np.flatnonzero(self.occupancy[b, :, a])
                if len(rows):
                    out[b, a] = edges[rows[0]], edges[rows[-1] + 1]
        return out


def body_to_view_rotation(view: int, n_views: int = N_VIEWS) -> np.ndarray:
    """3x3 rotation from the body frame to the (pelvis-centred) OpenCV frame of view class ``view``."""
    return view_world_to_camera(2.0 * np.pi * (view % n_views) / n_views)[:3, :3]


# --------------------------------------------------------------------------- step 0: the virtual camera


def centre_on_root(pixels: np.ndarray, K: np.ndarray, root: int = 0, up: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Normalised coordinates ``(J, 2)`` in the level virtual camera looking at the root, and its rotation.

    Args:
        pixels: ``(J, 2)`` joints, pixels.
        K: 3x3 intrinsics.
        root: root joint index.
        up: the world's up direction in the real camera's OpenCV frame (:func:`camera_up`); None: the
            camera is level (up = -y).

    Returns:
        ``n (J, 2)`` = ``(x / z, y / z)`` of each joint's ray in the virtual camera (root at 0) and
        ``R_c (3, 3)`` mapping real-camera coordinates to virtual-camera coordinates.
    """
    uv1 = np.concatenate([np.asarray(pixels, dtype=np.float64), np.ones((len(pixels), 1))], axis=1)
    rays = np.linalg.solve(K, uv1.T).T
    z = rays[root] / np.linalg.norm(rays[root])
    up = np.array([0.0, -1.0, 0.0]) if up is None else np.asarray(up, dtype=np.float64)  # -y: a level camera
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R_c = np.stack([x, y, z])
    r = rays @ R_c.T
    return r[:, :2] / r[:, 2:3], R_c


def camera_up(world_to_camera: np.ndarray | None) -> np.ndarray | None:
    """The world's up (+Z) in the OpenCV frame of a camera with this 4x4 (or 3x4) world-to-camera; None for None."""
    if world_to_camera is None:
        return None
    R = np.asarray(world_to_camera, dtype=np.float64)[:3, :3]
    return R[:, 2] / np.linalg.norm(R[:, 2])


def centred_pixels(pixels: np.ndarray, K: np.ndarray, root: int = 0, up: np.ndarray | None = None) -> np.ndarray:
    """The joints as the virtual camera of :func:`centre_on_root` (same ``K``, ``up``) images them, pixels."""
    n, _ = centre_on_root(pixels, K, root, up)
    return n @ K[:2, :2].T + K[:2, 2]


# --------------------------------------------------------------------------- step 1: one view


def bone_vectors_2d(points: np.ndarray, bones: np.ndarray) -> np.ndarray:
    """``(B, 2)`` child minus parent of 2D joints ``(J, 2)``."""
    return points[bones[:, 1]] - points[bones[:, 0]]


def depth_magnitudes(bone2d: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """``(B,)`` ``sqrt(max(L^2 - |beta|^2, 0))``: the relative depth magnitude of each bone (weak perspective)."""
    return np.sqrt(np.maximum(np.asarray(lengths) ** 2 - np.sum(np.asarray(bone2d) ** 2, axis=-1), 0.0))


def bone_candidates(bone2d: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """``(B, 2, 3)`` the two 3D bone vectors ``(beta_x, beta_y, +|dz|)`` and ``(beta_x, beta_y, -|dz|)`` of a view.

    Index 0 is sign +1 (child farther from the camera than its parent), index 1 sign -1.
    """
    dz = depth_magnitudes(bone2d, lengths)
    out = np.empty((len(dz), 2, 3))
    out[:, :, :2] = np.asarray(bone2d)[:, None, :]
    out[:, 0, 2] = dz
    out[:, 1, 2] = -dz
    return out


@dataclass
class ViewAmbiguity:
    """Which bones of one view are ambiguous and, for the others, their direction in that view's frame.

    Attributes:
        ambiguous: ``(B,)`` bool.
        sign: ``(B,)`` +1 / -1 when the limits allow exactly one candidate, 0 otherwise.
        direction: ``(B, 3)`` the bone vector of an unambiguous bone (the allowed candidate, or the
            in-plane vector ``(beta, 0)`` when both candidates are within the tolerance); nan
            for ambiguous bones.
        allowed: ``(B, 2)`` which candidates the limits allow (all True without limits).
    """

    ambiguous: np.ndarray
    sign: np.ndarray
    direction: np.ndarray
    allowed: np.ndarray


def ambiguous_parts(candidates: np.ndarray, body_to_view: np.ndarray | None = None,
                    limits: BoneAngleLimits | None = None, tol_deg: float = 30.0) -> ViewAmbiguity:
    """Ambiguity of each bone in one view (module docstring, step 1).

    Args:
        candidates: ``(B, 2, 3)`` from :func:`bone_candidates` (view frame).
        body_to_view: 3x3 body-to-view rotation (:func:`body_to_view_rotation`); needed with limits.
        limits: kinematic limits, or None for none.
        tol_deg: two candidates closer than this (degrees) count as one direction.
    """
    c = np.asarray(candidates, dtype=np.float64)
    nb = len(c)
    flat = np.linalg.norm(c[:, 0, :2], axis=-1)
    spread = 2.0 * np.degrees(np.arctan2(np.abs(c[:, 0, 2]), flat))
    close = spread < tol_deg
    if limits is not None:
        if body_to_view is None:
            raise ValueError("body_to_view is needed with limits")
        body = (c @ body_to_view).transpose(1, 0, 2)  # (2, B, 3): d_body = R^T d_view
        allowed = limits.allowed(body).T
    else:
        allowed = np.ones((nb, 2), dtype=bool)
    one = allowed.sum(axis=1) == 1
    sign = np.where(one, np.where(allowed[:, 0], 1, -1), 0)
    ambiguous = ~close & ~one
    direction = np.full((nb, 3), np.nan)
    direction[close] = np.concatenate([c[close, 0, :2], np.zeros((int(close.sum()), 1))], axis=1)
    pick = one & ~close
    direction[pick] = c[pick, np.where(allowed[pick, 0], 0, 1)]
    return ViewAmbiguity(ambiguous=ambiguous, sign=sign, direction=direction, allowed=allowed)


# --------------------------------------------------------------------------- step 2: factorisation


def scale_view(view2d: np.ndarray, initial2d: np.ndarray, bones: np.ndarray) -> float:
    """Scale of a synthetic view fitting its bones' vertical components to the initial view's.

    ``s = <y_k, y_0> / <y_k, y_k>`` over the bones' image y components (invariant under a
    rotation about the vertical), so the synthetic skeleton times ``s`` has the initial view's
    bone lengths. Falls back to the ratio of total 2D bone lengths when the view has no height.
    """
    yk = bone_vectors_2d(view2d, bones)[:, 1]
    y0 = bone_vectors_2d(initial2d, bones)[:, 1]
    den = float(yk @ yk)
    if den > 1e-12 and float(yk @ y0) > 0:
        return float(yk @ y0) / den
    lk = np.linalg.norm(bone_vectors_2d(view2d, bones), axis=1).sum()
    l0 = np.linalg.norm(bone_vectors_2d(initial2d, bones), axis=1).sum()
    return float(l0 / lk) if lk > 0 else 1.0


def factorise_depths(initial2d: np.ndarray, views2d: Sequence[np.ndarray], rotations: Sequence[np.ndarray],
                     bones: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed relative depths ``dz (B,)`` and bone lengths ``L (B,)`` from the initial and synthetic views.

    Model (scaled orthographic, known view rotations ``R_k``, views already scaled by
    :func:`scale_view`): bone ``b`` is the 3D vector ``(beta0_b, dz_b)`` in the initial frame and
    appears in view ``k`` as ``P R_k (beta0_b, dz_b)`` (``P`` keeps x, y). ``dz_b`` is the linear
    least-squares solution over the views; the initial 2D components are kept (camera scale 1).
    Units are those of the 2D inputs (normalised image coordinates in :func:`lift`).

    Args:
        initial2d: ``(J, 2)`` initial view, root-centred.
        views2d: ``(J, 2)`` per synthetic view, root-centred and scaled.
        rotations: 3x3 ``R_k`` per view (initial frame to view frame).
        bones: ``(B, 2)``.
    """
    b0 = bone_vectors_2d(initial2d, bones)
    num = np.zeros(len(bones))
    den = np.zeros(len(bones))
    for v2d, R in zip(views2d, rotations, strict=True):
        bk = bone_vectors_2d(v2d, bones)
        a = R[:2, 2]                       # image components of a unit depth
        resid = bk - b0 @ R[:2, :2].T      # minus what the known x, y components give
        num += resid @ a
        den += float(a @ a)
    dz = np.where(den > 1e-12, num / np.where(den > 1e-12, den, 1.0), 0.0)
    return dz, np.sqrt(np.sum(b0 ** 2, axis=1) + dz ** 2)


# --------------------------------------------------------------------------- step 3: borrowing


def borrow_signs(pending: np.ndarray, initial_candidates: np.ndarray, view: ViewAmbiguity,
                 rotation: np.ndarray) -> np.ndarray:
    """Signs lent by one synthetic view to the pending ambiguous bones of the initial view.

    Args:
        pending: ``(B,)`` bool, the initial view's still ambiguous bones ``G``.
        initial_candidates: ``(B, 2, 3)`` initial candidates (index 0: sign +1).
        view: the synthetic view's :class:`ViewAmbiguity`.
        rotation: 3x3 initial-to-view rotation ``R_k``.

    Returns:
        ``(B,)`` int: +1 / -1 for each pending bone that is unambiguous in the view (the initial
        candidate with the larger dot product with the lent direction ``R_k^T d``), 0 elsewhere.
    """
    out = np.zeros(len(pending), dtype=np.int64)
    take = pending & ~view.ambiguous
    if not take.any():
        return out
    lent = view.direction[take] @ rotation          # (R^T d) for each row d
    score = np.einsum("bkc,bc->bk", initial_candidates[take], lent)
    decided = np.abs(score[:, 0] - score[:, 1]) > 1e-12
    idx = np.flatnonzero(take)[decided]
    out[idx] = np.where(score[decided, 0] >= score[decided, 1], 1, -1)
    return out


# --------------------------------------------------------------------------- step 4: metric pose


def root_depth_for_lengths(lengths_normalised: np.ndarray, model_lengths_m: np.ndarray) -> float:
    """Pelvis depth ``Z`` (metres) with ``Z * L_n`` closest to the 3D model's lengths (least squares)."""
    ln = np.asarray(lengths_normalised, dtype=np.float64)
    den = float(ln @ ln)
    if den <= 0:
        raise ValueError("all bone lengths are zero")
    return float(ln @ np.asarray(model_lengths_m)) / den


def reconstruct_perspective(n: np.ndarray, bones: np.ndarray, lengths_m: np.ndarray, signs: np.ndarray | None,
                            root_depth: float, root: int = 0, target_dz_m: np.ndarray | None = None
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joints ``(J, 3)`` (metres, the camera frame of ``n``) on their rays with the given bone lengths.

    The root is at depth ``root_depth`` on its ray; child ``c`` of ``p`` is a point ``t r_c``
    (``r_c = (n_x, n_y, 1)``, so ``t`` is its depth) with ``|t r_c - P_p| = L``. Of the two roots of
    that quadratic, sign +1 takes the larger ``t`` (the far side), -1 the smaller. With
    ``target_dz_m`` (relative depths from weak perspective, metres) the root whose depth is
    closer to ``P_z + target_dz`` is taken instead (this is the same choice except for bones
    nearly parallel to the image, where perspective moves the split point). When the ray passes
    farther than ``L`` from the parent (no real root) the closest point of the ray is taken.

    Returns:
        joints, the signs used ``(B,)`` and the length shortfall ``(B,)`` (metres, 0 = length met).
    """
    if signs is None and target_dz_m is None:
        raise ValueError("give signs or target_dz_m")
    rays = np.concatenate([np.asarray(n, dtype=np.float64), np.ones((len(n), 1))], axis=1)
    out = np.zeros((len(n), 3))
    out[root] = root_depth * rays[root]
    short = np.zeros(len(bones))
    used = np.ones(len(bones), dtype=np.int64)
    for b, (p, c) in enumerate(bones):
        r, P, L = rays[c], out[p], float(lengths_m[b])
        rr, rp = float(r @ r), float(r @ P)
        disc = rp * rp - rr * (float(P @ P) - L * L)
        if disc < 0:
            t = rp / rr
            short[b] = float(np.linalg.norm(t * r - P)) - L
            ref = target_dz_m if target_dz_m is not None else signs
            used[b] = 1 if ref[b] >= 0 else -1
        else:
            far, near = (rp + np.sqrt(disc)) / rr, (rp - np.sqrt(disc)) / rr
            if target_dz_m is not None:
                want = P[2] + float(target_dz_m[b])
                used[b] = 1 if abs(far - want) <= abs(near - want) else -1
            else:
                used[b] = 1 if signs[b] >= 0 else -1
            t = far if used[b] > 0 else near
        out[c] = t * r
    return out, used, short


# --------------------------------------------------------------------------- the whole lift


@dataclass
class LiftResult:
    """Output of :func:`lift`.

    Attributes:
        joints_3d_cam: ``(J, 3)`` metres, OpenCV frame of the input camera.
        root_depth: pelvis depth along its ray, metres.
        lengths_m: ``(B,)`` bone lengths used, metres.
        dz_factorised: ``(B,)`` signed relative depths from the factorisation (metres, weak perspective).
        signs: ``(B,)`` +1 (child farther than parent) / -1, the weak-perspective decision.
        sign_source: per bone, ``"initial"`` (unambiguous in the input view), ``"view+k"`` /
            ``"view-k"`` (borrowed from the synthetic view at that offset) or ``"factorisation"``.
        ambiguous_initial: ``(B,)`` bool, the set ``G`` of the input view.
        views_used: offsets of the synthetic views consumed (factorisation and borrowing).
        length_shortfall: ``(B,)`` metres by which a bone could not reach its length (0 = met).
    """

    joints_3d_cam: np.ndarray
    root_depth: float
    lengths_m: np.ndarray
    dz_factorised: np.ndarray
    signs: np.ndarray
    sign_source: list[str]
    ambiguous_initial: np.ndarray
    views_used: list[int] = field(default_factory=list)
    length_shortfall: np.ndarray | None = None


@dataclass
class _View:
    offset: int
    observed: np.ndarray   # (J, 2) root-centred synthetic skeleton, scaled to the initial view
    rotation: np.ndarray   # initial-to-view rotation
    current: np.ndarray    # the same after the perspective correction of the last pass


def _factorised_lengths(n: np.ndarray, fact: Sequence[_View], bones: np.ndarray, model_lengths_m: np.ndarray,
                        length_source: str, length_clip: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, float]:
    """Step 1 of :func:`lift`: factorised depths ``dz``, normalised bone lengths ``ln`` and the root depth ``Z``."""
    dz, ln = factorise_depths(n, [v.current for v in fact], [v.rotation for v in fact], bones)
    Z = root_depth_for_lengths(ln, model_lengths_m)
    if length_source == "model":
        ln = model_lengths_m / Z
    else:
        ln = np.clip(ln, length_clip[0] * model_lengths_m / Z, length_clip[1] * model_lengths_m / Z)
    ln = np.maximum(ln, np.linalg.norm(bone_vectors_2d(n, bones), axis=1))
    return dz, ln, Z


def _resolve_signs(n: np.ndarray, ln: np.ndarray, dz: np.ndarray, bones: np.ndarray, view: int, views: list[_View],
                   take_view: Callable[[np.ndarray], bool] | None, limits: BoneAngleLimits | None, n_views: int,
                   tol_deg: float) -> tuple[np.ndarray, list[str], ViewAmbiguity]:
    """Steps 2-3 of :func:`lift`: depth signs from the initial view, else borrowed from the synthetic views in order.

    ``take_view(n)`` appends the next synthetic view to ``views`` (False when there is none); None:
    use only the views already taken (passes after the first). Returns the signs, each bone's sign
    source and the initial view's ambiguity.
    """
    cand0 = bone_candidates(bone_vectors_2d(n, bones), ln)
    amb0 = ambiguous_parts(cand0, body_to_view_rotation(view, n_views), limits, tol_deg)
    signs = np.where(dz >= 0, 1, -1)
    source = ["factorisation"] * len(bones)
    for b in np.flatnonzero(~amb0.ambiguous):
        if amb0.sign[b] != 0:
            signs[b] = amb0.sign[b]
        source[b] = "initial"
    pending = amb0.ambiguous.copy()
    k = 0
    while pending.any():
        if k >= len(views) and (take_view is None or not take_view(n)):
            break
        sv = views[k]
        k += 1
        cand = bone_candidates(bone_vectors_2d(sv.current, bones), ln)
        amb = ambiguous_parts(cand, body_to_view_rotation(view + sv.offset, n_views), limits, tol_deg)
        lent = borrow_signs(pending, cand0, amb, sv.rotation)
        for b in np.flatnonzero(lent):
            signs[b] = lent[b]
            source[b] = f"view{sv.offset:+d}"
            pending[b] = False
    return signs, source, amb0


def _correct_for_perspective(n_obs: np.ndarray, joints_v: np.ndarray, views: list[_View], Z: float, root: int,
                             bones: np.ndarray) -> np.ndarray:
    """Step 4 of :func:`lift`: weak-perspective equivalents of the observations with the depths just found.

    Returns the corrected initial view; updates each synthetic view's ``current``.
    """
    rel = joints_v - joints_v[root]
    n = n_obs * (joints_v[:, 2:3] / Z)
    for sv in views:
        depth = Z + (rel @ sv.rotation.T)[:, 2:3]
        corrected = sv.observed * (depth / Z)
        sv.current = corrected * scale_view(corrected, n, bones)
    return n


def lift(pixels: np.ndarray, K: np.ndarray, view: int, synthetic_views: Iterable[tuple[int, np.ndarray]],
         bones: np.ndarray, model_lengths_m: np.ndarray, limits: BoneAngleLimits | None = None, *,
         n_views: int = N_VIEWS, root: int = 0, n_factorisation_views: int = 8, tol_deg: float = 30.0,
         length_source: str = "factorised", length_clip: tuple[float, float] = (0.6, 1.6),
         perspective_passes: int = 2, up: np.ndarray | None = None) -> LiftResult:
    """3D pose from the initial 2D pose and synthetic views (module docstring, steps 0-4).

    Args:
        pixels: ``(J, 2)`` initial-view joints, pixels.
        K: 3x3 intrinsics of the input camera.
        view: view class of the input (0..n_views-1).
        synthetic_views: ``(offset, skeleton (J, 2))`` pairs in the order to use them (e.g. the
            cascade's, nearest first); skeletons in any scale and translation, image axes (y
            down). May be a lazy iterator: it is consumed only as far as needed.
        bones: ``(B, 2)``.
        model_lengths_m: ``(B,)`` 3D model bone lengths (metres) that fix the metric scale.
        limits: kinematic limits (None: none).
        n_views: views on the circle.
        root: root joint.
        n_factorisation_views: synthetic views used by the factorisation (the first ones).
        tol_deg: ambiguity tolerance of :func:`ambiguous_parts`.
        length_source: ``"factorised"`` (bone lengths from the factorisation, scaled to the
            model's total size and clipped to ``length_clip`` times the model's) or ``"model"``.
        length_clip: see above.
        perspective_passes: passes of the weak-perspective solution; after each one the 2D
            views are corrected for perspective with the reconstructed depths (the synthetic
            views are taken as seen from the input camera's distance) and the factorisation and
            borrowing are repeated on the views already consumed. 1 = no correction.
        up: the world's up in the input camera's frame (:func:`camera_up`: elevation and roll); None:
            a level camera.
    """
    if length_source not in ("factorised", "model"):
        raise ValueError(f"length_source={length_source!r} must be 'factorised' or 'model'")
    model_lengths_m = np.asarray(model_lengths_m, dtype=np.float64)
    n_obs, R_c = centre_on_root(pixels, K, root, up)
    n_obs = n_obs - n_obs[root]
    it: Iterator[tuple[int, np.ndarray]] = iter(synthetic_views)
    views: list[_View] = []

    def take_view(reference: np.ndarray) -> bool:
        try:
            off, skel = next(it)
        except StopIteration:
            return False
        sk = np.asarray(skel, dtype=np.float64)
        sk = sk - sk[root]
        sk = sk * scale_view(sk, n_obs, bones)
        sk_now = sk * scale_view(sk, reference, bones)
        views.append(_View(int(off), sk, relative_view_rotation(int(off), n_views), sk_now))
        return True

    n = n_obs
    joints_v = None
    for pass_ in range(max(1, perspective_passes)):
        if pass_ == 0:
            while len(views) < n_factorisation_views and take_view(n):
                pass
        dz, ln, Z = _factorised_lengths(n, views[:n_factorisation_views], bones, model_lengths_m, length_source,
                                        length_clip)
        signs, source, amb0 = _resolve_signs(n, ln, dz, bones, view, views, take_view if pass_ == 0 else None,
                                             limits, n_views, tol_deg)
        target = signs * depth_magnitudes(bone_vectors_2d(n, bones), ln) * Z
        joints_v, _, short = reconstruct_perspective(n_obs, bones, ln * Z, None, Z, root, target)
        if pass_ + 1 < perspective_passes:
            n = _correct_for_perspective(n_obs, joints_v, views, Z, root, bones)
    assert joints_v is not None
    return LiftResult(joints_3d_cam=joints_v @ R_c, root_depth=Z, lengths_m=ln * Z, dz_factorised=dz * Z,
                      signs=signs, sign_source=source, ambiguous_initial=amb0.ambiguous,
                      views_used=[v.offset for v in views], length_shortfall=short)
