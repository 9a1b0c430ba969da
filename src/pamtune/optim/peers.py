"""Peer optimisers behind the pamtune ask/tell protocol.

Each wrapper imports its library in ``_setup`` (so ``import pamtune.optim`` works without them) and
runs the peer in the unit cube.  Failed evaluations are told to the peer as a value worse than
every finite one seen (:func:`pamtune.optim.base.as_finite_worst`).  Points told without having
been asked ("foreign") go to the archive; skopt and Optuna also learn from them, Nevergrad and
pycma do not.

==============  ==================================================  =============================
name            peer                                                recommendation (noisy=True)
==============  ==================================================  =============================
``skopt``       ``skopt.Optimizer`` (GP, gp_hedge), thesis's BO      ``expected-minimum``
``optuna-tpe``  ``optuna.samplers.TPESampler`` in an in-memory study ``gp-mean-evaluated``
``optuna-gp``   ``optuna.samplers.GPSampler`` (needs torch)          ``gp-mean-evaluated``
``ng-tbpsa``    ``nevergrad`` TBPSA, ``deterministic=False``        ``ng-recommend`` (pop. centre)
``ng-ngopt``    ``nevergrad`` NGOpt (needs a budget)                 ``ng-recommend``
``cma``         ``cma.CMAEvolutionStrategy`` + ``cma.NoiseHandler``  ``population-mean``
==============  ==================================================  =============================
"""
from __future__ import annotations

import importlib.util
import warnings
from typing import Any

import numpy as np

from ..errors import ConfigError
from .base import Optimizer, OptionSpec, as_finite_worst, one_of, pos_int, positive
from .recommend import best_mean, gp_mean_evaluated


def _require(module: str, name: str, extra: str = "") -> Any:
    try:
        return importlib.import_module(module)
    except ImportError:
        raise ConfigError("name", name, f"an installed peer: '{name}' needs the Python package "
                          f"'{module}', which is not installed{extra}") from None


def _finite_last(opt: Optimizer, n: int) -> np.ndarray:
    """Last ``n`` told values with failures replaced by a worst finite value."""
    return as_finite_worst(opt.archive[1])[-n:]


class SkoptBO(Optimizer):
    """Bayesian optimisation with scikit-optimize's ``Optimizer`` (the thesis's BO baseline, 7.2).

    GP surrogate (Matern + Gaussian noise, skopt's default for ``base_estimator="GP"``),
    ``acq_func="gp_hedge"``, ``n_initial_points`` random points; ``ask(n>1)`` uses skopt's constant
    liar (``cl_min``).  Recommendation: ``expected-minimum`` (``skopt.expected_minimum``, the
    surrogate's minimum) under noise, ``argmin-observed`` (skopt's ``res.x``) otherwise.
    Cost grows as O(n^3): about 1-3 s per iteration after a few hundred points.
    """

    name = "skopt"
    OPTIONS = {
        "n_initial_points": OptionSpec(10, pos_int, "an integer >= 1", ""),
        "acq_func": OptionSpec("gp_hedge", one_of("gp_hedge", "EI", "PI", "LCB"),
                               "gp_hedge | EI | PI | LCB", ""),
    }

    def _setup(self) -> None:
        skopt = _require("skopt", self.name)
        self._skopt = skopt
        self._opt = skopt.Optimizer([(0.0, 1.0)] * self.dim, base_estimator="GP",
                                    acq_func=self.options["acq_func"],
                                    n_initial_points=int(self.options["n_initial_points"]),
                                    random_state=self.seed)
        self.recommendation_rule = "expected-minimum" if self.noisy else "argmin-observed"

    def _ask(self, n: int) -> tuple[np.ndarray, list[Any]]:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pts = self._opt.ask() if n == 1 else self._opt.ask(n_points=n)
        U = np.asarray([pts] if n == 1 else pts, dtype=float)
        return U, [None] * n

    def _tell(self, U: np.ndarray, y: np.ndarray, tags: list[Any]) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self._opt.tell([list(map(float, u)) for u in U], list(map(float, _finite_last(self, len(y)))))

    def _recommend_unit(self) -> np.ndarray:
        U, y = self.archive
        if not self.noisy:
            return U[int(np.argmin(y))]
        res = self._opt.get_result()
        if not getattr(res, "models", None):
            return best_mean(U, y)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            x, _ = self._skopt.expected_minimum(res, n_random_starts=20, random_state=self.seed or 0)
        return np.asarray(x, dtype=float)


