"""Twin Gaussian Process regression (Bo and Sminchisescu 2010) and paper A's cascade of view regressors.

Twin GP (TGP), written from the paper (not from the authors' code):

Gaussian kernels on inputs and outputs, ``k(a, b) = exp(-|a - b|^2 / (2 w^2))``, with widths
``w_x`` (inputs) and ``w_y`` (outputs), regularised by ``lambda_x I`` and ``lambda_y I``. For a test
input ``x`` and the ``K`` training pairs ``(X, Y)`` used for it (its ``K`` nearest training inputs;
all of them when ``knn`` is None), the joint Gaussian of the ``K + 1`` inputs and that of the
``K + 1`` outputs (training outputs plus the unknown ``y``) are

    N_X = N(0, C_X),  C_X = [[K_X + lambda_x I, k_x], [k_x^T, 1 + lambda_x]]
    N_Y = N(0, C_Y),  C_Y = [[K_Y + lambda_y I, k_y(y)], [k_y(y)^T, 1 + lambda_y]]

with ``k_x = k(X, x)`` and ``k_y(y) = k(Y, y)``. TGP predicts ``y`` by minimising
``KL(N_Y || N_X)`` over ``y``. With ``u = (K_X + lambda_x I)^-1 k_x`` and
``eta = 1 + lambda_x - k_x^T u`` (the GP predictive variance of the input kernel), block
inversion of ``C_X`` gives (up to terms that do not depend on ``y``)

    2 eta KL(N_Y || N_X) = L(y) + const,
    L(y) = -2 k_y(y)^T u - eta log(1 + lambda_y - k_y(y)^T (K_Y + lambda_y I)^-1 k_y(y)),

:func:`tgp_objective`. The first term pulls ``y`` towards the training outputs whose inputs
resemble ``x`` (weights ``u``, the GP weights); the second is the output-side GP variance, which
keeps ``y`` in the region where the output kernel is "explained" by the training outputs, weighted
by the input-side uncertainty ``eta``. Gradient (``d k_y,i / dy = -k_y,i (y - y_i) / w_y^2``):

    dL/dy = sum_i [ -2 u_i + 2 eta a_i / rho ] * d k_y,i / dy,   a = (K_Y + lambda_y I)^-1 k_y,
    rho = 1 + lambda_y - k_y^T a.

``y`` starts at the ridge-regression prediction (a linear ridge regressor on all training pairs,
every output dimension fitted independently: the paper's start) and is refined by scipy's BFGS
(or L-BFGS-B). The k-nearest-neighbour restriction keeps each prediction O(K^3) however large
the training set is (Bo and Sminchisescu use it for speed; it also makes the model local,
"pose-specific").

Cascade (paper A, section 3.2.2, Algorithm 1): one TGP per pair of consecutive views,
``Reg(theta_v, .)`` mapping the normalised skeleton of view ``v`` to that of view ``v + 1``
(``delta = +22.5`` degrees), trained on the same poses seen in both views. Starting from the
input skeleton in its (estimated) view, the output of each step is the input of the next, so
reaching view ``j`` takes ``(j - v) / delta`` steps, each with the model of the current view; the
kNN restriction makes each step local to the current pose. :class:`CascadedTGP` also trains the
reverse models ``v -> v - 1`` and by default walks the shorter way round the circle (at most 8
steps instead of 15, so less error accumulates); ``route="forward"`` follows the paper literally.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.optimize import minimize

_LOG_FLOOR = 1e-300


def sq_distances(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``(N, M)`` squared Euclidean distances between rows of ``A (N, D)`` and ``B (M, D)``."""
    d2 = np.sum(A * A, axis=1)[:, None] + np.sum(B * B, axis=1)[None, :] - 2.0 * A @ B.T
    return np.maximum(d2, 0.0)


def gaussian_kernel(A: np.ndarray, B: np.ndarray, width: float) -> np.ndarray:
    """``(N, M)`` Gaussian kernel ``exp(-|a - b|^2 / (2 width^2))``."""
    return np.exp(-sq_distances(np.atleast_2d(A), np.atleast_2d(B)) / (2.0 * width * width))


