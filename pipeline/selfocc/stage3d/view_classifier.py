"""Initial view estimation (paper A, section 3.2.3): one Gaussian mixture per view class, maximum likelihood.

The paper fits, for each of the 16 view classes, a GMM with 50 mixtures (Bouman's CLUSTER
software) on the normalised 2D skeletons of that view, and gives an input skeleton the class of
maximum likelihood. Here:

* :class:`GaussianMixture` — EM in numpy with diagonal or full covariances, k-means++ seeding
  followed by a few Lloyd iterations, a covariance floor ``reg_covar`` added to every variance,
  log-sum-exp responsibilities, deterministic for a given ``seed``. When a class has fewer
  than ``min_samples_per_component * n_components`` samples the number of components is reduced
  (``n_components_`` says how many were used).
* :class:`ViewClassifier` — one mixture per class; ``log_likelihood`` gives ``log p(x | v)``
  ``(M, V)``, ``posterior`` the Bayes posterior with class priors (uniform by default),
  ``predict`` the argmax (the paper's maximum likelihood rule with uniform priors).

Inputs are the normalised polar features of :mod:`pipeline.selfocc.stage3d.data` (the classifier
features, normalised with one base skeleton shared by all classes).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.linalg import solve_triangular
from scipy.special import logsumexp

_LOG_2PI = float(np.log(2.0 * np.pi))


def kmeans_plusplus(X: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """``k`` initial centres ``(k, D)`` chosen by k-means++ (Arthur and Vassilvitskii 2007).

    The first centre is a uniformly random sample; each next one is a sample drawn with
    probability proportional to its squared distance to the nearest centre chosen so far.
    """
    n = len(X)
    centres = np.empty((k, X.shape[1]))
    centres[0] = X[rng.integers(n)]
    d2 = np.sum((X - centres[0]) ** 2, axis=1)
    for i in range(1, k):
        total = d2.sum()
        j = rng.integers(n) if total <= 0 else rng.choice(n, p=d2 / total)
        centres[i] = X[j]
        d2 = np.minimum(d2, np.sum((X - centres[i]) ** 2, axis=1))
    return centres


def kmeans(X: np.ndarray, k: int, rng: np.random.Generator, n_iter: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Lloyd's k-means from a k-means++ start: centres ``(k, D)`` and labels ``(N,)``.

    An empty cluster is re-seeded with the sample farthest from its centre.
    """
    centres = kmeans_plusplus(X, k, rng)
    labels = np.zeros(len(X), dtype=np.int64)
    for _ in range(n_iter):
        d2 = _sqdist(X, centres)
        labels = np.argmin(d2, axis=1)
        for c in range(k):
            members = labels == c
            if members.any():
                centres[c] = X[members].mean(axis=0)
            else:
                far = int(np.argmax(d2[np.arange(len(X)), labels]))
                centres[c] = X[far]
                labels[far] = c
    return centres, labels