class _OptunaPeer(Optimizer):
    """Optuna sampler run through ``study.ask``/``study.tell`` on an in-memory study."""

    OPTIONS: dict[str, OptionSpec] = {}

    def _sampler(self, optuna: Any) -> Any:
        raise NotImplementedError

    def _setup(self) -> None:
        optuna = _require("optuna", self.name)
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        self._optuna = optuna
        self._dist = {f"x{i}": optuna.distributions.FloatDistribution(0.0, 1.0) for i in range(self.dim)}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self._study = optuna.create_study(sampler=self._sampler(optuna))
        self.recommendation_rule = "gp-mean-evaluated" if self.noisy else "argmin-observed"

    def _ask(self, n: int) -> tuple[np.ndarray, list[Any]]:
        pts, tags = [], []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for _ in range(n):
                t = self._study.ask(self._dist)
                pts.append([t.params[f"x{i}"] for i in range(self.dim)])
                tags.append(t)
        return np.asarray(pts, dtype=float), tags

    def _tell(self, U: np.ndarray, y: np.ndarray, tags: list[Any]) -> None:
        yf = _finite_last(self, len(y))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for u, v, t in zip(U, yf, tags):
                if t is None:
                    self._study.add_trial(self._optuna.trial.create_trial(
                        params={f"x{i}": float(u[i]) for i in range(self.dim)},
                        distributions=self._dist, value=float(v)))
                else:
                    self._study.tell(t, float(v))

    def _recommend_unit(self) -> np.ndarray:
        U, y = self.archive
        if self.noisy:
            return gp_mean_evaluated(U, y)
        return U[int(np.argmin(y))]


class OptunaTPE(_OptunaPeer):
    """Optuna's TPE sampler (Optuna 5 defaults; seeded).  Recommendation: ``gp-mean-evaluated``
    under noise (Optuna's ``best_trial`` is the raw argmin, optuna#4124), else ``argmin-observed``."""

    name = "optuna-tpe"
    OPTIONS = {"n_startup_trials": OptionSpec(10, pos_int, "an integer >= 1", "")}

    def _sampler(self, optuna: Any) -> Any:
        return optuna.samplers.TPESampler(seed=self.seed,
                                          n_startup_trials=int(self.options["n_startup_trials"]))


class OptunaGP(_OptunaPeer):
    """Optuna's GPSampler (needs PyTorch; ``make`` raises a ConfigError naming it when missing)."""

    name = "optuna-gp"
    OPTIONS = {"n_startup_trials": OptionSpec(10, pos_int, "an integer >= 1", "")}

    def _setup(self) -> None:
        if importlib.util.find_spec("torch") is None:
            raise ConfigError("name", self.name, "an installed peer: 'optuna-gp' uses "
                              "optuna.samplers.GPSampler, which needs PyTorch ('torch'), not "
                              "installed; install torch or use 'skopt' for Bayesian optimisation")
        super()._setup()

    def _sampler(self, optuna: Any) -> Any:
        return optuna.samplers.GPSampler(seed=self.seed,
                                         n_startup_trials=int(self.options["n_startup_trials"]),
                                         deterministic_objective=not self.noisy)


class _NevergradPeer(Optimizer):
    """A Nevergrad optimiser on ``ng.p.Array`` in [0, 1]^d, seeded through its ``random_state``."""

    ng_name = ""
    needs_budget = False
    OPTIONS = {"num_workers": OptionSpec(1, pos_int, "an integer >= 1", "Nevergrad num_workers")}

    def _setup(self) -> None:
        ng = _require("nevergrad", self.name)
        if self.needs_budget and self.budget is None:
            raise ConfigError("budget", None, f"an integer >= 1 ('{self.name}' selects its "
                              "algorithm from the budget)")
        p = ng.p.Array(shape=(self.dim,), lower=0.0, upper=1.0)
        p.random_state = np.random.RandomState(self.seed)
        p.function.deterministic = not self.noisy
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self._opt = ng.optimizers.registry[self.ng_name](
                parametrization=p, budget=self.budget, num_workers=int(self.options["num_workers"]))
        self._param = p
        self.recommendation_rule = "ng-recommend"

    def _ask(self, n: int) -> tuple[np.ndarray, list[Any]]:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cands = [self._opt.ask() for _ in range(n)]
        return np.asarray([c.value for c in cands], dtype=float), cands

    def _tell(self, U: np.ndarray, y: np.ndarray, tags: list[Any]) -> None:
        yf = _finite_last(self, len(y))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for v, c in zip(yf, tags):
                if c is not None:
                    self._opt.tell(c, float(v))

    def _recommend_unit(self) -> np.ndarray:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return np.asarray(self._opt.recommend().value, dtype=float)


