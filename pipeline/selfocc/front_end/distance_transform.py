"""The generalized distance transform of the pictorial-structures max-sum (Felzenszwalb & Huttenlocher), batched.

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
about 90 cells a side) and ``envelope`` above; dense is faster at these sizes (timings: the
:mod:`pipeline.selfocc.front_end.pictorial` docstring).
Both agree with a 2-D brute force (tests); the returned argmax always attains the maximum.
A line whose cells are all ``-inf`` has value ``-inf`` and, by definition, the argmax the
spring predicts, ``clip(round(p + m), 0, n - 1)``; so an all ``-inf`` map sends ``-inf``.
"""

from __future__ import annotations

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
