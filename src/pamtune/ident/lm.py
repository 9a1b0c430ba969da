"""Batched Levenberg-Marquardt: several starts advanced together, each Jacobian (central
differences) and each set of trial steps one simulator call."""
from __future__ import annotations

from typing import Callable

import numpy as np

from .problem import _Problem


def _lm_batched(pr: _Problem, x0: np.ndarray, *, max_iter: int, fd_step: float, lambdas: np.ndarray,
                progress: Callable[[str], None] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Levenberg-Marquardt from several starts at once, every Jacobian and every trial set one
    simulator call. Coordinates are the unit-cube ``x``; returns the final ``x``, residuals and
    costs of every start and the number of iterations."""
    S, p = x0.shape
    x = x0.copy()
    R, cost = pr.evaluate(x)
    mu = np.full(S, 1e-2)          # relative LM damping per start
    active = np.isfinite(cost)
    it = 0
    for it in range(1, max_iter + 1):
        idx = np.nonzero(active)[0]
        if idx.size == 0:
            break
        # central-difference Jacobians of every active start: one batch
        h = np.full(p, fd_step)
        pts = []
        for s in idx:
            for j in range(p):
                for sgn in (1.0, -1.0):
                    xp = x[s].copy()
                    xp[j] = xp[j] + sgn * h[j]
                    pts.append(xp)
        pts = np.array(pts)
        # keep the perturbed points inside [0, 1]: one-sided where needed
        Rp, cp = pr.evaluate(np.clip(pts, 0.0, 1.0))
        Rp = Rp.reshape(idx.size, p, 2, -1)
        cp = cp.reshape(idx.size, p, 2)
        xc = np.clip(pts, 0.0, 1.0).reshape(idx.size, p, 2, p)
        trials, owner = [], []
        J_all = {}
        for a, s in enumerate(idx):
            J = np.empty((R.shape[1], p))
            for j in range(p):
                hp = xc[a, j, 0, j] - x[s, j]
                hm = x[s, j] - xc[a, j, 1, j]
                okp, okm = np.isfinite(cp[a, j, 0]) and hp > 0, np.isfinite(cp[a, j, 1]) and hm > 0
                if okp and okm:
                    J[:, j] = (Rp[a, j, 0] - Rp[a, j, 1]) / (hp + hm)
                elif okp:
                    J[:, j] = (Rp[a, j, 0] - R[s]) / hp
                elif okm:
                    J[:, j] = (R[s] - Rp[a, j, 1]) / hm
                else:
                    J[:, j] = 0.0
            J_all[s] = J
            A = J.T @ J
            g = J.T @ R[s]
            dA = np.diag(np.diag(A)) + 1e-12 * np.eye(p) * max(np.trace(A), 1e-300)
            for lam in lambdas * mu[s]:
                try:
                    step = -np.linalg.solve(A + lam * dA, g)
                except np.linalg.LinAlgError:
                    continue
                trials.append(np.clip(x[s] + step, 0.0, 1.0))
                owner.append((s, lam))
        if not trials:
            break
        Rt, ct = pr.evaluate(np.array(trials))
        for s in idx:
            mine = [k for k, (o, _l) in enumerate(owner) if o == s]
            if not mine:
                active[s] = False
                continue
            k = min(mine, key=lambda kk: ct[kk])
            if ct[k] < cost[s]:
                gain = (cost[s] - ct[k]) / max(cost[s], 1e-300)
                dx = np.max(np.abs(np.array(trials[k]) - x[s]))
                x[s], R[s], cost[s] = trials[k], Rt[k], ct[k]
                mu[s] = max(owner[k][1] / 3.0, 1e-8)
                if gain < 1e-7 or dx < 1e-6:
                    active[s] = False
            else:
                mu[s] *= 30.0
                if mu[s] > 1e6:
                    active[s] = False
        if progress is not None:
            progress(f"LM iteration {it}: best cost {np.min(cost):.6g}")
    return x, R, cost, it


def _jacobian(pr: _Problem, x: np.ndarray, R: np.ndarray, h: float) -> np.ndarray:
    """Central-difference Jacobian ``dR/dx`` at ``x`` (one simulator call)."""
    p = x.size
    pts = []
    for j in range(p):
        for sgn in (1.0, -1.0):
            xp = x.copy()
            xp[j] = min(max(xp[j] + sgn * h, 0.0), 1.0)
            pts.append(xp)
    pts = np.array(pts)
    Rp, cp = pr.evaluate(pts)
    J = np.empty((R.size, p))
    for j in range(p):
        hp, hm = pts[2 * j, j] - x[j], x[j] - pts[2 * j + 1, j]
        okp, okm = np.isfinite(cp[2 * j]) and hp > 0, np.isfinite(cp[2 * j + 1]) and hm > 0
        if okp and okm:
            J[:, j] = (Rp[2 * j] - Rp[2 * j + 1]) / (hp + hm)
        elif okp:
            J[:, j] = (Rp[2 * j] - R) / hp
        elif okm:
            J[:, j] = (R - Rp[2 * j + 1]) / hm
        else:
            J[:, j] = np.nan
    return J