def median_distance(X: np.ndarray, max_samples: int = 1000, seed: int = 0) -> float:
    """Median pairwise Euclidean distance of rows of ``X`` (a seeded subset of ``max_samples`` rows)."""
    X = np.asarray(X, dtype=np.float64)
    if len(X) > max_samples:
        X = X[np.random.default_rng(seed).choice(len(X), max_samples, replace=False)]
    d2 = sq_distances(X, X)[np.triu_indices(len(X), 1)]
    return float(np.sqrt(np.median(d2))) if len(d2) else 1.0


@dataclass
class TGPQuery:
    """What one TGP prediction needs (its neighbourhood), see the module docstring.

    Attributes:
        Y: ``(K, Do)`` training outputs of the neighbourhood.
        chol_y: Cholesky factor (scipy ``cho_factor``) of ``K_Y + lambda_y I``.
        u: ``(K,)`` GP weights of the test input.
        eta: input-side GP variance ``1 + lambda_x - k_x^T u``.
        width_y: output kernel width; reg_y: output regulariser ``lambda_y``.
        index: ``(K,)`` indices of the neighbours in the training set.
    """

    Y: np.ndarray
    chol_y: tuple[np.ndarray, bool]
    u: np.ndarray
    eta: float
    width_y: float
    reg_y: float
    index: np.ndarray


def tgp_objective(y: np.ndarray, q: TGPQuery) -> tuple[float, np.ndarray]:
    """TGP objective ``L(y)`` and its gradient ``(Do,)`` (module docstring; ``2 eta KL + const``)."""
    diff = y[None, :] - q.Y
    k = np.exp(-np.sum(diff * diff, axis=1) / (2.0 * q.width_y ** 2))
    a = cho_solve(q.chol_y, k)
    rho = max(1.0 + q.reg_y - float(k @ a), _LOG_FLOOR)
    value = -2.0 * float(k @ q.u) - q.eta * np.log(rho)
    coef = (-2.0 * q.u + 2.0 * q.eta * a / rho) * k  # (K,) times dk/dy = -k (y - y_i) / w^2
    grad = -(coef @ diff) / q.width_y ** 2
    return value, grad


def gaussian_kl(cov_p: np.ndarray, cov_q: np.ndarray) -> float:
    """``KL(N(0, cov_p) || N(0, cov_q))`` of two zero-mean Gaussians (nats)."""
    d = len(cov_p)
    cq = cho_factor(cov_q, lower=True)
    tr = np.trace(cho_solve(cq, cov_p))
    logdet_q = 2.0 * np.sum(np.log(np.diag(cq[0])))
    logdet_p = np.linalg.slogdet(cov_p)[1]
    return 0.5 * (tr - d + logdet_q - logdet_p)


