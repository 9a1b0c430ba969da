"""Ask/tell optimisers for box-bounded continuous parameters (controller tuning, thesis ch. 4-7).

Use :func:`make` to build one by name and :func:`available` to list the names::

    import pamtune.optim as po
    opt = po.make("swoa", bounds=[(0, 500), (0, 200), (0, 20)], seed=0, noisy=True, budget=300)
    X = opt.ask(4); opt.tell(X, y); opt.recommend()

The protocol is described in :mod:`pamtune.optim.base`, the algorithms in their modules and in
``docs/optimizers.md``.  Peer libraries (scikit-optimize, Optuna, Nevergrad, pycma) are imported
only when one of their wrappers is made; :func:`as_optuna_sampler` turns any pamtune algorithm into
an Optuna sampler.
"""
from __future__ import annotations

import importlib
from typing import Any, Sequence

import numpy as np

from ..errors import ConfigError
from .base import Optimizer, OptionSpec

__all__ = ["Optimizer", "OptionSpec", "make", "available", "get_class", "as_optuna_sampler",
           "REGISTRY", "PEERS", "DEFAULT"]

#: The default tuner for noisy, budgeted studies: what ``pamtune tune`` and
#: :func:`pamtune.study.tune` use when no optimiser is named.  Chosen by measurement on the
#: development part of the bbob-noisy suite and J1/J2 (docs/optimizers.md, "The default tuner");
#: ``swoa`` and ``swoa-thesis`` stay for the thesis's comparisons.
DEFAULT = "ncma"

#: name -> "module:Class" (relative to this package); peers are imported lazily.
REGISTRY: dict[str, str] = {
    "random": "simple:RandomSearch",
    "grid": "simple:GridSearch",
    "fdgd": "simple:FiniteDifferenceGD",
    "sa": "sa:SimulatedAnnealing",
    "ga": "ga:GeneticAlgorithm",
    "swoa-thesis": "swoa:SWOAThesis",
    "swoa": "swoa:SWOA",
    "ncma": "ncma:NoisyCMA",
    "ncma-swoa": "hybrid:CMAThenSWOA",
    "ncma-auto": "hybrid:NoisyAuto",
    "skopt": "peers:SkoptBO",
    "optuna-tpe": "peers:OptunaTPE",
    "optuna-gp": "peers:OptunaGP",
    "ng-tbpsa": "peers:NevergradTBPSA",
    "ng-ngopt": "peers:NevergradNGOpt",
    "cma": "peers:PyCMA",
    "botorch": "peers:BoTorchBO",
    "smac": "peers:SMAC3",
}

#: Names whose implementation wraps a peer library.
PEERS = ("skopt", "optuna-tpe", "optuna-gp", "ng-tbpsa", "ng-ngopt", "cma", "botorch", "smac")


def available(include_peers: bool = True) -> list[str]:
    """Registered algorithm names (pamtune's own first, then the peer wrappers)."""
    return [n for n in REGISTRY if include_peers or n not in PEERS]


def get_class(name: str) -> type[Optimizer]:
    """The class registered under ``name`` (raises ConfigError for an unknown name)."""
    if not isinstance(name, str) or name not in REGISTRY:
        raise ConfigError("name", name, "one of " + ", ".join(REGISTRY))
    mod, cls = REGISTRY[name].split(":")
    return getattr(importlib.import_module(f"{__name__}.{mod}"), cls)


def _check_bounds(bounds: Any) -> np.ndarray:
    allowed = "a sequence of (lo, hi) pairs of finite numbers with lo < hi, at least one pair"
    try:
        b = np.asarray(bounds, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError("bounds", bounds, allowed) from None
    if b.ndim != 2 or b.shape[1] != 2 or b.shape[0] < 1:
        raise ConfigError("bounds", bounds, allowed + f" (got shape {b.shape})")
    if not np.all(np.isfinite(b)):
        raise ConfigError("bounds", bounds, allowed + " (non-finite value)")
    bad = np.nonzero(b[:, 0] >= b[:, 1])[0]
    if bad.size:
        i = int(bad[0])
        raise ConfigError(f"bounds[{i}]", tuple(b[i]), "lo < hi")
    return b


def make(name: str, bounds: Sequence[Sequence[float]], seed: int | None = None,
         noisy: bool = False, budget: int | None = None, **options: Any) -> Optimizer:
    """Build a registered optimiser after validating every argument.

    Parameters
    ----------
    name : str
        One of :func:`available`.
    bounds : sequence of (lo, hi)
        Box bounds, ``lo < hi``, finite.
    seed : int or None
        Random seed (``None``: not reproducible).
    noisy : bool
        The objective is noisy (changes defaults and the recommendation rule).
    budget : int or None
        Planned number of evaluations (>= 1); some algorithms need it (``ng-ngopt``) or use it
        for schedules (``swoa``, ``grid``).
    **options
        Algorithm options (see the class's ``OPTIONS`` and docs/optimizers.md).

    Returns
    -------
    Optimizer

    Raises
    ------
    pamtune.errors.ConfigError
        Unknown name or option, bad bounds, seed, budget or option value, or a missing peer
        dependency.
    """
    cls = get_class(name)
    b = _check_bounds(bounds)
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
        raise ConfigError("seed", seed, "None or an integer >= 0")
    if budget is not None and (isinstance(budget, bool) or not isinstance(budget, (int, np.integer))
                               or budget < 1):
        raise ConfigError("budget", budget, "None or an integer >= 1")
    if not isinstance(noisy, (bool, np.bool_)):
        raise ConfigError("noisy", noisy, "True or False")
    for k, v in options.items():
        if k not in cls.OPTIONS:
            allowed = ", ".join(cls.OPTIONS) or "no options"
            raise ConfigError(f"{name}.{k}", v, f"options of '{name}': {allowed}")
        spec = cls.OPTIONS[k]
        try:
            ok = spec.check(v)
        except Exception:  # a checker choking on an odd type means "not allowed"
            ok = False
        if not ok:
            raise ConfigError(f"{name}.{k}", v, spec.allowed)
    return cls(b, seed=None if seed is None else int(seed), noisy=bool(noisy),
               budget=None if budget is None else int(budget), **options)


def as_optuna_sampler(name: str, seed: int | None = None, **kwargs: Any) -> Any:
    """An ``optuna.samplers.BaseSampler`` driven by the pamtune algorithm ``name``.

    See :class:`pamtune.optim.optuna_sampler.PamtuneSampler` for the keyword arguments.
    """
    from .optuna_sampler import PamtuneSampler

    return PamtuneSampler(name, seed=seed, **kwargs)
