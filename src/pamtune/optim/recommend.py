"""Recommendation rules and the small surrogates they use.

A recommendation rule turns what an optimiser has seen into the one point to deploy.  Under noise
the raw argmin of observations is biased: it picks the luckiest draw, not the best point (the
"winner's curse"); pamtune therefore declares a rule for each algorithm and never uses the raw
argmin by default when ``noisy=True``.

Rules implemented here (names are the values of ``Optimizer.recommendation_rule``):

``argmin-observed``
    The evaluated point with the lowest observed value (deterministic objectives only).
``best-mean``
    Points evaluated several times are grouped; the group with the lowest mean wins.
``gp-mean-evaluated``
    A Gaussian-process regression (Matern 5/2 with ARD + white noise, scikit-learn) is fitted
    to the evaluated points; the evaluated point with the lowest posterior mean wins.  At most
    ``max_points`` (300) most recent points are used to bound the O(n^3) cost.
"""
from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from .base import as_finite_worst

__all__ = ["single_blas_thread", "argmin_observed", "best_mean", "gp_mean_evaluated", "quad_features", "fit_local_quadratic",
           "LocalQuadratic"]


_CONTROLLER = None


def single_blas_thread() -> Any:
    """Context manager limiting BLAS to one thread (small matrices; see :func:`gp_mean_evaluated`).

    A multi-threaded OpenBLAS busy-waits on a loaded machine: on the shared 2-core machine the
    GP fit took 58 s instead of 2 s, and SWOA's local fits 1.6 instead of 0.1 ms per evaluation.
    """
    global _CONTROLLER
    try:
        if _CONTROLLER is None:
            from threadpoolctl import ThreadpoolController

            _CONTROLLER = ThreadpoolController()
        return _CONTROLLER.limit(limits=1, user_api="blas")
    except Exception:  # threadpoolctl missing or failing: run unlimited
        import contextlib

        return contextlib.nullcontext()