class NevergradTBPSA(_NevergradPeer):
    """Nevergrad's TBPSA (test-based population-size adaptation, made for noise).
    Recommendation: ``ng-recommend`` = TBPSA's population centre."""

    name = "ng-tbpsa"
    ng_name = "TBPSA"


class NevergradNGOpt(_NevergradPeer):
    """Nevergrad's NGOpt meta-optimiser (chooses from budget, dimension and the noise flag).
    Recommendation: ``ng-recommend`` (the chosen optimiser's ``recommend()``)."""

    name = "ng-ngopt"
    ng_name = "NGOpt"
    needs_budget = True


class PyCMA(Optimizer):
    """pycma's CMA-ES in [0, 1]^d with ``cma.NoiseHandler`` under noise (as ``cma.fmin2`` does).

    Start at the box centre with ``sigma0`` (unit cube), bounds via pycma's ``BoundTransform``.
    Under noise each candidate is evaluated ``noise_handler.evaluations`` times (median), then the
    handler's re-evaluations of a few candidates are asked, and ``sigma`` is multiplied by the
    handler's factor, as in ``cma.fmin``'s ``noise_handler`` loop; re-evaluations are exact
    repeats (``epsilon=0``) and at most ``max_reevals`` per point.  pycma draws from NumPy's
    global random state: the wrapper swaps in its own saved state around every pycma call, so runs
    stay deterministic and other code's global state is left alone.  Asked for more points than
    the current stage has left, it repeats the stage's points (results are aggregated).
    Recommendation: ``population-mean`` (``es.result.xfavorite``) under noise, else
    ``argmin-observed`` (``xbest``).
    """

    name = "cma"
    OPTIONS = {
        "sigma0": OptionSpec(0.3, positive, "a number > 0", "initial step size (unit cube)"),
        "popsize": OptionSpec(None, lambda v: v is None or (pos_int(v) and v >= 2),
                              "None or an integer >= 2", ""),
        "max_reevals": OptionSpec(10, pos_int, "an integer >= 1", "noise handler's maximum"),
    }

    def _setup(self) -> None:
        cma = _require("cma", self.name)
        self._cma = cma
        # pycma needs d >= 2: a 1-D problem runs with one dummy coordinate that is never asked
        self._cdim = max(2, self.dim)
        saved = np.random.get_state()
        try:
            np.random.seed((self.seed or 0) % (2 ** 32))
            opts = {"seed": (self.seed or 0) + 1, "bounds": [0.0, 1.0], "verbose": -9}
            if self.options["popsize"]:
                opts["popsize"] = int(self.options["popsize"])
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                self._es = cma.CMAEvolutionStrategy(np.full(self._cdim, 0.5), float(self.options["sigma0"]), opts)
            self._nh = (cma.NoiseHandler(self._cdim, maxevals=[1, 1, int(self.options["max_reevals"])],
                                         reevals=2 + self._es.popsize // 20,
                                         epsilon=0, parallel=True) if self.noisy else None)
            self._np_state = np.random.get_state()
        finally:
            np.random.set_state(saved)
        self.recommendation_rule = "population-mean" if self.noisy else "argmin-observed"
        self.generation = 0
        self._new_generation()

    def _with_state(self, fn: Any, *a: Any) -> Any:
        saved = np.random.get_state()
        np.random.set_state(self._np_state)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return fn(*a)
        finally:
            self._np_state = np.random.get_state()
            np.random.set_state(saved)

    def _new_generation(self) -> None:
        self._X = [np.asarray(x, dtype=float) for x in self._with_state(self._es.ask)]
        k = int(self._nh.evaluations) if self._nh is not None else 1
        self._stage = "a"
        self._plan = [(i, self._X[i]) for i in range(len(self._X)) for _ in range(k)]
        self._vals: dict[int, list[float]] = {i: [] for i in range(len(self._X))}
        self._need = {i: k for i in range(len(self._X))}
        self._cursor = 0

    def _ask(self, n: int) -> tuple[np.ndarray, list[Any]]:
        pts, tags = [], []
        for _ in range(n):
            i, x = self._plan[self._cursor % len(self._plan)]
            self._cursor += 1
            pts.append(x[: self.dim])
            tags.append((self.generation, self._stage, i))
        return np.asarray(pts), tags

    def _tell(self, U: np.ndarray, y: np.ndarray, tags: list[Any]) -> None:
        yf = _finite_last(self, len(y))
        for v, t in zip(yf, tags):
            if t is None or t[0] != self.generation or t[1] != self._stage:
                continue
            self._vals[t[2]].append(float(v))
        if all(len(self._vals[i]) >= self._need[i] for i in self._vals):
            self._advance()

    def _advance(self) -> None:
        if self._stage == "a":
            self._fit = [float(np.median(self._vals[i])) for i in range(len(self._X))]
            if self._nh is None:
                self._with_state(self._es.tell, self._X, self._fit)
                self.generation += 1
                self._new_generation()
                return
            idx = self._with_state(self._nh.indices, self._fit)
            self._idx = [int(i) for i in idx]
            evals = int(self._nh.evaluations)
            self._stage = "b"
            self._plan = [(i, self._X[i]) for i in self._idx for _ in range(evals)]
            self._vals = {i: [] for i in self._idx}
            self._need = {i: evals for i in self._idx}
            self._cursor = 0
            if not self._plan:
                self._finish_noisy_generation()
            return
        self._finish_noisy_generation()

    def _finish_noisy_generation(self) -> None:
        vals, X = self._vals, self._X

        def recorded(xs: list[Any], *args: Any) -> list[float]:
            # the handler re-evaluates [X_i] * evals: answer with the recorded repeats of X_i
            i = next(j for j in vals if np.array_equal(np.asarray(xs[0], dtype=float), X[j]))
            v = list(vals[i])
            return (v * (len(xs) // max(len(v), 1) + 1))[: len(xs)]

        self._with_state(self._es.tell, self._X, self._fit)
        factor = self._with_state(self._nh, self._X, self._fit, recorded, self._es.ask)
        self._es.sigma *= float(factor)
        self.generation += 1
        self._new_generation()

    @property
    def natural_batch(self) -> int:
        """Points per ask that fill one generation without repeats (a study asks at most this
        many when its batch is not set)."""
        return int(self._es.popsize)

    def _done(self) -> bool:
        return bool(self._es.stop())

    def _recommend_unit(self) -> np.ndarray:
        r = self._es.result
        if self.noisy or r.xbest is None:
            return np.clip(np.asarray(r.xfavorite, dtype=float)[: self.dim], 0.0, 1.0)
        return np.clip(np.asarray(r.xbest, dtype=float)[: self.dim], 0.0, 1.0)


class BoTorchBO(Optimizer):
    """Bayesian optimisation with BoTorch: a noisy GP and qLogNoisyExpectedImprovement.

    Model: ``botorch.models.SingleTaskGP`` (Matérn-5/2 ARD, noise level learned: a *noisy* GP)
    on the last ``max_points`` evaluations, inputs in the unit cube, outputs standardised
    (BoTorch maximises: pamtune tells it ``-y``), fitted with ``fit_gpytorch_mll``.  Acquisition:
    ``qLogNoisyExpectedImprovement`` (Ament et al. 2023) over the observed points, maximised with
    ``optimize_acqf`` (``num_restarts`` starts from ``raw_samples`` quasi-random points);
    ``ask(n)`` asks for a q-batch of ``n``.  The first ``n_initial_points`` points are a scrambled
    Sobol sequence.  Recommendation: ``gp-posterior-mean`` = the evaluated point with the best
    GP posterior mean (Ax's in-sample "best point" rule), under noise; ``argmin-observed``
    otherwise.  Needs ``torch`` and ``botorch`` (``pip install 'pamtune[bo]'``); CPU, double
    precision, one thread.  Cost per step grows as O(n^3) in the points used.
    """

    name = "botorch"
    OPTIONS = {
        "n_initial_points": OptionSpec(None, lambda v: v is None or pos_int(v), "None or an integer >= 1",
                                       "Sobol points before the GP (None: max(5, 2d))"),
        "max_points": OptionSpec(200, lambda v: pos_int(v) and v >= 5, "an integer >= 5",
                                 "most recent evaluations the GP is fitted to"),
        "num_restarts": OptionSpec(4, pos_int, "an integer >= 1", "optimize_acqf restarts"),
        "raw_samples": OptionSpec(128, pos_int, "an integer >= 1", "optimize_acqf raw samples"),
    }

    def _setup(self) -> None:
        if importlib.util.find_spec("torch") is None:
            raise ConfigError("name", self.name, "an installed peer: 'botorch' needs PyTorch "
                              "('torch') and 'botorch', not installed (pip install 'pamtune[bo]')")
        _require("botorch", self.name, " (pip install 'pamtune[bo]')")
        import torch

        self._torch = torch
        n0 = self.options["n_initial_points"]
        self._n0 = int(n0) if n0 is not None else max(5, 2 * self.dim)
        from scipy.stats import qmc

        self._sobol = qmc.Sobol(self.dim, scramble=True, seed=self.seed)
        self._n_sobol = 0
        self._model = None
        self._model_n = -1
        self.recommendation_rule = "gp-posterior-mean" if self.noisy else "argmin-observed"

    def _data(self) -> tuple[Any, Any, float, float]:
        torch = self._torch
        U, y = self.archive
        U, y = U[-int(self.options["max_points"]):], as_finite_worst(y)[-int(self.options["max_points"]):]
        mu, sd = float(y.mean()), float(y.std()) or 1.0
        X = torch.tensor(U, dtype=torch.double)
        Y = torch.tensor(-(y - mu) / sd, dtype=torch.double).unsqueeze(-1)
        return X, Y, mu, sd

    def _fit(self) -> Any:
        if self._model is not None and self._model_n == self.n_told:
            return self._model
        torch = self._torch
        from botorch.fit import fit_gpytorch_mll
        from botorch.models import SingleTaskGP
        from gpytorch.mlls import ExactMarginalLogLikelihood

        X, Y, _, _ = self._data()
        torch.manual_seed(self.seed or 0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = SingleTaskGP(X, Y)
            mll = ExactMarginalLogLikelihood(model.likelihood, model)
            try:
                fit_gpytorch_mll(mll)
            except Exception:  # a failed hyper-parameter fit keeps the initial hyper-parameters
                pass
        self._model, self._model_n = model, self.n_told
        return model

    def _ask(self, n: int) -> tuple[np.ndarray, list[Any]]:
        torch = self._torch
        if self.n_told < self._n0 or np.ptp(self.archive[1][np.isfinite(self.archive[1])]
                                             if np.isfinite(self.archive[1]).any() else [0.0]) == 0:
            U = self._sobol.random(n)
            self._n_sobol += n
            return U, [None] * n
        from botorch.acquisition.logei import qLogNoisyExpectedImprovement
        from botorch.optim import optimize_acqf

        prev = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            model = self._fit()
            X, _, _, _ = self._data()
            torch.manual_seed((self.seed or 0) + self.n_told)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                acq = qLogNoisyExpectedImprovement(model, X_baseline=X, prune_baseline=True)
                cand, _ = optimize_acqf(acq, bounds=torch.stack([torch.zeros(self.dim, dtype=torch.double),
                                                                 torch.ones(self.dim, dtype=torch.double)]),
                                        q=n, num_restarts=int(self.options["num_restarts"]),
                                        raw_samples=int(self.options["raw_samples"]))
        finally:
            torch.set_num_threads(prev)
        return cand.detach().numpy().astype(float), [None] * n

    def _tell(self, U: np.ndarray, y: np.ndarray, tags: list[Any]) -> None:
        self._model = None  # refitted lazily

    def _recommend_unit(self) -> np.ndarray:
        U, y = self.archive
        if not self.noisy:
            return U[int(np.argmin(y))]
        if self.n_told < 3 or np.ptp(as_finite_worst(y)) == 0:
            return best_mean(U, y)
        torch = self._torch
        prev = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            model = self._fit()
            X, _, _, _ = self._data()
            with torch.no_grad():
                m = model.posterior(X).mean.squeeze(-1).numpy()
        finally:
            torch.set_num_threads(prev)
        return X.numpy()[int(np.argmax(m))]  # the model is of -y: max mean = min expected y


class SMAC3(Optimizer):
    """SMAC3's Bayesian optimisation (random-forest surrogate, ``HyperparameterOptimizationFacade``)
    run through ``smac.ask``/``smac.tell``.

    The scenario is non-deterministic under noise: SMAC's intensifier then re-evaluates promising
    configurations (``max_config_calls`` times at most) and compares configurations on their
    means.  Initial design: SMAC's Sobol design with ``n_initial_points`` points.  SMAC writes its
    run history to a private temporary directory (removed with the optimiser).  Points told
    without being asked go to the archive only.  Recommendation: ``smac-incumbent`` (SMAC's own
    noise-aware rule: the incumbent, best mean over its evaluations) under noise,
    ``argmin-observed`` otherwise.  Needs ``smac`` (``pip install smac``).
    """

    name = "smac"
    OPTIONS = {
        "n_initial_points": OptionSpec(None, lambda v: v is None or pos_int(v), "None or an integer >= 1",
                                       "initial design size (None: max(5, 2d))"),
        "max_config_calls": OptionSpec(3, pos_int, "an integer >= 1",
                                       "evaluations of one configuration by the intensifier"),
    }

    def _setup(self) -> None:
        _require("smac", self.name, " (pip install smac)")
        import logging
        import shutil
        import tempfile
        import weakref

        from ConfigSpace import ConfigurationSpace, Float
        from smac import HyperparameterOptimizationFacade as HPO
        from smac import Scenario

        logging.getLogger("smac").setLevel(logging.ERROR)
        self._dir = tempfile.mkdtemp(prefix="pamtune-smac-")
        weakref.finalize(self, shutil.rmtree, self._dir, True)
        cs = ConfigurationSpace(seed=self.seed or 0)
        cs.add([Float(f"x{i}", (0.0, 1.0)) for i in range(self.dim)])
        n_trials = max(10 * (self.budget or 1000), 100)  # ask keeps working after the budget
        sc = Scenario(cs, deterministic=not self.noisy, n_trials=n_trials, seed=self.seed or 0,
                      output_directory=self._dir)
        n0 = self.options["n_initial_points"] or max(5, 2 * self.dim)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self._smac = HPO(sc, lambda config, seed=0: 0.0, overwrite=True, logging_level=40,
                             initial_design=HPO.get_initial_design(sc, n_configs=int(n0)),
                             intensifier=HPO.get_intensifier(
                                 sc, max_config_calls=int(self.options["max_config_calls"])))
        from smac.runhistory.dataclasses import TrialValue

        self._TrialValue = TrialValue
        self.recommendation_rule = "smac-incumbent" if self.noisy else "argmin-observed"

    def _ask(self, n: int) -> tuple[np.ndarray, list[Any]]:
        pts, tags = [], []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for _ in range(n):
                info = self._smac.ask()
                pts.append([float(info.config[f"x{i}"]) for i in range(self.dim)])
                tags.append(info)
        return np.asarray(pts, dtype=float), tags

    def _tell(self, U: np.ndarray, y: np.ndarray, tags: list[Any]) -> None:
        yf = _finite_last(self, len(y))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for v, info in zip(yf, tags):
                if info is not None:
                    self._smac.tell(info, self._TrialValue(cost=float(v)))

    def _recommend_unit(self) -> np.ndarray:
        U, y = self.archive
        if not self.noisy:
            return U[int(np.argmin(y))]
        inc = self._smac.intensifier.get_incumbent()
        if inc is None:
            return best_mean(U, y)
        return np.clip(np.array([float(inc[f"x{i}"]) for i in range(self.dim)]), 0.0, 1.0)
