"""DMD (thesis 4.2.4) on synthetic linear systems with known eigenvalues, DMDc, nonlinear data."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from pamtune.errors import DataError
from pamtune.ident.dmd import dmd, dmdc, hankel, prediction_error, snapshots, truncation_rank

DT = 0.01


def _system(seed=0):
    """Continuous-time 4-state system with eigenvalues -0.5 +/- 3j, -1.2, -0.2."""
    rng = np.random.default_rng(seed)
    blk = np.zeros((4, 4))
    blk[:2, :2] = [[-0.5, 3.0], [-3.0, -0.5]]
    blk[2, 2], blk[3, 3] = -1.2, -0.2
    T = rng.standard_normal((4, 4))
    Ac = T @ blk @ np.linalg.inv(T)
    return Ac, np.array([-0.5 + 3j, -0.5 - 3j, -1.2, -0.2])


def _traj(Ad, x0, n):
    out = np.empty((Ad.shape[0], n))
    out[:, 0] = x0
    for k in range(1, n):
        out[:, k] = Ad @ out[:, k - 1]
    return out


def _sorted(z):
    return np.sort_complex(np.round(np.asarray(z, complex), 12))


def test_recovers_known_eigenvalues_and_continuous_rates():
    Ac, omega = _system()
    Ad = expm(Ac * DT)
    x = _traj(Ad, np.array([1.0, -0.5, 0.3, 2.0]), 200)
    m = dmd(x, dt=DT)
    assert m.rank == 4
    np.testing.assert_allclose(_sorted(m.eigenvalues), _sorted(np.exp(omega * DT)), atol=1e-10)
    np.testing.assert_allclose(_sorted(m.continuous_eigenvalues), _sorted(omega), atol=1e-7)
    np.testing.assert_allclose(m.operator(), Ad, atol=1e-9)


def test_high_dimensional_state_truncated_by_rank_and_energy():
    Ac, omega = _system(1)
    Ad = expm(Ac * DT)
    rng = np.random.default_rng(2)
    Q, _ = np.linalg.qr(rng.standard_normal((60, 4)))  # 4-dim dynamics seen through 60 sensors
    X = Q @ _traj(Ad, np.array([0.3, 1.0, -1.0, 0.5]), 300)
    for kw in ({"rank": 4}, {"energy": 1 - 1e-12}):
        m = dmd(X, dt=DT, **kw)
        assert m.rank == 4
        np.testing.assert_allclose(_sorted(m.continuous_eigenvalues), _sorted(omega), atol=1e-6)
    # held-out initial condition: the rollout (eq. 4.25) reproduces the true trajectory
    x0 = Q @ np.array([-1.0, 0.2, 0.7, 0.1])
    true = Q @ _traj(Ad, Q.T @ x0, 151)
    pred = m.predict(x0, 150)
    assert prediction_error(pred, true)["rel_fro"] < 1e-8
    assert prediction_error(m.predict_reduced(x0, 150), true)["rel_fro"] < 1e-8
    # a lower rank keeps the dominant (slowest) mode
    m2 = dmd(X, rank=2, dt=DT)
    assert m2.rank == 2 and prediction_error(m2.predict(x0, 150), true)["rel_fro"] > 1e-3


def test_several_trajectories_and_noise():
    Ac, omega = _system(3)
    Ad = expm(Ac * DT)
    rng = np.random.default_rng(4)
    trajs = [_traj(Ad, rng.standard_normal(4), 80) for _ in range(3)]
    X, Xp = snapshots(trajs)
    assert X.shape == (4, 3 * 79)
    m = dmd(X, Xp, dt=DT)
    np.testing.assert_allclose(_sorted(m.continuous_eigenvalues), _sorted(omega), atol=1e-7)
    noisy = [t + 1e-5 * rng.standard_normal(t.shape) for t in trajs]
    mn = dmd(*snapshots(noisy), dt=DT)
    np.testing.assert_allclose(_sorted(mn.eigenvalues), _sorted(np.exp(omega * DT)), atol=1e-3)


def test_dmdc_recovers_A_and_B():
    Ac, omega = _system(5)
    Ad = expm(Ac * DT)
    rng = np.random.default_rng(6)
    B = rng.standard_normal((4, 2))
    u = rng.uniform(-1, 1, (2, 300))
    x = np.empty((4, 301))
    x[:, 0] = rng.standard_normal(4)
    for k in range(300):
        x[:, k + 1] = Ad @ x[:, k] + B @ u[:, k]
    m = dmdc(x[:, :-1], x[:, 1:], u, dt=DT)
    np.testing.assert_allclose(m.A, Ad, atol=1e-9)
    np.testing.assert_allclose(m.B, B, atol=1e-9)
    np.testing.assert_allclose(_sorted(m.continuous_eigenvalues), _sorted(omega), atol=1e-6)
    # rollout under held-out inputs
    u2 = rng.uniform(-1, 1, (2, 100))
    xt = np.empty((4, 101))
    xt[:, 0] = rng.standard_normal(4)
    for k in range(100):
        xt[:, k + 1] = Ad @ xt[:, k] + B @ u2[:, k]
    assert prediction_error(m.predict(xt[:, 0], u2), xt)["rel_fro"] < 1e-8


def test_nonlinear_pendulum_with_delay_embedding_reports_error():
    """A damped pendulum (nonlinear): DMD on a delay embedding of the angle predicts a held-out
    stretch with a modest, reported error; exactness is not expected."""
    def f(t, y):
        return [y[1], -9.81 / 0.5 * np.sin(y[0]) - 0.4 * y[1]]

    t = np.arange(0, 12, DT)
    sol = solve_ivp(f, (t[0], t[-1]), [1.2, 0.0], t_eval=t, rtol=1e-10, atol=1e-12)
    theta = sol.y[0]
    d = 40
    H = hankel(theta[None, :], d)
    n_train = 500
    m = dmd(H[:, :n_train], energy=1 - 1e-9, dt=DT)
    horizon = 300
    pred = m.predict(H[:, n_train], horizon)
    err = prediction_error(pred[0], theta[n_train:n_train + horizon + 1])
    print(f"pendulum: rank {m.rank}, held-out rollout rel RMS {err['rel_rms']:.3f}, max {err['max_abs']:.3f} rad")
    assert np.isfinite(err["rel_rms"]) and err["rel_rms"] < 0.05
    # the dominant pair sits near the pendulum's damped small-angle frequency (nonlinearity lowers it)
    w = np.abs(np.imag(m.continuous_eigenvalues))
    w_small = np.sqrt(9.81 / 0.5 - 0.2 ** 2)
    dominant = w[np.argmax(np.abs(m.amplitudes(H[:, 0])))]
    assert 0.7 * w_small < dominant < 1.05 * w_small


def test_bad_inputs():
    with pytest.raises(DataError, match="NaN"):
        dmd(np.array([[1.0, np.nan, 2.0]]))
    with pytest.raises(DataError, match="shape"):
        dmd(np.ones((2, 5)), np.ones((2, 4)))
    assert truncation_rank(np.array([3.0, 1.0, 1e-14])) == 2
    assert truncation_rank(np.array([3.0, 1.0, 0.1]), energy=0.89) == 1  # 9/10.01 = 0.899
    assert truncation_rank(np.array([3.0, 1.0, 0.1]), energy=0.9) == 2