def _sqdist(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    d2 = np.sum(A * A, axis=1)[:, None] + np.sum(B * B, axis=1)[None, :] - 2.0 * A @ B.T
    return np.maximum(d2, 0.0)


class GaussianMixture:
    """Gaussian mixture fitted by EM (numpy).

    Args:
        n_components: number of mixtures (reduced when the data are too few, see
            ``min_samples_per_component``).
        covariance_type: ``"diag"`` or ``"full"``.
        reg_covar: added to every variance (diagonal of each covariance), in feature units squared.
        max_iter: EM iterations at most.
        tol: stop when the mean log-likelihood per sample improves by less than this.
        kmeans_iter: Lloyd iterations after k-means++ seeding (the EM start is the k-means
            partition: hard responsibilities).
        min_samples_per_component: at least this many samples per component.
        seed: seed of the k-means++ draws (the fit is deterministic given data and seed).

    Attributes after :meth:`fit`: ``weights_ (K,)``, ``means_ (K, D)``, ``covariances_`` (``(K, D)``
    diag or ``(K, D, D)`` full), ``n_components_``, ``n_iter_``, ``converged_``, ``lower_bound_``
    (mean log-likelihood per sample at the end).
    """

    def __init__(self, n_components: int = 50, covariance_type: str = "diag", reg_covar: float = 1e-3,
                 max_iter: int = 100, tol: float = 1e-4, kmeans_iter: int = 10, min_samples_per_component: int = 2,
                 seed: int | Sequence[int] = 0) -> None:
        if covariance_type not in ("diag", "full"):
            raise ValueError(f"covariance_type={covariance_type!r} must be 'diag' or 'full'")
        if n_components < 1:
            raise ValueError("n_components must be >= 1")
        self.n_components = int(n_components)
        self.covariance_type = covariance_type
        self.reg_covar = float(reg_covar)
        self.max_iter = int(max_iter)
        self.tol = float(tol)
        self.kmeans_iter = int(kmeans_iter)
        self.min_samples_per_component = int(min_samples_per_component)
        self.seed = seed

    # ------------------------------------------------------------------ EM pieces
    def _log_gauss(self, X: np.ndarray) -> np.ndarray:
        """``(N, K)`` log N(x_n; mu_k, Sigma_k)."""
        n, d = X.shape
        out = np.empty((n, self.n_components_))
        if self.covariance_type == "diag":
            prec = 1.0 / self.covariances_
            logdet = np.sum(np.log(self.covariances_), axis=1)
            maha = (X * X) @ prec.T - 2.0 * X @ (self.means_ * prec).T + np.sum(self.means_ ** 2 * prec, axis=1)
            out = -0.5 * (d * _LOG_2PI + logdet[None, :] + np.maximum(maha, 0.0))
            return out
        for k in range(self.n_components_):
            L = self._chol[k]
            z = solve_triangular(L, (X - self.means_[k]).T, lower=True)
            logdet = 2.0 * np.sum(np.log(np.diag(L)))
            out[:, k] = -0.5 * (d * _LOG_2PI + logdet + np.sum(z * z, axis=0))
        return out

    def _m_step(self, X: np.ndarray, resp: np.ndarray) -> None:
        nk = resp.sum(axis=0) + 10.0 * np.finfo(float).eps
        self.weights_ = nk / nk.sum()
        self.means_ = (resp.T @ X) / nk[:, None]
        if self.covariance_type == "diag":
            ex2 = (resp.T @ (X * X)) / nk[:, None]
            self.covariances_ = np.maximum(ex2 - self.means_ ** 2, 0.0) + self.reg_covar
        else:
            d = X.shape[1]
            cov = np.empty((self.n_components_, d, d))
            for k in range(self.n_components_):
                diff = X - self.means_[k]
                cov[k] = (resp[:, k, None] * diff).T @ diff / nk[k]
                cov[k].flat[:: d + 1] += self.reg_covar
            self.covariances_ = cov
            self._chol = np.linalg.cholesky(cov)

    def _e_step(self, X: np.ndarray) -> tuple[float, np.ndarray]:
        weighted = self._log_gauss(X) + np.log(self.weights_)[None, :]
        norm = logsumexp(weighted, axis=1)
        return float(norm.mean()), np.exp(weighted - norm[:, None])

    # ------------------------------------------------------------------ public
    def fit(self, X: np.ndarray) -> GaussianMixture:
        """Fit to samples ``X (N, D)``; returns self."""
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or len(X) < 1:
            raise ValueError(f"X must be (N, D) with N >= 1, got {X.shape}")
        n = len(X)
        self.n_components_ = max(1, min(self.n_components, n // max(self.min_samples_per_component, 1)))
        rng = np.random.default_rng(self.seed)
        _, labels = kmeans(X, self.n_components_, rng, self.kmeans_iter)
        resp = np.zeros((n, self.n_components_))
        resp[np.arange(n), labels] = 1.0
        self._m_step(X, resp)
        prev = -np.inf
        self.converged_ = False
        self.n_iter_ = 0
        for it in range(1, self.max_iter + 1):
            ll, resp = self._e_step(X)
            self._m_step(X, resp)
            self.n_iter_ = it
            if abs(ll - prev) < self.tol:
                self.converged_ = True
                break
            prev = ll
        self.lower_bound_ = self._e_step(X)[0]
        return self

    def score_samples(self, X: np.ndarray) -> np.ndarray:
        """``(N,)`` log-density ``log p(x)`` of samples ``X (N, D)``."""
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        return logsumexp(self._log_gauss(X) + np.log(self.weights_)[None, :], axis=1)

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` samples ``(n, D)`` from the fitted mixture (for tests)."""
        comp = rng.choice(self.n_components_, size=n, p=self.weights_)
        d = self.means_.shape[1]
        z = rng.standard_normal((n, d))
        if self.covariance_type == "diag":
            return self.means_[comp] + z * np.sqrt(self.covariances_[comp])
        return self.means_[comp] + np.einsum("nab,nb->na", self._chol[comp], z)


class ViewClassifier:
    """Maximum-likelihood view classes from one :class:`GaussianMixture` per class.

    Args:
        n_components: mixtures per class (paper: 50).
        covariance_type, reg_covar, max_iter, tol: passed to every :class:`GaussianMixture`.
        priors: ``(V,)`` class priors for :meth:`posterior` (default uniform).
        seed: class ``v`` is fitted with the seed sequence ``[seed, v]``.
    """

    def __init__(self, n_components: int = 50, covariance_type: str = "diag", reg_covar: float = 1e-3,
                 max_iter: int = 100, tol: float = 1e-4, priors: np.ndarray | None = None, seed: int = 0) -> None:
        self.n_components = n_components
        self.covariance_type = covariance_type
        self.reg_covar = reg_covar
        self.max_iter = max_iter
        self.tol = tol
        self.priors = priors
        self.seed = seed
        self.mixtures_: list[GaussianMixture] = []

    def fit(self, features_per_view: Sequence[np.ndarray] | np.ndarray) -> ViewClassifier:
        """Fit class ``v`` on ``features_per_view[v]`` ``(N_v, D)``; returns self."""
        self.mixtures_ = [
            GaussianMixture(self.n_components, self.covariance_type, self.reg_covar, self.max_iter, self.tol,
                            seed=[self.seed, v]).fit(np.asarray(X))
            for v, X in enumerate(features_per_view)
        ]
        n = len(self.mixtures_)
        pri = np.full(n, 1.0 / n) if self.priors is None else np.asarray(self.priors, dtype=np.float64)
        if pri.shape != (n,) or np.any(pri <= 0):
            raise ValueError(f"priors must be {n} positive numbers")
        self.log_priors_ = np.log(pri / pri.sum())
        return self

    @property
    def n_classes(self) -> int:
        """Number of view classes."""
        return len(self.mixtures_)

    def log_likelihood(self, X: np.ndarray) -> np.ndarray:
        """``(M, V)`` class log-likelihoods ``log p(x | v)`` of features ``X (M, D)``."""
        if not self.mixtures_:
            raise RuntimeError("ViewClassifier is not fitted")
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        return np.stack([g.score_samples(X) for g in self.mixtures_], axis=1)

    def posterior(self, X: np.ndarray) -> np.ndarray:
        """``(M, V)`` posterior ``p(v | x)`` with the class priors."""
        joint = self.log_likelihood(X) + self.log_priors_[None, :]
        return np.exp(joint - logsumexp(joint, axis=1, keepdims=True))

    def predict(self, X: np.ndarray) -> np.ndarray:
        """``(M,)`` class of maximum posterior (= maximum likelihood with uniform priors)."""
        return np.argmax(self.log_likelihood(X) + self.log_priors_[None, :], axis=1)

    def classify(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(labels (M,), posterior (M, V))``."""
        post = self.posterior(X)
        return np.argmax(post, axis=1), post


def circular_view_error(pred: np.ndarray, true: np.ndarray, n_views: int) -> np.ndarray:
    """Distance in view steps on the circle of ``n_views`` classes (0 = exact, 1 = a neighbour)."""
    d = np.abs(np.asarray(pred) - np.asarray(true)) % n_views
    return np.minimum(d, n_views - d)
