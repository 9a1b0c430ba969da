"""Uncertainty of a dynamic fit: Newey-West (HAC) covariance of time-correlated residuals, the
roughness bound of a PWM-quantised cost, and the noise estimate from second differences."""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .problem import _Problem


def _hac_meat(J: np.ndarray, R: np.ndarray, segments: Sequence[int], lag: int) -> np.ndarray:
    """Newey-West (Bartlett-kernel) estimate of ``cov(J^T R)`` for residuals that are correlated
    in time within each segment (and independent between segments).

    ``sum_seg sum_{|l| <= lag} (1 - |l|/(lag+1)) sum_t g_t g_{t+l}^T`` with ``g_t = J_t r_t``; with
    ``lag = 0`` it is ``sum_t r_t^2 J_t J_t^T`` (White's heteroscedasticity-robust estimate).
    The dof correction ``N/(N-p)`` is applied.
    """
    N, p = J.shape
    G = J * R[:, None]
    S = np.zeros((p, p))
    i0 = 0
    for n in segments:
        g = G[i0:i0 + n]
        i0 += n
        S += g.T @ g
        for l in range(1, min(lag, n - 1) + 1):
            w = 1.0 - l / (lag + 1.0)
            c = g[l:].T @ g[:-l]
            S += w * (c + c.T)
    return S * N / max(N - p, 1)


#: Half-width of the roughness probe box as a fraction of ``fd_step``.
ROUGH_BOX = 0.1


def _roughness_stderr(pr: _Problem, x: np.ndarray, J: np.ndarray, h: float, n: int,
                      seed: int) -> tuple[np.ndarray, float]:
    """Uncertainty of the optimum from the roughness of the cost (unit-cube coordinates).

    The cost is evaluated at ``n`` Latin-hypercube points in the box ``x +- h`` (one simulator
    call) and a full quadratic is fitted to them by least squares; the RMS deviation of the
    costs from that quadratic is the jitter ``delta`` (cost units) that PWM switching adds to
    the smooth trend. A minimiser of trend + jitter can end anywhere the trend is within
    ``delta`` of its minimum: ``dx^T H dx / 2 <= delta`` with the Gauss-Newton Hessian
    ``H = J^T J``, whose extent along coordinate ``j`` is ``sqrt(2 delta (H^-1)_jj)``.

    Returns
    -------
    (ndarray, float)
        Per-coordinate half-widths in ``x`` and ``delta``.
    """
    from scipy.stats import qmc

    p = x.size
    U = qmc.LatinHypercube(d=p, seed=np.random.default_rng(seed + 7)).random(n)
    X = np.clip(x[None] + (2.0 * U - 1.0) * h, 0.0, 1.0)
    _, c = pr.evaluate(X)
    ok = np.isfinite(c)
    D = X[ok] - x[None]
    cols = [np.ones(D.shape[0])] + [D[:, j] for j in range(p)]
    cols += [D[:, i] * D[:, j] for i in range(p) for j in range(i, p)]
    A = np.column_stack(cols)
    if D.shape[0] <= A.shape[1]:
        return np.full(p, np.nan), math.nan
    coef, *_ = np.linalg.lstsq(A, c[ok], rcond=None)
    delta = float(np.sqrt(np.sum((c[ok] - A @ coef) ** 2) / (D.shape[0] - A.shape[1])))
    Hinv = np.linalg.pinv(J.T @ J)
    return np.sqrt(2.0 * delta * np.clip(np.diag(Hinv), 0.0, None)), delta


def _noise_estimate(y: np.ndarray) -> float:
    """Noise RMS of a sampled signal from its second differences (robust MAD estimate):
    for white noise ``var(y[k+1] - 2 y[k] + y[k-1]) = 6 sigma^2``."""
    d2 = np.diff(y, 2)
    mad = np.median(np.abs(d2 - np.median(d2)))
    return float(1.4826 * mad / math.sqrt(6.0))