class TwinGP:
    """Twin Gaussian Process regressor (module docstring).

    Args:
        width_x, width_y: Gaussian kernel widths of inputs and outputs (feature units); None sets
            each to ``width_scale`` times the median pairwise distance of the training rows.
        width_scale: see above.
        reg_x, reg_y: regularisers ``lambda_x``, ``lambda_y`` added to the kernel diagonals.
        knn: neighbours per query (None: the whole training set).
        ridge_alpha: ridge penalty of the linear start (feature units; the bias is not penalised).
        init: ``"ridge"`` (paper) or ``"gp"`` (the GP mean ``Y^T u`` of the neighbourhood).
        method: ``"BFGS"`` (paper) or ``"L-BFGS-B"``.
        max_iter, gtol: optimiser limits.
    """

    def __init__(self, width_x: float | None = None, width_y: float | None = None, width_scale: float = 0.5,
                 reg_x: float = 1e-3, reg_y: float = 1e-3, knn: int | None = 100, ridge_alpha: float = 1e-2,
                 init: str = "ridge", method: str = "BFGS", max_iter: int = 100, gtol: float = 1e-5) -> None:
        if init not in ("ridge", "gp"):
            raise ValueError(f"init={init!r} must be 'ridge' or 'gp'")
        self.width_x = width_x
        self.width_y = width_y
        self.width_scale = width_scale
        self.reg_x = reg_x
        self.reg_y = reg_y
        self.knn = knn
        self.ridge_alpha = ridge_alpha
        self.init = init
        self.method = method
        self.max_iter = max_iter
        self.gtol = gtol

    def fit(self, X: np.ndarray, Y: np.ndarray) -> TwinGP:
        """Store training inputs ``X (N, Di)`` and outputs ``Y (N, Do)``, set widths, fit the ridge start."""
        X = np.asarray(X, dtype=np.float64)
        Y = np.asarray(Y, dtype=np.float64)
        if X.ndim != 2 or Y.ndim != 2 or len(X) != len(Y) or len(X) < 1:
            raise ValueError(f"X (N, Di) and Y (N, Do) with the same N >= 1 expected, got {X.shape}, {Y.shape}")
        self.X_, self.Y_ = X, Y
        self._xx = np.sum(X * X, axis=1)
        self.width_x_ = float(self.width_x) if self.width_x else self.width_scale * median_distance(X)
        self.width_y_ = float(self.width_y) if self.width_y else self.width_scale * median_distance(Y)
        self.x_mean_, self.y_mean_ = X.mean(axis=0), Y.mean(axis=0)
        Xc, Yc = X - self.x_mean_, Y - self.y_mean_
        A = Xc.T @ Xc + self.ridge_alpha * np.eye(X.shape[1])
        self.ridge_W_ = np.linalg.solve(A, Xc.T @ Yc)
        return self

    def ridge_predict(self, Xq: np.ndarray) -> np.ndarray:
        """``(M, Do)`` linear ridge-regression prediction (the TGP start)."""
        return (np.atleast_2d(Xq) - self.x_mean_) @ self.ridge_W_ + self.y_mean_

    def neighbours(self, x: np.ndarray) -> np.ndarray:
        """Indices of the ``knn`` training inputs nearest to ``x`` (all when ``knn`` is None or >= N)."""
        n = len(self.X_)
        if self.knn is None or self.knn >= n:
            return np.arange(n)
        d2 = self._xx - 2.0 * self.X_ @ x
        return np.argpartition(d2, self.knn - 1)[: self.knn]

    def query(self, x: np.ndarray) -> TGPQuery:
        """The neighbourhood and GP quantities of one test input ``x (Di,)``."""
        x = np.asarray(x, dtype=np.float64)
        idx = self.neighbours(x)
        Xn, Yn = self.X_[idx], self.Y_[idx]
        Kx = gaussian_kernel(Xn, Xn, self.width_x_)
        Kx.flat[:: len(idx) + 1] += self.reg_x
        kx = gaussian_kernel(Xn, x[None, :], self.width_x_)[:, 0]
        u = cho_solve(cho_factor(Kx, lower=True), kx)
        eta = max(1.0 + self.reg_x - float(kx @ u), 1e-12)
        Ky = gaussian_kernel(Yn, Yn, self.width_y_)
        Ky.flat[:: len(idx) + 1] += self.reg_y
        return TGPQuery(Y=Yn, chol_y=cho_factor(Ky, lower=True), u=u, eta=eta, width_y=self.width_y_,
                        reg_y=self.reg_y, index=idx)

    def predict_one(self, x: np.ndarray, y0: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
        """Prediction ``(Do,)`` for one input and an info dict (start, objective, iterations, success)."""
        q = self.query(x)
        if y0 is None:
            y0 = self.ridge_predict(x)[0] if self.init == "ridge" else q.u @ q.Y
        res = minimize(tgp_objective, np.asarray(y0, dtype=np.float64), args=(q,), jac=True, method=self.method,
                       options={"maxiter": self.max_iter, "gtol": self.gtol})
        return res.x, {"start": np.asarray(y0), "objective": float(res.fun), "iterations": int(res.nit),
                       "success": bool(res.success)}

    def predict(self, Xq: np.ndarray, Y0: np.ndarray | None = None) -> np.ndarray:
        """``(M, Do)`` predictions for inputs ``Xq (M, Di)`` (starts ``Y0 (M, Do)`` or the default)."""
        Xq = np.atleast_2d(np.asarray(Xq, dtype=np.float64))
        out = np.empty((len(Xq), self.Y_.shape[1]))
        for m, x in enumerate(Xq):
            out[m] = self.predict_one(x, None if Y0 is None else Y0[m])[0]
        return out

    def kl(self, x: np.ndarray, y: np.ndarray) -> float:
        """``KL(N_Y || N_X)`` of the ``K + 1`` dimensional Gaussians, computed directly (for checks)."""
        q = self.query(x)
        Xn = self.X_[q.index]
        Zx = np.vstack([Xn, np.asarray(x, dtype=np.float64)[None, :]])
        Zy = np.vstack([q.Y, np.asarray(y, dtype=np.float64)[None, :]])
        Cx = gaussian_kernel(Zx, Zx, self.width_x_) + self.reg_x * np.eye(len(Zx))
        Cy = gaussian_kernel(Zy, Zy, self.width_y_) + self.reg_y * np.eye(len(Zy))
        return gaussian_kl(Cy, Cx)


class CascadedTGP:
    """Cascade of TGP view regressors (paper A, Algorithm 1; module docstring).

    Args:
        n_views: number of views on the circle (16).
        route: ``"shortest"`` (forward and reverse models, the shorter way round) or
            ``"forward"`` (only ``v -> v + 1`` models, as in the paper).
        **tgp: keyword arguments of every :class:`TwinGP`.
    """

    def __init__(self, n_views: int = 16, route: str = "shortest", **tgp: object) -> None:
        if route not in ("shortest", "forward"):
            raise ValueError(f"route={route!r} must be 'shortest' or 'forward'")
        self.n_views = n_views
        self.route = route
        self.tgp = tgp
        self.models_: dict[tuple[int, int], TwinGP] = {}

    def fit(self, features: np.ndarray) -> CascadedTGP:
        """Train from ``features (V, N, D)``: the normalised skeletons of the same N poses in V views."""
        features = np.asarray(features, dtype=np.float64)
        if features.shape[0] != self.n_views:
            raise ValueError(f"features must have {self.n_views} views, got {features.shape[0]}")
        directions = (1, -1) if self.route == "shortest" else (1,)
        self.models_ = {}
        for v in range(self.n_views):
            for d in directions:
                self.models_[(v, d)] = TwinGP(**self.tgp).fit(features[v], features[(v + d) % self.n_views])
        return self

    def step(self, z: np.ndarray, view: int, direction: int = 1) -> np.ndarray:
        """``Reg(theta_view, z)``: the skeleton of view ``view + direction`` from that of ``view``."""
        try:
            model = self.models_[(view % self.n_views, direction)]
        except KeyError:
            raise ValueError(f"no model for view {view} direction {direction} (route={self.route!r})") from None
        return model.predict(z[None, :])[0]

    def offsets(self) -> list[int]:
        """View offsets in the order the cascade produces them: +1, -1, +2, -2, ... or +1, +2, ..."""
        if self.route == "forward":
            return list(range(1, self.n_views))
        out: list[int] = []
        for k in range(1, self.n_views // 2 + 1):
            out.append(k)
            if -k % self.n_views != k % self.n_views and len(out) < self.n_views - 1:
                out.append(-k)
        return out

    def iter_views(self, z0: np.ndarray, view0: int) -> Iterator[tuple[int, int, np.ndarray]]:
        """Yield ``(offset, view, features)`` of the synthetic views one cascade step at a time.

        Each yielded view costs one TGP prediction (the previous one of the same direction is
        its input), so a consumer that stops early does not pay for the remaining views.
        """
        last = {1: np.asarray(z0, dtype=np.float64), -1: np.asarray(z0, dtype=np.float64)}
        for off in self.offsets():
            d = 1 if off > 0 else -1
            current_view = view0 + off - d
            last[d] = self.step(last[d], current_view, d)
            yield off, (view0 + off) % self.n_views, last[d]

    def synthesise(self, z0: np.ndarray, view0: int) -> dict[int, np.ndarray]:
        """All other views: ``{offset: features}``."""
        return {off: z for off, _, z in self.iter_views(z0, view0)}
