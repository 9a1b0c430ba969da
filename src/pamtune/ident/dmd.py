"""Dynamic Mode Decomposition (thesis section 4.2.4, eq. 4.13-4.25) and DMD with control.

DMD finds the linear operator ``A`` that best maps each snapshot to the next,
``x_{k+1} = A x_k`` (eq. 4.13), from snapshot matrices ``X = [x_1 ... x_m]`` and
``X' = [x_2 ... x_{m+1}]`` (eq. 4.14-4.16), without forming ``A``:

1. ``X = U S V*`` (eq. 4.18), truncated to rank ``r`` (given, or the smallest rank holding a
   fraction ``energy`` of ``sum(s^2)``);
2. ``A_tilde = U* X' V S^-1`` (eq. 4.23), the ``r x r`` projection ``U* A U`` (eq. 4.21);
3. ``A_tilde W = W Lambda``: its eigenvalues are DMD eigenvalues (those of ``A`` on the
   subspace), and the DMD modes are ``Phi = X' V S^-1 W`` (eq. 4.24, "exact DMD");
4. prediction ``x_hat_k = Phi Lambda^k b0`` (eq. 4.25) with ``b0 = Phi^+ x_0``.

Reading of the thesis where its print is ambiguous: eq. 4.25 writes ``Lambda^t``; the exponent
is the step count ``k = t / dt`` (discrete eigenvalues), equivalently
``exp(omega t)`` with the continuous-time eigenvalues ``omega = log(lambda) / dt``. The
amplitudes ``b0`` are not defined in the text; we use the usual least-squares fit of the initial
state, ``b0 = Phi^+ x_0``. Eq. 4.20 multiplies by ``U*`` of the *truncated* SVD.

DMD with control (DMDc, Proctor, Brunton & Kutz 2016) fits ``x_{k+1} = A x_k + B u_k`` from
``X``, ``X'`` and the input snapshots ``U_in`` (the valve commands of a muscle), by the SVD of
the stacked matrix ``[X; U_in]`` (rank ``p``) and of ``X'`` (rank ``r``, the reduced basis).

For scalar or low-dimensional measurements (a muscle length), :func:`hankel` stacks delayed
copies of the signal so that DMD sees a state of useful dimension.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..errors import ConfigError, DataError

__all__ = ["snapshots", "hankel", "truncation_rank", "DMD", "dmd", "DMDc", "dmdc", "prediction_error"]


def snapshots(trajectories: np.ndarray | Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Snapshot matrices ``X``, ``X'`` (eq. 4.14-4.15) from one or several trajectories.

    Parameters
    ----------
    trajectories : ndarray (n_state, n_time) or sequence of them
        Each column is a state at one sample time; pairs are never formed across trajectories.

    Returns
    -------
    X, Xp : ndarray (n_state, sum(n_time - 1))
    """
    trajs = [trajectories] if isinstance(trajectories, np.ndarray) else list(trajectories)
    xs, xps = [], []
    for i, t in enumerate(trajs):
        t = np.asarray(t)
        if t.ndim == 1:
            t = t[None, :]
        if t.ndim != 2 or t.shape[1] < 2:
            raise DataError(f"trajectory {i}: expected (n_state, n_time >= 2), got shape {t.shape}")
        if not np.all(np.isfinite(t)):
            raise DataError(f"trajectory {i}: contains NaN or inf")
        xs.append(t[:, :-1])
        xps.append(t[:, 1:])
    if len({x.shape[0] for x in xs}) != 1:
        raise DataError("trajectories have different state dimensions")
    return np.hstack(xs), np.hstack(xps)


def hankel(signal: np.ndarray, delays: int) -> np.ndarray:
    """Time-delay embedding: stack ``delays`` shifted copies of a signal (n_ch, n_time).

    Returns an array ``(n_ch * delays, n_time - delays + 1)`` whose column ``k`` is
    ``[s_k; s_{k+1}; ...; s_{k+delays-1}]``.
    """
    s = np.atleast_2d(np.asarray(signal, float))
    if delays < 1 or delays > s.shape[1]:
        raise ConfigError("delays", delays, f"an integer in [1, {s.shape[1]}]")
    m = s.shape[1] - delays + 1
    return np.vstack([s[:, j:j + m] for j in range(delays)])


def truncation_rank(s: np.ndarray, rank: int | None = None, energy: float | None = None,
                    tol: float = 1e-10) -> int:
    """Rank kept: ``rank`` if given, else the smallest one with ``sum(s[:r]^2)/sum(s^2) >=
    energy``, else every singular value above ``tol * s[0]``."""
    s = np.asarray(s, float)
    if s.size == 0 or s[0] == 0:
        raise DataError("snapshot matrix is zero")
    if rank is not None:
        if not 1 <= rank <= s.size:
            raise ConfigError("rank", rank, f"an integer in [1, {s.size}]")
        return int(rank)
    if energy is not None:
        if not 0 < energy <= 1:
            raise ConfigError("energy", energy, "a fraction in (0, 1]")
        c = np.cumsum(s ** 2) / np.sum(s ** 2)
        return int(min(np.searchsorted(c, energy * (1 - 1e-15)) + 1, s.size))
    return int(max(1, np.sum(s > tol * s[0])))


