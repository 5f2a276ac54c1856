"""Pictorial-structure inference with paper A's self-occlusion step (estimator A's 2D front end).

Paper A, section 3.1 ("Mixture of Pictorial Structures", "Self-Occlusion Reasoning for MoPS").
This module is the *inference* half of the 2D front end: given one score map per part (any float
map, e.g. the part detector's log-score maps, shape ``(J, h, w)``) and a tree of quadratic
springs, it finds the maximum-sum configuration, optionally after the paper's self-occlusion
step. numpy only (no torch, no bpy).

Frames and units: everything is in **map cells**: ``x`` = column (right), ``y`` = row (down),
``(0, 0)`` = centre of the top-left cell (OpenCV convention); locations are written ``(x, y)``.
Converting to image pixels (stride, crop offset) is the caller's job.

Objective (paper A eq. 1 with one mixture type per part, Felzenszwalb-Huttenlocher springs)::

    S(L) = sum_i u * s_i(l_i)  -  sum_{edges a -> c} [ wx_c (dx - mx_c)^2 + wy_c (dy - my_c)^2 ]

with ``(dx, dy) = l_c - l_a`` (child minus parent, cells), ``(mx_c, my_c)`` the spring's mean
offset, ``(wx_c, wy_c) >= 0`` its precisions (1/cell^2; ``w = 1 / (2 var)`` makes the spring the
Gaussian log-density up to a constant) and ``u`` = ``unary_weight``.

Max-sum over the tree: the message of a child ``c`` to its parent is the generalised distance
transform (:func:`generalized_distance_transform`) of ``B_c = u s_c + sum(messages of c's
children)``, computed leaves first (all parts of one depth in one batch); the root takes the
argmax of its ``B``; the others are placed by backtracking the stored argmax maps. The result is
an exact maximiser of ``S`` over all cell configurations (tested against enumeration).

Distance transform, ``msg(p) = max_q f(q) - wx (qx - px - mx)^2 - wy (qy - py - my)^2``, is
separable: along rows (x) first, then along columns (y). Two exact 1-D solvers:

* ``"envelope"``: Felzenszwalb & Huttenlocher's O(n) lower-envelope algorithm, written for the
  max: with ``a_q = f(q) - w q^2``, ``max_q f(q) - w (q - t)^2 = max_q (a_q + 2 w q t) - w t^2`` at
  ``t = p + m``, the upper envelope of lines of increasing slope. The stack algorithm runs for
  every line (all rows of all maps of a batch) at once; Python loops over the n cells of a line
  only. The queries are located in the envelopes with one ``searchsorted``. ``-inf`` cells are
  never pushed.
* ``"dense"``: for every query ``p``, ``max_q f(q) + K[p, q]`` with the precomputed spring kernel
  ``K`` (numpy broadcasting, O(n^2) per line, exact: every ``q`` of the line, no window).

``"auto"`` (default) takes ``dense`` while a batch needs at most 2**22 kernel entries (maps up to
about 90 cells a side) and ``envelope`` above; dense is faster at these sizes (numbers below).
Both agree with a 2-D brute force (tests); the returned argmax always attains the maximum.
A line whose cells are all ``-inf`` has value ``-inf`` and, by definition, the argmax the
spring predicts, ``clip(round(p + m), 0, n - 1)``; so an all ``-inf`` map sends ``-inf``.

Self-occlusion step — our reading of paper A (quotes are the paper's):

1. "for each part i, select k pixels with maximum scores" (``k = 5``; ``-inf`` cells are never
   selected; ties go to the lower flat index ``y * w + x``).
2. "obtain its bounding box representing the candidate result of the part": the bounding box of
   the selected cells, each cell a unit square, **padded by the part radius** ``r`` on every side
   and clipped to the map: ``[min x - 0.5 - r, max x + 0.5 + r] x [min y - 0.5 - r, max y + 0.5 + r]``.
   The top-k cells of a sharp detector only mark the joint; the padding gives the box the extent
   of the body part around it. ``r`` (``part_radius``, cells) defaults to a quarter of the median
   spring length ``|m|`` of the model, at least 1 cell.
3. "find the maximum overlapping ratio of other parts with part i; if it exceeds a threshold
   sigma": the ratio of two boxes is the **intersection over the smaller area**
   ``|B_i n B_j| / min(|B_i|, |B_j|)`` (symmetric, 1 when one box holds the other), ``sigma = 0.15``.
   Only pairs **not adjacent** in the tree (neither is the other's parent) are examined: adjacent
   parts touch by construction and are coupled by their spring already. Every non-adjacent pair
   above sigma is examined (the paper names the maximum; a part covered by two others is then
   handled for both, the maximum included).
4. "if the score in the location p is smaller than the score of the pixel surrounded by the
   overlapping region, then handle this part i as an occluded part at the pixel p". The overlap
   region ``R`` is the set of cells whose centres lie in ``B_i n B_j``. Two readings are offered:

   * ``occlusion_rule="part"`` (default): of the two parts, the one whose best score inside ``R``
     is lower is occluded (ties: the lower mean top-k score, then the higher index) — at every
     cell of ``R``;
   * ``occlusion_rule="pixel"``: at each cell ``p`` of ``R``, the part with the lower score at
     ``p`` is occluded at ``p`` (ties: the higher index), a winner-take-all split of ``R``.

   The occluded part's scores at its occluded cells become ``-inf`` (paper eq. 2). All boxes and
   decisions come from the input maps; the masks are applied together afterwards.
5. "we break the spring, which might be constructed between non-adjacent parts due to
   self-occlusion": a tree has no spring between non-adjacent parts. What couples two of them
   under self-occlusion is shared image evidence: both score high on the same cells (the score
   "traverses to the wrong parent"), an implicit edge that violates the tree's independence
   assumption. **Breaking** that edge is step 4's masking: afterwards the occluded part cannot
   use the shared cells, the two local scores are independent and plain tree max-sum applies.
   The tree's springs are kept — they place the occluded part. :attr:`PSResult.broken_edges`
   lists each broken implicit edge as ``(occluded part, occluding part)``.

A part whose map is all ``-inf`` (as given, or after masking) gets a zero unary (no evidence): its
location is the one its springs predict (for a leaf: its parent's location plus the spring mean,
rounded and clipped to the map; otherwise its children pull too) and it is flagged occluded.

Usage::

    import numpy as np
    from pipeline.selfocc.front_end.pictorial import PictorialModel, infer

    model = PictorialModel.fit(train_joints_cells)       # (N, 15, 2) cells, HumanEva-15 order
    np.savez("ps_model.npz", **model.to_arrays())
    model = PictorialModel.from_arrays(np.load("ps_model.npz"))
    res = infer(log_score_maps, model)                   # (15, h, w) float maps
    res.joints        # (15, 2) cells (x, y)
    res.occluded      # (15,) bool
    res.broken_edges  # [(occluded, occluder), ...]

    # a model over part of the tree, e.g. for a 3-joint chain:
    leg = model.subtree(["l_hip", "l_knee", "l_ankle"])

Timing (``python -m pipeline.selfocc.pictorial``: 15 random maps, HumanEva-15 tree, step on;
2-core machine shared with renders, load average about 8; CPU time per ``infer``):
32x32: 4.4 ms (dense, the default), 17.6 ms (envelope); 64x64: 16.6 ms (dense, the default),
47.8 ms (envelope). Wall time was 1.5x those under that load.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

Method = Literal["auto", "dense", "envelope"]
OcclusionRule = Literal["part", "pixel"]

_DENSE_MAX_ENTRIES = 1 << 22


# --------------------------------------------------------------------------- distance transform


def _check_weight(value: float, name: str) -> float:
    w = float(value)
    if not np.isfinite(w) or w < 0.0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return w


def _spring_prediction(t: np.ndarray, n: int) -> np.ndarray:
    return np.clip(np.rint(t), 0, n - 1).astype(np.int64)


def _lines_dense(F: np.ndarray, w: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """1-D transform along the last axis; ``F`` (B, R, n), ``w``/``m`` (B,). Exact, O(n^2) a line."""
    n = F.shape[-1]
    cells = np.arange(n, dtype=np.float64)
    t = cells[None, :] + m[:, None]  # (B, n): query centres p + m
    K = -w[:, None, None] * (cells[None, None, :] - t[:, :, None]) ** 2  # (B, p, q)
    vals = F[:, :, None, :] + K[:, None, :, :]  # (B, R, p, q)
    arg = np.argmax(vals, axis=-1)
    val = np.take_along_axis(vals, arg[..., None], axis=-1)[..., 0]
    dead = ~np.isfinite(F).any(axis=-1)  # (B, R): all -inf lines
    if dead.any():
        pred = np.broadcast_to(_spring_prediction(t, n)[:, None, :], arg.shape)
        arg = np.where(dead[..., None], pred, arg)
    return val, arg.astype(np.int64)


def _lines_envelope(F: np.ndarray, w: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """1-D transform along the last axis by the F&H envelope, vectorised over all lines."""
    B, R0, n = F.shape
    L = F.reshape(B * R0, n)
    wl = np.repeat(w, R0)
    ml = np.repeat(m, R0)
    cells = np.arange(n, dtype=np.float64)
    t_all = cells[None, :] + ml[:, None]  # (R, n), increasing along each line
    val = np.full(L.shape, -np.inf)
    arg = _spring_prediction(t_all, n)

    flat = wl == 0.0  # no spring along this axis: every query gets the line's maximum
    if flat.any():
        fi = np.nonzero(flat)[0]
        best = np.argmax(L[fi], axis=1)
        ok = np.isfinite(L[fi, best])
        val[fi[ok]] = L[fi[ok], best[ok]][:, None]
        arg[fi[ok]] = best[ok][:, None]

    lines = np.nonzero(~flat)[0]
    if lines.size:
        Fl = L[lines]
        finite = np.isfinite(Fl)
        wq = wl[lines]
        tl = t_all[lines]
        Rl = lines.size
        a = Fl - wq[:, None] * cells[None, :] ** 2  # intercepts of the lines a_q + 2 w q t
        v = np.zeros((Rl, n), dtype=np.int64)  # envelope stacks (cell indices)
        z = np.full((Rl, n + 1), np.inf)  # z[r, j]: left end of stack entry j
        top = np.full(Rl, -1, dtype=np.int64)
        for q in range(n):
            act = np.nonzero(finite[:, q])[0]
            if act.size == 0:
                continue
            s = np.full(act.size, -np.inf)
            pending = np.nonzero(top[act] >= 0)[0]
            while pending.size:
                r = act[pending]
                tr = top[r]
                vt = v[r, tr]
                si = (a[r, vt] - a[r, q]) / (2.0 * wq[r] * (q - vt))  # where line q overtakes line vt
                s[pending] = si
                pop = (si <= z[r, tr]) & (tr > 0)  # the bottom entry (z = -inf) never pops
                top[r[pop]] -= 1
                pending = pending[pop]
            empty = top[act] < 0
            top[act] += 1
            v[act, top[act]] = q
            z[act, top[act]] = np.where(empty, -np.inf, s)
        alive = top >= 0
        # locate each query t in its line's envelope: j = number of boundaries z[1..top] <= t
        lo = float(tl.min()) - 1.0
        hi = float(tl.max()) + 1.0
        bounds = z[:, 1:].copy()
        bounds[np.arange(n)[None, :] >= top[:, None]] = hi  # beyond the stack top
        bounds = np.clip(bounds, lo, hi)
        span = hi - lo + 2.0  # rows offset so that the flattened boundaries stay sorted
        offs = np.arange(Rl, dtype=np.float64)[:, None] * span
        j = np.searchsorted((bounds + offs).ravel(), (tl + offs).ravel(), side="right").reshape(Rl, n)
        j -= np.arange(Rl)[:, None] * n
        j = np.clip(j, 0, np.maximum(top, 0)[:, None])
        best = np.take_along_axis(v, j, axis=1)
        bv = np.take_along_axis(Fl, best, axis=1) - wq[:, None] * (best - tl) ** 2
        keep = lines[alive]
        val[keep] = bv[alive]
        arg[keep] = best[alive]
    return val.reshape(B, R0, n), arg.reshape(B, R0, n)


def _lines(F: np.ndarray, w: np.ndarray, m: np.ndarray, method: Method) -> tuple[np.ndarray, np.ndarray]:
    if method == "auto":
        B, R, n = F.shape
        method = "dense" if B * R * n * n <= _DENSE_MAX_ENTRIES else "envelope"
    if method == "dense":
        return _lines_dense(F, w, m)
    if method == "envelope":
        return _lines_envelope(F, w, m)
    raise ValueError(f"method must be 'auto', 'dense' or 'envelope', got {method!r}")


def _gdt_batch(
    S: np.ndarray, wx: np.ndarray, wy: np.ndarray, mx: np.ndarray, my: np.ndarray, method: Method = "auto"
) -> tuple[np.ndarray, np.ndarray]:
    """Distance transforms of a batch ``S`` (B, h, w), per-map springs (B,); flat argmax (B, h, w)."""
    B, _h, w = S.shape
    row_val, row_arg = _lines(S, wx, mx, method)  # along x, for every source row qy
    col_val, col_arg = _lines(np.ascontiguousarray(row_val.transpose(0, 2, 1)), wy, my, method)  # (B, x, y)
    val = col_val.transpose(0, 2, 1)
    qy = col_arg.transpose(0, 2, 1)  # (B, py, px)
    px = np.broadcast_to(np.arange(w)[None, None, :], qy.shape)
    qx = row_arg[np.arange(B)[:, None, None], qy, px]
    return np.ascontiguousarray(val), qy * w + qx


def _check_maps(a: np.ndarray, name: str) -> None:
    if np.isnan(a).any() or (a == np.inf).any():
        raise ValueError(f"{name} must not contain NaN or +inf (use -inf for impossible cells)")


def generalized_distance_transform(
    score: np.ndarray,
    weight_x: float,
    weight_y: float,
    mean: tuple[float, float],
    method: Method = "auto",
) -> tuple[np.ndarray, np.ndarray]:
    """Max-sum message through a quadratic spring (Felzenszwalb & Huttenlocher's distance transform).

    ``msg[py, px] = max_q score[qy, qx] - wx (qx - px - mx)^2 - wy (qy - py - my)^2``, in map cells
    (``x`` = column, ``y`` = row). With ``score`` a child's (belief) map and ``mean`` the spring's
    mean offset child - parent, ``msg`` is the child's message to its parent at parent location p.

    Args:
        score: (h, w) float map; ``-inf`` cells allowed; NaN and ``+inf`` refused.
        weight_x, weight_y: spring precisions ``wx, wy >= 0`` (1/cell^2).
        mean: ``(mx, my)`` mean offset, cells (any finite reals).
        method: ``"auto"``, ``"dense"`` or ``"envelope"`` (module docstring; all exact).

    Returns:
        ``(msg, argmax)``: ``msg`` (h, w) float64, ``argmax`` (h, w) int64 flat index
        ``qy * w + qx`` of a maximiser. Where ``msg`` is ``-inf`` (an all ``-inf`` map) the
        argmax is the spring's prediction ``clip(round(p + m))``.
    """
    f = np.asarray(score, dtype=np.float64)
    if f.ndim != 2 or f.shape[0] < 1 or f.shape[1] < 1:
        raise ValueError(f"score must be a non-empty 2-D (h, w) map, got shape {f.shape}")
    _check_maps(f, "score")
    wx = _check_weight(weight_x, "weight_x")
    wy = _check_weight(weight_y, "weight_y")
    mm = np.asarray(mean, dtype=np.float64)
    if mm.shape != (2,) or not np.all(np.isfinite(mm)):
        raise ValueError(f"mean must be a finite (mx, my) pair, got {mean!r}")
    val, arg = _gdt_batch(f[None], np.array([wx]), np.array([wy]), mm[:1], mm[1:], method)
    return val[0], arg[0]


# --------------------------------------------------------------------------- tree model


def humaneva15_tree() -> tuple[list[str], list[int]]:
    """Joint names and parent indices of ``datagen/skeletons/humaneva15.json`` (root: pelvis, -1)."""
    from datagen.mocap import load_target

    t = load_target("humaneva15")
    return list(t.joint_names), list(t.parents)


def _check_parents(parents: Sequence[int]) -> tuple[int, ...]:
    p = tuple(int(x) for x in parents)
    n = len(p)
    if n < 1:
        raise ValueError("parents must name at least one joint")
    roots = [i for i, x in enumerate(p) if x < 0]
    if len(roots) != 1:
        raise ValueError(f"parents must have exactly one root (-1), got {len(roots)}: {p}")
    for i, x in enumerate(p):
        if x >= n or x == i:
            raise ValueError(f"parents[{i}] = {x} is not a valid parent index for {n} joints")
    for i in range(n):
        steps, j = 0, i
        while p[j] >= 0:
            j = p[j]
            steps += 1
            if steps > n:
                raise ValueError(f"parents contain a cycle through joint {i}: {p}")
    return p


@dataclass(eq=False)
class PictorialModel:
    """A tree of quadratic springs over the parts, in map cells.

    Attributes:
        parents: (J,) parent index of each joint, ``-1`` for the single root.
        mean: (J, 2) float64, mean offset child - parent ``(mx, my)`` (cells) of the spring that
            ends at each joint; the root's row is unused and stored as 0.
        precision: (J, 2) float64, that spring's precisions ``(wx, wy) >= 0`` (1/cell^2,
            ``w = 1 / (2 var)``); the root's row is unused and stored as 0.
        joint_names: (J,) unique names (default ``joint0 ..``).
    """

    parents: tuple[int, ...]
    mean: np.ndarray
    precision: np.ndarray
    joint_names: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        self.parents = _check_parents(self.parents)
        J = len(self.parents)
        mean = np.array(self.mean, dtype=np.float64)
        prec = np.array(self.precision, dtype=np.float64)
        if mean.shape != (J, 2):
            raise ValueError(f"mean must have shape ({J}, 2), got {mean.shape}")
        if prec.shape != (J, 2):
            raise ValueError(f"precision must have shape ({J}, 2), got {prec.shape}")
        if not np.all(np.isfinite(mean)):
            raise ValueError("mean must be finite")
        if not np.all(np.isfinite(prec)) or (prec < 0).any():
            raise ValueError("precision must be finite and >= 0")
        mean[self.root] = 0.0
        prec[self.root] = 0.0
        self.mean, self.precision = mean, prec
        names = tuple(str(s) for s in self.joint_names) or tuple(f"joint{i}" for i in range(J))
        if len(names) != J:
            raise ValueError(f"joint_names must have {J} entries, got {len(names)}")
        if len(set(names)) != J:
            raise ValueError(f"joint_names must be unique, got {names}")
        self.joint_names = names

    @property
    def n_joints(self) -> int:
        """Number of parts ``J``."""
        return len(self.parents)

    @property
    def root(self) -> int:
        """Index of the root part."""
        return self.parents.index(-1)

    @property
    def depth(self) -> np.ndarray:
        """(J,) int64, number of edges from the root."""
        d = np.zeros(self.n_joints, dtype=np.int64)
        for i in range(self.n_joints):
            j = i
            while self.parents[j] >= 0:
                j = self.parents[j]
                d[i] += 1
        return d

    def adjacent(self, i: int, j: int) -> bool:
        """True when parts ``i`` and ``j`` share a spring (one is the other's parent)."""
        return self.parents[i] == j or self.parents[j] == i

    def index(self, joint: int | str) -> int:
        """Index of a joint given by index or name."""
        if isinstance(joint, str):
            if joint not in self.joint_names:
                raise ValueError(f"unknown joint name {joint!r}; known: {', '.join(self.joint_names)}")
            return self.joint_names.index(joint)
        i = int(joint)
        if not 0 <= i < self.n_joints:
            raise ValueError(f"joint index {i} out of range 0..{self.n_joints - 1}")
        return i

    def subtree(self, joints: Sequence[int | str]) -> PictorialModel:
        """The model restricted to ``joints`` (indices or names; the new order is the given order).

        The joints must form one connected sub-tree: exactly one of them has its parent outside
        the set (it becomes the root); every other keeps its spring to its parent.
        """
        idx = [self.index(j) for j in joints]
        if not idx or len(set(idx)) != len(idx):
            raise ValueError(f"joints must be a non-empty list without repeats, got {list(joints)}")
        pos = {j: k for k, j in enumerate(idx)}
        parents = [pos.get(self.parents[j], -1) for j in idx]
        if sum(p < 0 for p in parents) != 1:
            raise ValueError(f"joints {list(joints)} do not form one connected sub-tree of the model")
        return PictorialModel(
            parents=tuple(parents),
            mean=self.mean[idx],
            precision=self.precision[idx],
            joint_names=tuple(self.joint_names[j] for j in idx),
        )

    @classmethod
    def fit(
        cls,
        joints: np.ndarray,
        visible: np.ndarray | None = None,
        min_var: float = 0.25,
        *,
        parents: Sequence[int] | None = None,
        joint_names: Sequence[str] | None = None,
    ) -> PictorialModel:
        """Gaussian maximum-likelihood springs from example poses.

        Per edge (parent a, child c), over the samples where both ends are visible and finite:
        mean offset ``m = mean(x_c - x_a)`` (cells), ML variance per axis ``var = mean((d - m)^2)``
        clamped below at ``min_var`` (cells^2), precision ``w = 1 / (2 var)``.

        Args:
            joints: (N, J, 2) joint locations in map cells ``(x, y)``.
            visible: (N, J) bool, or None (all visible); invisible joints are ignored.
            min_var: lower bound of each variance, cells^2 (> 0; default a quarter cell^2).
            parents, joint_names: the tree; default the HumanEva-15 tree (:func:`humaneva15_tree`).

        Raises:
            ValueError: bad shapes or values (naming the argument), or an edge with fewer than two
                usable samples (naming the edge).
        """
        if parents is None:
            names15, parents = humaneva15_tree()
            joint_names = names15 if joint_names is None else joint_names
        par = _check_parents(parents)
        J = len(par)
        x = np.asarray(joints, dtype=np.float64)
        if x.ndim != 3 or x.shape[1:] != (J, 2):
            raise ValueError(f"joints must have shape (N, {J}, 2), got {x.shape}")
        if visible is None:
            vis = np.ones(x.shape[:2], dtype=bool)
        else:
            vis = np.asarray(visible)
            if vis.shape != x.shape[:2]:
                raise ValueError(f"visible must have shape {x.shape[:2]}, got {vis.shape}")
            vis = vis.astype(bool)
        mv = float(min_var)
        if not np.isfinite(mv) or mv <= 0:
            raise ValueError(f"min_var must be a finite number > 0, got {min_var!r}")
        names = tuple(joint_names) if joint_names is not None else tuple(f"joint{i}" for i in range(J))
        if len(names) != J:
            raise ValueError(f"joint_names must have {J} entries, got {len(names)}")
        vis = vis & np.isfinite(x).all(axis=2)
        mean = np.zeros((J, 2))
        prec = np.zeros((J, 2))
        for c, a in enumerate(par):
            if a < 0:
                continue
            ok = vis[:, c] & vis[:, a]
            if ok.sum() < 2:
                raise ValueError(
                    f"edge {names[a]} -> {names[c]} has {int(ok.sum())} usable samples in joints/visible; need >= 2"
                )
            d = x[ok, c] - x[ok, a]
            mean[c] = d.mean(axis=0)
            var = np.maximum(((d - mean[c]) ** 2).mean(axis=0), mv)
            prec[c] = 1.0 / (2.0 * var)
        return cls(parents=par, mean=mean, precision=prec, joint_names=names)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain arrays for ``np.savez``: ``parents`` (J,) int64, ``mean`` / ``precision`` (J, 2)
        float64, ``joint_names`` (J,) unicode (loads without pickle)."""
        return {
            "parents": np.asarray(self.parents, dtype=np.int64),
            "mean": self.mean.copy(),
            "precision": self.precision.copy(),
            "joint_names": np.asarray(self.joint_names, dtype=np.str_),
        }

    @classmethod
    def from_arrays(cls, d: Mapping[str, np.ndarray]) -> PictorialModel:
        """Inverse of :meth:`to_arrays` (also takes an ``np.load`` result); errors name the field."""
        for key in ("parents", "mean", "precision"):
            if key not in d:
                raise ValueError(f"pictorial model arrays lack the field {key!r}")
        parents = np.asarray(d["parents"])
        if (
            parents.ndim != 1
            or not np.issubdtype(parents.dtype, np.number)
            or not np.all(np.isfinite(parents))
            or np.any(parents != np.round(parents))
        ):
            raise ValueError(f"parents must be a 1-D array of integers, got {parents!r}")
        names = tuple(str(s) for s in np.asarray(d["joint_names"]).tolist()) if "joint_names" in d else ()
        return cls(
            parents=tuple(int(p) for p in parents),
            mean=np.asarray(d["mean"], dtype=np.float64),
            precision=np.asarray(d["precision"], dtype=np.float64),
            joint_names=names,
        )

    def value(self, unaries: np.ndarray, joints: np.ndarray, unary_weight: float = 1.0) -> float:
        """Objective ``S`` of one configuration.

        Args:
            unaries: (J, h, w) maps.
            joints: (J, 2) integer cells ``(x, y)``.
            unary_weight: factor ``u`` on the unaries.
        """
        p = np.asarray(joints).astype(np.int64)
        total = float(unary_weight) * float(unaries[np.arange(self.n_joints), p[:, 1], p[:, 0]].sum())
        for c, a in enumerate(self.parents):
            if a >= 0:
                d = p[c] - p[a] - self.mean[c]
                total -= float(self.precision[c] @ (d * d))
        return total


# --------------------------------------------------------------------------- self-occlusion step


@dataclass
class OcclusionStep:
    """Outcome of :func:`self_occlusion_step` (map cells).

    Attributes:
        maps: (J, h, w) the score maps with each occluded part's occluded cells set to ``-inf``.
        boxes: (J, 4) part boxes ``(x0, y0, x1, y1)`` (continuous; NaN: the part has no finite cell).
        overlap: (J, J) intersection over the smaller box area (symmetric, diagonal 0).
        occluded: (J,) bool, the parts that lost at least one examined pair.
        broken_edges: ``(occluded, occluder)`` pairs whose implicit coupling was broken.
    """

    maps: np.ndarray
    boxes: np.ndarray
    overlap: np.ndarray
    occluded: np.ndarray
    broken_edges: list[tuple[int, int]]


def default_part_radius(model: PictorialModel) -> float:
    """Box padding in cells: a quarter of the median spring length ``|mean|``, at least 1."""
    lengths = [float(np.hypot(*model.mean[c])) for c, a in enumerate(model.parents) if a >= 0]
    return max(1.0, 0.25 * float(np.median(lengths))) if lengths else 1.0


def _top_k_boxes(S: np.ndarray, k: int, r: float) -> tuple[np.ndarray, np.ndarray]:
    """Boxes of the top-k finite cells of each map (ties: lower flat index) and their mean score."""
    J, h, w = S.shape
    flat = S.reshape(J, -1)
    kk = min(k, flat.shape[1])
    thr = -np.partition(-flat, kk - 1, axis=1)[:, kk - 1]  # k-th largest value of each map
    above = flat > thr[:, None]
    tie = flat == thr[:, None]
    need = kk - above.sum(axis=1)
    sel = above | (tie & (np.cumsum(tie, axis=1) <= need[:, None]))
    sel &= np.isfinite(flat)
    ys, xs = np.divmod(np.arange(h * w), w)
    boxes = np.full((J, 4), np.nan)
    has = sel.any(axis=1)
    big = np.iinfo(np.int64).max
    x0 = np.where(sel, xs, big).min(axis=1)
    y0 = np.where(sel, ys, big).min(axis=1)
    x1 = np.where(sel, xs, -1).max(axis=1)
    y1 = np.where(sel, ys, -1).max(axis=1)
    bx = np.stack(
        [
            np.maximum(x0 - 0.5 - r, -0.5),
            np.maximum(y0 - 0.5 - r, -0.5),
            np.minimum(x1 + 0.5 + r, w - 0.5),
            np.minimum(y1 + 0.5 + r, h - 0.5),
        ],
        axis=1,
    )
    boxes[has] = bx[has]
    with np.errstate(invalid="ignore"):
        topmean = np.where(has, np.where(sel, flat, 0.0).sum(axis=1) / np.maximum(sel.sum(axis=1), 1), -np.inf)
    return boxes, topmean


def _overlap(boxes: np.ndarray) -> np.ndarray:
    """Intersection over the smaller area of every pair of boxes (0 for a missing box, diagonal 0)."""
    x0, y0, x1, y1 = boxes.T
    with np.errstate(invalid="ignore"):
        iw = np.clip(np.minimum(x1[:, None], x1[None, :]) - np.maximum(x0[:, None], x0[None, :]), 0, None)
        ih = np.clip(np.minimum(y1[:, None], y1[None, :]) - np.maximum(y0[:, None], y0[None, :]), 0, None)
        area = (x1 - x0) * (y1 - y0)
        ov = iw * ih / np.minimum(area[:, None], area[None, :])
    ov = np.nan_to_num(ov, nan=0.0)
    np.fill_diagonal(ov, 0.0)
    return ov


def self_occlusion_step(
    score_maps: np.ndarray,
    model: PictorialModel,
    k: int = 5,
    sigma: float = 0.15,
    part_radius: float | None = None,
    occlusion_rule: OcclusionRule = "part",
) -> OcclusionStep:
    """Paper A's self-occlusion reasoning on the score maps (module docstring, steps 1-5).

    Args:
        score_maps: (J, h, w) float maps (``-inf`` allowed), J = ``model.n_joints``.
        model: the tree (which pairs are adjacent; the default radius).
        k: number of top cells per part (>= 1).
        sigma: overlap threshold.
        part_radius: box padding in cells (>= 0); None: :func:`default_part_radius`.
        occlusion_rule: ``"part"`` or ``"pixel"``.
    """
    S = np.asarray(score_maps, dtype=np.float64)
    J, h, w = S.shape
    if occlusion_rule not in ("part", "pixel"):
        raise ValueError(f"occlusion_rule must be 'part' or 'pixel', got {occlusion_rule!r}")
    r = default_part_radius(model) if part_radius is None else float(part_radius)
    boxes, topmean = _top_k_boxes(S, int(k), r)
    overlap = _overlap(boxes)
    mask = np.zeros((J, h, w), dtype=bool)
    occluded = np.zeros(J, dtype=bool)
    broken: list[tuple[int, int]] = []
    cx, cy = np.arange(w), np.arange(h)
    for i, j in zip(*np.nonzero(np.triu(overlap > sigma, 1)), strict=True):
        i, j = int(i), int(j)
        if model.adjacent(i, j):
            continue
        x0, y0 = max(boxes[i, 0], boxes[j, 0]), max(boxes[i, 1], boxes[j, 1])
        x1, y1 = min(boxes[i, 2], boxes[j, 2]), min(boxes[i, 3], boxes[j, 3])
        region = ((cy >= y0) & (cy <= y1))[:, None] & ((cx >= x0) & (cx <= x1))[None, :]
        if not region.any():
            continue
        if occlusion_rule == "part":
            bi, bj = S[i][region].max(), S[j][region].max()
            if bi != bj:
                loser = i if bi < bj else j
            elif topmean[i] != topmean[j]:
                loser = i if topmean[i] < topmean[j] else j
            else:
                loser = j
            losses = [(loser, i + j - loser, region)]
        else:
            losses = [(i, j, region & (S[i] < S[j])), (j, i, region & (S[j] <= S[i]))]
        for loser, winner, cells in losses:
            if cells.any():
                mask[loser] |= cells
                occluded[loser] = True
                broken.append((loser, winner))
    return OcclusionStep(
        maps=np.where(mask, -np.inf, S), boxes=boxes, overlap=overlap, occluded=occluded, broken_edges=broken
    )


# --------------------------------------------------------------------------- inference


@dataclass
class PSResult:
    """Result of :func:`infer` (map cells ``(x, y)``, OpenCV convention).

    Attributes:
        joints: (J, 2) float64 cells ``(x, y)`` of the maximum-sum configuration.
        scores: (J,) the *input* score map of each part at its location (may be ``-inf``).
        occluded: (J,) bool: the part lost an examined pair in the self-occlusion step, or its map
            was all ``-inf`` (as given or after masking) and its springs placed it.
        overlap: (J, J) intersection over the smaller area of the parts' top-k boxes (computed
            with or without the step; symmetric, diagonal 0).
        broken_edges: ``(occluded, occluder)`` pairs broken by the step (empty without the step).
        value: objective ``S`` of ``joints`` on the unaries used (masked; all ``-inf`` maps as 0).
        boxes: (J, 4) part boxes ``(x0, y0, x1, y1)``, cells.
        maps: (J, h, w) the unaries the max-sum used, before ``unary_weight``.
    """

    joints: np.ndarray
    scores: np.ndarray
    occluded: np.ndarray
    overlap: np.ndarray
    broken_edges: list[tuple[int, int]]
    value: float = float("nan")
    boxes: np.ndarray | None = None
    maps: np.ndarray | None = None


def _max_sum(U: np.ndarray, model: PictorialModel, method: Method) -> tuple[np.ndarray, float]:
    """Exact tree max-sum of the unaries ``U`` (J, h, w), each finite somewhere; joints (J, 2) (x, y)."""
    J, _h, w = U.shape
    belief = U.copy()
    argmaps: dict[int, np.ndarray] = {}
    depth = model.depth
    for d in range(int(depth.max()), 0, -1):  # the parts of one depth form one batch
        level = [c for c in range(J) if depth[c] == d]
        msg, arg = _gdt_batch(
            belief[level],
            model.precision[level, 0],
            model.precision[level, 1],
            model.mean[level, 0],
            model.mean[level, 1],
            method,
        )
        for t, c in enumerate(level):
            belief[model.parents[c]] += msg[t]
            argmaps[c] = arg[t].ravel()
    root = model.root
    flat = np.zeros(J, dtype=np.int64)
    flat[root] = int(np.argmax(belief[root]))
    total = float(belief[root].ravel()[flat[root]])
    for c in np.argsort(depth, kind="stable"):  # parents before children
        if c != root:
            flat[c] = argmaps[int(c)][flat[model.parents[c]]]
    ys, xs = np.divmod(flat, w)
    return np.stack([xs, ys], axis=1).astype(np.float64), total


def infer(
    score_maps: np.ndarray,
    model: PictorialModel,
    self_occlusion: bool = True,
    k: int = 5,
    sigma: float = 0.15,
    unary_weight: float = 1.0,
    *,
    part_radius: float | None = None,
    occlusion_rule: OcclusionRule = "part",
    method: Method = "auto",
) -> PSResult:
    """Maximum-sum pose of the pictorial-structure tree, after paper A's self-occlusion step.

    Args:
        score_maps: (J, h, w) float maps, J = ``model.n_joints`` (15 log-score maps for
            HumanEva-15); ``-inf`` allowed, NaN and ``+inf`` refused.
        model: the spring tree, in the maps' cells.
        self_occlusion: run the self-occlusion step (:func:`self_occlusion_step`) first.
        k: top cells per part for its box (paper: 5).
        sigma: overlap threshold (paper: 0.15), in [0, 1).
        unary_weight: factor ``u > 0`` on the unaries relative to the springs.
        part_radius: box padding, cells (None: :func:`default_part_radius`).
        occlusion_rule: ``"part"`` (default) or ``"pixel"`` (module docstring, step 4).
        method: distance-transform solver, ``"auto"``, ``"dense"`` or ``"envelope"``.

    Returns:
        :class:`PSResult`; joints ``(x, y)`` in cells.

    Raises:
        ValueError: a bad argument, named.
    """
    S = np.asarray(score_maps, dtype=np.float64)
    J = model.n_joints
    if S.ndim != 3 or S.shape[0] != J or S.shape[1] < 1 or S.shape[2] < 1:
        raise ValueError(f"score_maps must have shape ({J}, h, w), got {S.shape}")
    _check_maps(S, "score_maps")
    uw = float(unary_weight)
    if not np.isfinite(uw) or uw <= 0:
        raise ValueError(f"unary_weight must be a finite number > 0, got {unary_weight!r}")
    if isinstance(k, bool) or int(k) != k or k < 1:
        raise ValueError(f"k must be an integer >= 1, got {k!r}")
    if not 0.0 <= float(sigma) < 1.0:
        raise ValueError(f"sigma must lie in [0, 1), got {sigma!r}")
    if part_radius is not None and (not np.isfinite(part_radius) or part_radius < 0):
        raise ValueError(f"part_radius must be a finite number >= 0 or None, got {part_radius!r}")
    if method not in ("auto", "dense", "envelope"):
        raise ValueError(f"method must be 'auto', 'dense' or 'envelope', got {method!r}")

    step = self_occlusion_step(S, model, int(k), float(sigma), part_radius, occlusion_rule)
    if self_occlusion:
        maps, occluded, broken = step.maps, step.occluded.copy(), list(step.broken_edges)
    else:
        maps, occluded, broken = S, np.zeros(J, dtype=bool), []
    dead = ~np.isfinite(maps).reshape(J, -1).any(axis=1)
    occluded |= dead
    maps = np.where(dead[:, None, None], 0.0, maps)
    joints, total = _max_sum(uw * maps, model, method)
    p = joints.astype(np.int64)
    return PSResult(
        joints=joints,
        scores=S[np.arange(J), p[:, 1], p[:, 0]],
        occluded=occluded,
        overlap=step.overlap,
        broken_edges=broken,
        value=total,
        boxes=step.boxes,
        maps=maps,
    )
