"""Each algorithm against its thesis description (fig. 22, eq. 7.1, eq. 7.6-7.7, eq. 4.10)."""
from __future__ import annotations

import numpy as np
import pytest

import pamtune.optim as po
from pamtune.optim.ga import rank_probabilities
from pamtune.optim.swoa import thesis_probabilities


# ------------------------------------------------------------------------------------------ SA
def _sa(**kw):
    base = dict(T0=2.0, alpha=0.5, n_init=1, max_iter=10 ** 9, max_accepted=10 ** 9, max_equal=10 ** 9)
    base.update(kw)
    return po.make("sa", bounds=[(0, 1), (0, 1)], seed=3, **base)


@pytest.mark.parametrize("dE", [0.5, 1.0, 2.5])
def test_sa_metropolis_acceptance_frequency(dE):
    opt = _sa()
    opt.tell(opt.ask(1), [0.0])  # the initial solution
    T = opt.T
    assert T == pytest.approx(2.0 * 0.5), "fig. 22 line 4: the first level runs at T0 * alpha"
    n, acc = 4000, 0
    for _ in range(n):
        X = opt.ask(1)
        before = opt.n_accept_total
        opt.tell(X, [opt.Fx + dE])
        acc += opt.n_accept_total - before
    p = np.exp(-dE / T)
    assert abs(acc / n - p) < 4 * np.sqrt(p * (1 - p) / n)


def test_sa_downhill_and_equal_always_accepted():
    opt = _sa()
    opt.tell(opt.ask(1), [0.0])
    for dE in (-1.0, -1e-9, 0.0):
        X = opt.ask(1)
        before = opt.n_accept_total
        opt.tell(X, [opt.Fx + dE])
        assert opt.n_accept_total == before + 1
        assert np.allclose(opt.x, opt.to_unit(X[0]))


def test_sa_crystallisation_counter_and_single_parameter_step():
    opt = _sa(select="cyclic")
    opt.tell(opt.ask(1), [0.0])
    x0 = opt.x.copy()
    for i in range(6):
        X = opt.ask(1)
        changed = np.nonzero(opt.to_unit(X[0]) != x0)[0]
        assert changed.size <= 1 and (changed.size == 0 or changed[0] == i % 2)
        opt.tell(X, [1e9])  # rejected: negative feedback
    assert list(opt.c) == [4, 4]
    X = opt.ask(1)  # k = 0
    opt.tell(X, [-1.0])  # accepted: positive feedback resets c_k
    assert list(opt.c) == [1, 4]


def test_sa_step_is_mean_of_ck_uniforms():
    """With c_k large the step (1/c_k) sum U(-1/2, 1/2) has sd 1/sqrt(12 c_k)."""
    opt = _sa(select="cyclic", delta_r=0.2)
    opt.tell(opt.ask(1), [0.0])
    opt.x = np.array([0.5, 0.5])
    opt.c[:] = 50
    steps = []
    for _ in range(2000):
        u = opt._propose()[0]
        steps.append((u - opt.x).sum())
    sd = 0.2 / np.sqrt(12 * 50)
    assert np.std(steps) == pytest.approx(sd, rel=0.1)


def test_sa_global_condition_frozen():
    opt = _sa(max_iter=5)
    opt.tell(opt.ask(1), [0.0])
    for _ in range(5):
        opt.tell(opt.ask(1), [1e9])
    assert opt.frozen and opt.done


def test_sa_termination_after_max_equal_solutions():
    opt = _sa(max_equal=7)
    opt.tell(opt.ask(1), [1.0])
    for i in range(7):
        assert not opt.done
        opt.tell(opt.ask(1), [1.0])
    assert opt.stopped_equal and opt.done


def test_sa_local_condition_advances_temperature():
    opt = _sa(max_iter=3, max_accepted=2)
    opt.tell(opt.ask(1), [0.0])
    T1 = opt.T
    for _ in range(2):
        opt.tell(opt.ask(1), [opt.Fx - 1])
    assert opt.T == pytest.approx(T1 * 0.5) and opt.temperature_level == 2