@dataclass
class DMD:
    """A fitted DMD model.

    Attributes
    ----------
    eigenvalues : ndarray (r,)
        Discrete-time eigenvalues ``lambda`` (per sample).
    modes : ndarray (n_state, r)
        DMD modes ``Phi`` (eq. 4.24).
    A_tilde : ndarray (r, r)
        Reduced operator (eq. 4.23).
    basis : ndarray (n_state, r)
        The POD basis ``U_r``.
    singular_values : ndarray
        All singular values of ``X``.
    rank : int
    dt : float or None
        Sample time [s].
    """

    eigenvalues: np.ndarray
    modes: np.ndarray
    A_tilde: np.ndarray
    basis: np.ndarray
    singular_values: np.ndarray
    rank: int
    dt: float | None = None

    @property
    def continuous_eigenvalues(self) -> np.ndarray:
        """``log(lambda) / dt`` [1/s] (needs ``dt``)."""
        if self.dt is None:
            raise ConfigError("dt", None, "a sample time > 0 to get continuous-time eigenvalues")
        return np.log(self.eigenvalues.astype(complex)) / self.dt

    def amplitudes(self, x0: np.ndarray) -> np.ndarray:
        """``b0 = Phi^+ x0`` (least squares)."""
        return np.linalg.lstsq(self.modes, np.asarray(x0, complex), rcond=None)[0]

    def predict(self, x0: np.ndarray, n_steps: int) -> np.ndarray:
        """Rollout ``x_hat_k = Phi Lambda^k b0``, k = 0..n_steps (eq. 4.25).

        Returns
        -------
        ndarray (n_state, n_steps + 1), real part.
        """
        b = self.amplitudes(x0)
        k = np.arange(n_steps + 1)
        vand = self.eigenvalues[:, None] ** k[None, :]
        return np.real(self.modes @ (b[:, None] * vand))

    def predict_reduced(self, x0: np.ndarray, n_steps: int) -> np.ndarray:
        """Rollout in the POD basis, ``z_{k+1} = A_tilde z_k``, ``x = U_r z`` (no eigenvectors;
        robust when ``A_tilde`` is defective)."""
        z = self.basis.conj().T @ np.asarray(x0, float)
        out = np.empty((self.basis.shape[0], n_steps + 1))
        for k in range(n_steps + 1):
            out[:, k] = np.real(self.basis @ z)
            z = self.A_tilde @ z
        return out

    def operator(self) -> np.ndarray:
        """The full operator ``U_r A_tilde U_r*`` (n_state x n_state; only for small states)."""
        return np.real(self.basis @ self.A_tilde @ self.basis.conj().T)


def dmd(X: np.ndarray, Xp: np.ndarray | None = None, *, rank: int | None = None,
        energy: float | None = None, dt: float | None = None) -> DMD:
    """Exact DMD of snapshot pairs (eq. 4.13-4.24).

    Parameters
    ----------
    X : ndarray (n_state, m)
        Snapshots; if ``Xp`` is None, ``X`` is one trajectory and the pairs are its consecutive
        columns.
    Xp : ndarray (n_state, m), optional
        Snapshots one sample later.
    rank, energy : optional
        SVD truncation: a rank, or the fraction of the squared singular values to keep.
    dt : float, optional
        Sample time [s], for :attr:`DMD.continuous_eigenvalues`.
    """
    if Xp is None:
        X, Xp = snapshots(np.asarray(X, float))
    X, Xp = np.asarray(X, float), np.asarray(Xp, float)
    if X.shape != Xp.shape:
        raise DataError(f"X {X.shape} and X' {Xp.shape} differ in shape")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Xp))):
        raise DataError("snapshots contain NaN or inf")
    U, s, Vh = np.linalg.svd(X, full_matrices=False)
    r = truncation_rank(s, rank, energy)
    Ur, sr, Vr = U[:, :r], s[:r], Vh[:r].conj().T
    XpVS = Xp @ Vr / sr[None, :]
    At = Ur.conj().T @ XpVS
    lam, W = np.linalg.eig(At)
    Phi = XpVS @ W
    # a zero eigenvalue gives a zero exact mode; fall back to the projected mode U_r W there
    small = np.abs(lam) < 1e-12
    if small.any():
        Phi[:, small] = Ur @ W[:, small]
    return DMD(lam, Phi, At, Ur, s, r, dt)


