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

The distance transform is :mod:`pipeline.selfocc.front_end.distance_transform`.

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

Timing (``benchmarks/estimator_speed.py``: 15 random maps, HumanEva-15 tree, step on;
2-core machine shared with renders, load average about 8; CPU time per ``infer``):
32x32: 4.4 ms (dense, the default), 17.6 ms (envelope); 64x64: 16.6 ms (dense, the default),
47.8 ms (envelope). Wall time was 1.5x those under that load.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.selfocc.front_end.distance_transform import Method, OcclusionRule, _check_maps, _gdt_batch
from pipeline.selfocc.front_end.pictorial_model import PictorialModel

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