def test_sa_dead_zone_repeats_and_averages():
    opt = _sa(dead_zone=1.0, max_repeats=3)
    opt.tell(opt.ask(1), [0.0])
    x = opt.from_unit(opt.x)
    Xs = opt.ask(1)
    opt.tell(Xs, [0.5])  # |dE| < delta: undecided
    R = opt.ask(2)
    assert np.allclose(R[0], Xs[0]) and np.allclose(R[1], x), "asks the proposal and x again"
    before = opt.n_decisions
    opt.tell(R, [3.5, 0.0])  # means: x* = 2.0, x = 0.0 -> dE = 2 > delta: decided now
    assert opt.n_decisions == before + 1
    assert opt.Fn == 2, "both points now have two evaluations"
    accepted = opt.n_accept_total == 1
    assert opt.Fx == pytest.approx(2.0 if accepted else 0.0), "the state keeps the averaged value"


def test_sa_dead_zone_gives_up_after_max_repeats():
    opt = _sa(dead_zone=10.0, max_repeats=2)
    opt.tell(opt.ask(1), [0.0])
    opt.tell(opt.ask(1), [0.1])
    for _ in range(2):
        R = opt.ask(2)
        opt.tell(R, [0.1, 0.0])
    assert opt._decision is None and opt.n_decisions == 1


# ------------------------------------------------------------------------------------------ GA
@pytest.mark.parametrize("n, pc", [(1, 0.3), (2, 0.5), (10, 0.2), (37, 0.05)])
def test_eq_7_1_probabilities(n, pc):
    p = rank_probabilities(n, pc)
    assert p.sum() == pytest.approx(1.0, abs=1e-12)
    for r in range(1, n):
        assert p[r - 1] == pytest.approx(pc * (1 - pc) ** (r - 1))
    assert p[-1] == pytest.approx((1 - pc) ** (n - 1))
    if n > 2:
        assert np.all(np.diff(p[:-1]) < 0), "better ranks are more likely"


def test_ga_elitism_keeps_the_best():
    opt = po.make("ga", bounds=[(-1, 1)] * 3, seed=0, pop_size=8, elite=1, reevaluate_elite=False)
    f = lambda X: np.sum(X ** 2, axis=1)
    best_so_far = np.inf
    for g in range(6):
        X = opt.ask(8 if g == 0 else 7)
        y = f(X)
        best_so_far = min(best_so_far, y.min())
        opt.tell(X, y)
        P, Py = opt.population
        assert Py[0] == pytest.approx(best_so_far), "the best individual survives"
    assert opt.generation == 6


def test_ga_selection_uses_rank_probabilities():
    opt = po.make("ga", bounds=[(0, 1)], seed=1, pop_size=5, pc=0.5, crossover_rate=0.0,
                  mutation_rate=0.0, elite=0)
    X = opt.ask(5)
    opt.tell(X, X[:, 0])  # rank = order of the value
    ranked = opt.population[0][:, 0]
    kids = np.array([opt._child()[0] for _ in range(4000)])
    freq = np.array([(kids == v).mean() for v in ranked])
    assert np.allclose(freq, rank_probabilities(5, 0.5), atol=0.03)


# ------------------------------------------------------------------------------------------ SWOA
def test_eq_7_6_probabilities():
    J = np.array([-3.0, -1.0, 2.0, 5.0])
    P = thesis_probabilities(J, J_max=5.0, J_best=-3.0)
    w = np.abs((J - 5.0) / J) * np.exp(-(J + 3.0))
    assert np.allclose(P, w / w.sum()) and P[-1] == 0
    P0 = thesis_probabilities(np.array([0.0, 1.0, 2.0]), 2.0, 0.0)  # J_i = 0: chosen a.s.
    assert P0[0] == pytest.approx(1.0) and P0.sum() == pytest.approx(1.0)
    Pn = thesis_probabilities(np.array([1.0, np.inf, np.nan]), 1.0, 1.0)  # all zero -> uniform
    assert np.allclose(Pn, 1 / 3)