@dataclass
class DMDc:
    """A fitted DMD-with-control model ``x_{k+1} = A x_k + B u_k``.

    Attributes
    ----------
    A_tilde, B_tilde : ndarray
        Reduced operators in the basis ``basis`` (``r x r`` and ``r x n_in``).
    basis : ndarray (n_state, r)
        Output basis ``U_hat`` from the SVD of ``X'``.
    eigenvalues, modes : ndarray
        Eigenvalues of ``A_tilde`` and the modes ``Phi = X' V S^-1 U1* U_hat W``.
    rank_in, rank : int
    dt : float or None
    """

    A_tilde: np.ndarray
    B_tilde: np.ndarray
    basis: np.ndarray
    eigenvalues: np.ndarray
    modes: np.ndarray
    rank_in: int
    rank: int
    dt: float | None = None

    @property
    def A(self) -> np.ndarray:
        """Full state matrix ``U_hat A_tilde U_hat*``."""
        return self.basis @ self.A_tilde @ self.basis.conj().T

    @property
    def B(self) -> np.ndarray:
        """Full input matrix ``U_hat B_tilde``."""
        return self.basis @ self.B_tilde

    @property
    def continuous_eigenvalues(self) -> np.ndarray:
        if self.dt is None:
            raise ConfigError("dt", None, "a sample time > 0 to get continuous-time eigenvalues")
        return np.log(self.eigenvalues.astype(complex)) / self.dt

    def predict(self, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Rollout under inputs ``u`` (n_in, n_steps): states (n_state, n_steps + 1)."""
        u = np.atleast_2d(np.asarray(u, float))
        z = self.basis.conj().T @ np.asarray(x0, float)
        out = np.empty((self.basis.shape[0], u.shape[1] + 1))
        out[:, 0] = self.basis @ z
        for k in range(u.shape[1]):
            z = self.A_tilde @ z + self.B_tilde @ u[:, k]
            out[:, k + 1] = self.basis @ z
        return out


def dmdc(X: np.ndarray, Xp: np.ndarray, U_in: np.ndarray, *, rank_in: int | None = None,
         rank: int | None = None, energy: float | None = None, dt: float | None = None) -> DMDc:
    """DMD with control (Proctor, Brunton & Kutz 2016, unknown B).

    Parameters
    ----------
    X, Xp : ndarray (n_state, m)
        Snapshots and their successors.
    U_in : ndarray (n_in, m)
        Inputs applied between each pair.
    rank_in : int, optional
        Truncation of ``[X; U_in]`` (default: numerical rank).
    rank, energy : optional
        Truncation of ``X'`` (the reduced basis).
    """
    X, Xp = np.asarray(X, float), np.asarray(Xp, float)
    Ui = np.atleast_2d(np.asarray(U_in, float))
    if X.shape != Xp.shape or Ui.shape[1] != X.shape[1]:
        raise DataError(f"shapes differ: X {X.shape}, X' {Xp.shape}, U {Ui.shape}")
    n = X.shape[0]
    Om = np.vstack([X, Ui])
    Ut, st, Vth = np.linalg.svd(Om, full_matrices=False)
    p = truncation_rank(st, rank_in)
    Ut, st, Vt = Ut[:, :p], st[:p], Vth[:p].conj().T
    U1, U2 = Ut[:n], Ut[n:]
    Uh, sh, _ = np.linalg.svd(Xp, full_matrices=False)
    r = truncation_rank(sh, rank, energy)
    Uh = Uh[:, :r]
    G = Xp @ Vt / st[None, :]
    At = Uh.conj().T @ G @ U1.conj().T @ Uh
    Bt = Uh.conj().T @ G @ U2.conj().T
    lam, W = np.linalg.eig(At)
    Phi = G @ U1.conj().T @ Uh @ W
    return DMDc(At, Bt, Uh, lam, Phi, p, r, dt)


def prediction_error(predicted: np.ndarray, actual: np.ndarray) -> dict[str, float]:
    """Errors of a rollout against held-out data (same shape).

    Returns
    -------
    dict
        ``rel_fro`` = ||pred - actual||_F / ||actual||_F, ``max_abs``, ``rms``, and ``rel_rms``
        (RMS over the range of the actual data).
    """
    p, a = np.asarray(predicted, float), np.asarray(actual, float)
    if p.shape != a.shape:
        raise DataError(f"prediction {p.shape} and data {a.shape} differ in shape")
    e = p - a
    rng = float(np.ptp(a)) or 1.0
    rms = float(np.sqrt(np.mean(e ** 2)))
    return {"rel_fro": float(np.linalg.norm(e) / (np.linalg.norm(a) or 1.0)),
            "max_abs": float(np.max(np.abs(e))), "rms": rms, "rel_rms": rms / rng}