def argmin_observed(U: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Evaluated point with the lowest observed value."""
    return U[int(np.argmin(y))]


def best_mean(U: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Evaluated point with the lowest mean over its repeated evaluations."""
    y = as_finite_worst(y)
    keys: dict[bytes, list[int]] = {}
    for i in range(U.shape[0]):
        keys.setdefault(U[i].tobytes(), []).append(i)
    best, best_v = None, np.inf
    for idx in keys.values():
        v = float(np.mean(y[idx]))
        if v < best_v:
            best, best_v = idx[0], v
    return U[best if best is not None else 0]


def gp_mean_evaluated(U: np.ndarray, y: np.ndarray, max_points: int = 300,
                      seed: int = 0) -> np.ndarray:
    """Evaluated point with the lowest GP posterior mean.

    Parameters
    ----------
    U : ndarray, shape (n, d)
        Evaluated points in the unit cube.
    y : ndarray, shape (n,)
        Observed values (failed = inf).
    max_points : int
        Use only the last ``max_points`` evaluations (bounded cost).
    seed : int
        Seed of the GP's hyper-parameter optimiser restarts (none are used; kept for API).

    Returns
    -------
    ndarray, shape (d,)
    """
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

    U = np.asarray(U, dtype=float)[-max_points:]
    y = as_finite_worst(np.asarray(y, dtype=float)[-max_points:])
    n, d = U.shape
    if n < 3 or np.ptp(y) == 0:
        return best_mean(U, y)
    mu, sd = y.mean(), y.std()
    z = (y - mu) / sd
    kernel = (ConstantKernel(1.0, (1e-2, 1e2)) * Matern(np.full(d, 0.3), (1e-2, 1e1), nu=2.5)
              + WhiteKernel(0.5, (1e-4, 1e1)))
    gp = GaussianProcessRegressor(kernel, normalize_y=False, n_restarts_optimizer=0,
                                  random_state=seed)
    # one BLAS thread: the matrices are small (<= 300 x 300), and a multi-threaded OpenBLAS on a
    # loaded machine busy-waits (measured: 58 s instead of 2.2 s per fit with 2 threads at load 14)
    with warnings.catch_warnings(), single_blas_thread():
        warnings.simplefilter("ignore")
        gp.fit(U, z)
        m = gp.predict(U)
    return U[int(np.argmin(m))]


def quad_features(U: np.ndarray) -> np.ndarray:
    """Full quadratic basis [1, u_i, u_i*u_j (i<=j)], shape (n, 1 + d + d(d+1)/2)."""
    U = np.atleast_2d(U)
    n, d = U.shape
    iu = np.triu_indices(d)
    cross = (U[:, :, None] * U[:, None, :])[:, iu[0], iu[1]]
    return np.hstack([np.ones((n, 1)), U, cross])


class LocalQuadratic:
    """A weighted least-squares quadratic model ``q(u) = c + g.u + u'Hu/2`` around a centre.

    Parameters
    ----------
    coef : ndarray
        Coefficients in the :func:`quad_features` basis, in centred coordinates ``u - centre``.
    centre : ndarray
        Expansion point.
    """

    def __init__(self, coef: np.ndarray, centre: np.ndarray) -> None:
        self.coef = coef
        self.centre = centre
        d = centre.size
        self.g = coef[1:1 + d]
        H = np.zeros((d, d))
        iu = np.triu_indices(d)
        H[iu] = coef[1 + d:]
        self.H = H + H.T  # u_i^2 coefficient c -> H_ii = 2c; cross c_ij -> H_ij = c_ij
        # predict uses the basis directly

    def predict(self, U: np.ndarray) -> np.ndarray:
        """Model values at ``U`` (n, d)."""
        return quad_features(np.atleast_2d(U) - self.centre) @ self.coef

    def minimiser(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray | None:
        """Stationary point if the Hessian is positive definite, clipped into [lo, hi]; else None."""
        try:
            w = np.linalg.eigvalsh(self.H)
            if w.min() <= 1e-9 * max(1.0, abs(w).max()):
                return None
            s = np.linalg.solve(self.H, -self.g)
        except np.linalg.LinAlgError:
            return None
        return np.clip(self.centre + s, lo, hi)


def fit_local_quadratic(U: np.ndarray, y: np.ndarray, centre: np.ndarray,
                        bandwidth: float, ridge: float = 1e-6, diag: bool = False) -> LocalQuadratic | None:
    """Fit a Gaussian-kernel weighted quadratic model around ``centre``.

    Parameters
    ----------
    U : ndarray, shape (n, d)
        Points (unit cube).
    y : ndarray, shape (n,)
        Values; failed evaluations (inf) are replaced by a worst finite value.
    centre : ndarray, shape (d,)
        Expansion point and centre of the weights.
    bandwidth : float
        Standard deviation of the Gaussian weights (unit-cube units).
    ridge : float
        Tikhonov regularisation relative to the weighted Gram matrix's trace.
    diag : bool
        Separable model without cross terms (1 + 2d coefficients instead of
        1 + d + d(d+1)/2): needs fewer points.

    Returns
    -------
    LocalQuadratic or None
        None when there are too few effectively weighted points.
    """
    U = np.asarray(U, dtype=float)
    y = as_finite_worst(np.asarray(y, dtype=float))
    n, d = U.shape
    p_full = 1 + d + d * (d + 1) // 2
    p = 1 + 2 * d if diag else p_full
    r2 = np.sum((U - centre) ** 2, axis=1)
    w = np.exp(-0.5 * r2 / bandwidth ** 2)
    if w.sum() ** 2 / max(np.sum(w ** 2), 1e-300) < 1.5 * p:  # effective sample size
        return None
    F = quad_features(U - centre)
    if diag:
        iu = np.triu_indices(d)
        sq = 1 + d + np.nonzero(iu[0] == iu[1])[0]
        cols = np.r_[np.arange(1 + d), sq]
        F = F[:, cols]
    sw = np.sqrt(w)
    A = F * sw[:, None]
    b = y * sw
    G = A.T @ A
    G[np.diag_indices(p)] += ridge * np.trace(G) / p
    try:
        Ginv = np.linalg.inv(G)
    except np.linalg.LinAlgError:
        return None
    coef = Ginv @ (A.T @ b)
    if diag:
        full = np.zeros(p_full)
        full[cols] = coef
    else:
        full = coef
    model = LocalQuadratic(full, np.asarray(centre, dtype=float))
    # leave-one-out residuals of the weighted fit (hat-matrix identity)
    h = w * np.einsum("ij,jk,ik->i", F, Ginv, F)
    model.loo = (y - F @ coef) / np.maximum(1.0 - h, 1e-6)
    return model


def fit_local_quadratic_cv(U: np.ndarray, y: np.ndarray, centre: np.ndarray,
                           bandwidths: "np.ndarray | list[float]", lo: np.ndarray,
                           hi: np.ndarray, diag: bool = False) -> LocalQuadratic | None:
    """Local quadratic with the bandwidth chosen by leave-one-out cross-validation.

    Each bandwidth's model is scored by its mean squared leave-one-out residual over the points
    inside the window ``[lo, hi]`` (all points if fewer than 5 lie inside), so every candidate is
    judged on the same points; the best-scoring model is returned.
    """
    U = np.asarray(U, dtype=float)
    inwin = np.all((U >= lo - 1e-12) & (U <= hi + 1e-12), axis=1)
    sel = inwin if inwin.sum() >= 5 else np.ones(U.shape[0], dtype=bool)
    best, best_s = None, np.inf
    for bw in bandwidths:
        m = fit_local_quadratic(U, y, centre, float(bw), diag=diag)
        if m is None:
            continue
        s = float(np.mean(m.loo[sel] ** 2))
        if s < best_s:
            best, best_s = m, s
    if best is not None:
        best.cv_score = best_s
    return best