def test_eq_7_6_depends_on_offset_but_swoa_chooser_does_not():
    J = np.array([1.0, 2.0, 4.0, 8.0])
    a = thesis_probabilities(J, J.max(), J.min())
    b = thesis_probabilities(J + 100.0, J.max() + 100.0, J.min() + 100.0)
    assert not np.allclose(a, b)
    opt = po.make("swoa", bounds=[(0, 1)], seed=0)
    assert np.allclose(opt._probabilities(J), opt._probabilities(10 * J + 100.0))


@pytest.mark.parametrize("name, xi", [("swoa-thesis", 0.8), ("swoa", 0.7), ("swoa", [0.9, 0.5])])
def test_swoa_window_shrinks_by_xi_and_best_is_candidate(name, xi):
    opt = po.make(name, bounds=[(-5, 5), (0, 1)], seed=4, xi=xi, n_samples=6)
    f = lambda X: (X[:, 0] - 1) ** 2 + X[:, 1]
    rng = np.random.default_rng(0)
    for _ in range(8):
        X = opt.ask(6)
        opt.tell(X, f(X) + rng.normal(0, 0.1, 6))
    W = opt.windows
    assert len(W) == 8
    xi = np.broadcast_to(np.asarray(xi, float), (2,))
    U, y = opt.archive
    for i in range(len(W) - 1):
        assert np.allclose(W[i + 1]["eps"], W[i]["eps"] * xi), "eq. 7.7"
        assert np.allclose(W[i + 1]["centre"], W[i]["chosen"]), "next window centred at the choice"
    for w in W:
        assert np.all(w["samples"] >= w["lo"] - 1e-12) and np.all(w["samples"] <= w["hi"] + 1e-12)
        assert np.all(w["lo"] >= 0) and np.all(w["hi"] <= 1)
        it = w["iteration"]
        seen = U[: (it + 1) * 6]
        if name == "swoa-thesis":
            best = seen[int(np.argmin(y[: (it + 1) * 6]))]
            assert any(np.allclose(c, best) for c in w["candidates"]), "best-so-far is a candidate"
        assert len(w["candidates"]) > 6


def test_swoa_shifted_window_keeps_its_size():
    opt = po.make("swoa", bounds=[(0, 1)] * 2, seed=0, xi=0.5)
    opt.centre = np.array([0.01, 0.99])
    opt.eps = np.array([0.2, 0.2])
    lo, hi = opt.window_bounds()
    assert np.allclose(hi - lo, 0.2) and np.all(lo >= 0) and np.all(hi <= 1)


def test_swoa_budget_aware_xi():
    opt = po.make("swoa", bounds=[(0, 1)] * 2, seed=0, budget=88, n_samples=8, final_window=0.25)
    assert opt.xi[0] ** ((88 - 8) / 8) == pytest.approx(0.25)


# ------------------------------------------------------------------------------------------ others
def test_fdgd_follows_eq_4_10_on_a_quadratic():
    opt = po.make("fdgd", bounds=[(0, 1), (0, 1)], seed=0, learning_rate=0.2, fd_step=0.01)
    f = lambda X: np.sum((X - np.array([0.3, 0.7])) ** 2, axis=1)
    x0 = opt.x.copy()
    X = opt.ask(4)
    opt.tell(X, f(X))
    grad = 2 * (x0 - [0.3, 0.7])
    assert np.allclose(opt.x, x0 - 0.2 * grad, atol=1e-9), "x1 = x0 - gamma grad F(x0)"
    while not opt.done and opt.n_told < 2000:
        X = opt.ask(4)
        opt.tell(X, f(X))
    assert np.allclose(opt.recommend(), [0.3, 0.7], atol=1e-3)


def test_grid_covers_the_box_and_stops():
    opt = po.make("grid", bounds=[(-1, 1), (0, 4)], seed=0, budget=30)
    assert opt.points_per_dim == 5
    X = opt.ask(25)
    assert len({tuple(x) for x in X}) == 25 and X.min(0).tolist() == [-1, 0] and X.max(0).tolist() == [1, 4]
    opt.tell(X, np.sum(X ** 2, axis=1))
    assert opt.done and np.allclose(opt.recommend(), [0, 0])


def test_random_is_uniform():
    opt = po.make("random", bounds=[(2, 4)], seed=0)
    X = opt.ask(20000)
    assert abs(X.mean() - 3) < 0.02 and X.min() >= 2 and X.max() <= 4


@pytest.mark.parametrize("name", ["sa", "ga", "swoa", "swoa-thesis", "random"])
def test_improves_on_deterministic_sphere(name):
    """Sanity: every optimiser gets a deterministic 2-D sphere well below a random guess."""
    opt = po.make(name, bounds=[(-5, 5)] * 2, seed=0, budget=300)
    f = lambda X: np.sum((X - 1.0) ** 2, axis=1)
    for _ in range(150):
        X = opt.ask(2)
        opt.tell(X, f(X))
    assert f(opt.recommend()[None])[0] < 0.5


def test_separable_local_model_recovers_a_separable_quadratic():
    from pamtune.optim.recommend import fit_local_quadratic

    rng = np.random.default_rng(0)
    U = rng.random((40, 3))
    f = lambda U: 2 * (U[:, 0] - 0.3) ** 2 + (U[:, 1] - 0.6) ** 2 + 3 * (U[:, 2] - 0.5) ** 2
    m = fit_local_quadratic(U, f(U), np.full(3, 0.5), bandwidth=10.0, ridge=1e-12, diag=True)
    assert np.allclose(m.minimiser(np.zeros(3), np.ones(3)), [0.3, 0.6, 0.5], atol=1e-6)
    assert np.allclose(m.H, np.diag(np.diag(m.H))), "no cross terms"
    # too few points for the full model (10 coefficients) but enough for the separable one (7)
    assert fit_local_quadratic(U[:12], f(U[:12]), np.full(3, 0.5), 10.0) is None
    assert fit_local_quadratic(U[:12], f(U[:12]), np.full(3, 0.5), 10.0, diag=True) is not None
    opt = po.make("swoa", bounds=[(0, 1)] * 3, seed=1, noisy=True, budget=60, model="diag")
    while not opt.done:
        X = opt.ask(4)
        opt.tell(X, f(X))
    assert f(opt.recommend()[None])[0] < 0.05


def test_swoa_model_min_does_not_extrapolate_beyond_its_data():
    """Noisy objective whose minimum over the box is on the face x0 = 0: the recommendation stays
    within the range of the evaluated points of the final window (the local quadratic is not
    trusted beyond its data; on the virtual bench it once recommended kp = 0)."""
    rng = np.random.default_rng(5)
    opt = po.make("swoa", bounds=[(0.0, 1.0), (0.0, 1.0)], seed=3, noisy=True, budget=300)
    assert opt.recommendation_rule == "model-min"
    while opt.n_told < 300 and not opt.done:
        X = opt.ask(10)
        y = (X[:, 0] + 0.5) ** 2 + (X[:, 1] - 0.5) ** 2 + 0.05 * rng.standard_normal(len(X))
        opt.tell(X, y)
    rec = opt.recommend()
    lo, hi = opt.window_bounds()
    U, _ = opt.archive
    inwin = np.all((U >= lo - 1e-12) & (U <= hi + 1e-12), axis=1)
    assert inwin.sum() > 2
    assert np.all(rec >= U[inwin].min(axis=0) - 1e-9) and np.all(rec <= U[inwin].max(axis=0) + 1e-9)
    assert rec[0] < 0.15 and abs(rec[1] - 0.5) < 0.15   # and it is still near the best corner
