"""The ask/tell protocol shared by every pamtune optimiser.

An :class:`Optimizer` minimises a (possibly noisy) objective over a box
``[lo_1, hi_1] x ... x [lo_d, hi_d]``.  It is batch-native and never calls the objective itself::

    opt = pamtune.optim.make("swoa", bounds=[(0, 10), (0, 5)], seed=1, noisy=True)
    while not opt.done:
        X = opt.ask(4)                  # (4, d) array, always inside the bounds
        opt.tell(X, objective(X))      # y may hold nan/inf for failed evaluations
    gains = opt.recommend()            # (d,) the point the optimiser would deploy now

Conventions (the same for all algorithms, including the peer wrappers):

* Internally every algorithm works in the unit cube ``[0, 1]^d``; the base class maps points to
  and from the user's box.
* ``tell`` matches every told row to an earlier asked row with bit-identical coordinates (FIFO for
  repeated points).  Rows that were never asked ("foreign" points, e.g. a trial enqueued by hand in
  Optuna) are kept in the archive, so that archive-based recommendation rules see them, but do not
  drive the algorithm's own search.
* A non-finite ``y`` (nan, +inf or -inf) is a failed evaluation and is treated as the worst
  possible value (``+inf`` internally; algorithms that need finite numbers replace it with a value
  worse than every finite one seen).
* Given ``seed`` and the told history the state is deterministic: a study resumes by
  :meth:`Optimizer.replay`, which re-asks and re-tells the history with the batch size the
  original run used.
* ``ask`` never blocks: when an algorithm is waiting for results of its current stage (a GA
  generation, a SWOA window) and is asked for more points, it returns repeats or extra samples of
  that stage, documented per algorithm.  ``ask`` keeps working after :attr:`done` became true.
"""
from __future__ import annotations

import abc
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, ClassVar, Sequence

import numpy as np

from ..errors import ConfigError

__all__ = ["Optimizer", "OptionSpec", "as_finite_worst"]


@dataclass(frozen=True)
class OptionSpec:
    """Declaration of one algorithm option.

    Parameters
    ----------
    default : Any
        Default value (``None`` means "derived from other settings", documented per option).
    check : callable
        ``check(value) -> bool``; false makes :func:`pamtune.optim.make` raise ``ConfigError``.
    allowed : str
        Human-readable description of the allowed values (used in the error message).
    doc : str
        One-line description.
    """

    default: Any
    check: Callable[[Any], bool]
    allowed: str
    doc: str = ""


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and np.isfinite(v)


def positive(v: Any) -> bool:
    """True for a finite number > 0."""
    return _is_num(v) and v > 0


def nonneg(v: Any) -> bool:
    """True for a finite number >= 0."""
    return _is_num(v) and v >= 0


def pos_int(v: Any) -> bool:
    """True for an integer >= 1."""
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 1


def nonneg_int(v: Any) -> bool:
    """True for an integer >= 0."""
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 0


def unit_open(v: Any) -> bool:
    """True for a number in the open interval (0, 1)."""
    return _is_num(v) and 0 < v < 1


def unit_closed(v: Any) -> bool:
    """True for a number in [0, 1]."""
    return _is_num(v) and 0 <= v <= 1


def one_of(*choices: Any) -> Callable[[Any], bool]:
    """Return a checker accepting exactly ``choices``."""
    return lambda v: v in choices


def as_finite_worst(y: np.ndarray) -> np.ndarray:
    """Replace non-finite values (failed evaluations) by a value worse than every finite one.

    Parameters
    ----------
    y : ndarray
        Objective values, possibly with ``inf``/``nan``.

    Returns
    -------
    ndarray
        A copy where every non-finite entry is ``max(finite) + max(1, max - min)``
        (or ``1.0`` when nothing is finite).
    """
    y = np.array(y, dtype=float)
    bad = ~np.isfinite(y)
    if bad.any():
        fin = y[~bad]
        if fin.size:
            y[bad] = fin.max() + max(1.0, float(fin.max() - fin.min()))
        else:
            y[bad] = 1.0
    return y


class Optimizer(abc.ABC):
    """Abstract ask/tell optimiser over a box (Optuna-sampler style).

    Subclasses implement :meth:`_ask` (points in the unit cube plus a private tag per point),
    :meth:`_tell` and :meth:`_recommend_unit`, and declare their options in :attr:`OPTIONS`.
    Use :func:`pamtune.optim.make` rather than the constructor: it validates the arguments.

    Parameters
    ----------
    bounds : sequence of (lo, hi)
        Box bounds, one pair per parameter, ``lo < hi``, finite.
    seed : int or None
        Seed of the algorithm's random stream; ``None`` draws fresh entropy (not reproducible).
    noisy : bool
        The objective is noisy: algorithms then use their noise-robust settings and a
        recommendation rule other than the raw argmin of observations.
    budget : int or None
        Planned number of evaluations; some algorithms derive schedules from it, and
        :attr:`done` becomes true once that many results were told.
    **options
        Algorithm options, see :attr:`OPTIONS` of each class.

    Attributes
    ----------
    name : str
        Registry name.
    recommendation_rule : str
        The rule :meth:`recommend` applies, e.g. ``"argmin-observed"``, ``"window-centre"``,
        ``"population-mean"``, ``"selected-mean"``, ``"gp-mean-evaluated"``.
    sequential : bool
        True when the algorithm's state advances per told point (SA): ``ask(n>1)`` then returns
        ``n`` proposals from the *current* state.
    """

    name: ClassVar[str] = ""
    OPTIONS: ClassVar[dict[str, OptionSpec]] = {}
    sequential: ClassVar[bool] = False

    def __init__(self, bounds: Sequence[Sequence[float]], seed: int | None = None,
                 noisy: bool = False, budget: int | None = None, **options: Any) -> None:
        b = np.asarray(bounds, dtype=float)
        self.bounds = b
        self.lo = b[:, 0].copy()
        self.hi = b[:, 1].copy()
        self.dim = int(b.shape[0])
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.noisy = bool(noisy)
        self.budget = budget
        opts = {k: spec.default for k, spec in self.OPTIONS.items()}
        opts.update(options)
        self.options = opts
        self.n_asked = 0
        self.n_told = 0
        self._pending: dict[bytes, deque] = {}
        self._arch_U: list[np.ndarray] = []
        self._arch_y: list[float] = []
        self.recommendation_rule = "argmin-observed"
        self._setup()

    # ------------------------------------------------------------------ subclass hooks
    def _setup(self) -> None:  # pragma: no cover - trivial default
        """Initialise the algorithm state (options are in ``self.options``)."""

    @abc.abstractmethod
    def _ask(self, n: int) -> tuple[np.ndarray, list[Any]]:
        """Return ``n`` points in the unit cube, shape (n, d), and one private tag per point."""

    @abc.abstractmethod
    def _tell(self, U: np.ndarray, y: np.ndarray, tags: list[Any]) -> None:
        """Receive results: unit points, values (failed = +inf) and tags (``None`` = foreign)."""

    @abc.abstractmethod
    def _recommend_unit(self) -> np.ndarray:
        """Return the recommended point in the unit cube, shape (d,)."""

    def _done(self) -> bool:
        """The algorithm's own stopping rule (the budget is checked by :attr:`done`)."""
        return False

    # ------------------------------------------------------------------ public API
    def to_unit(self, X: np.ndarray) -> np.ndarray:
        """Map points from the user's box to the unit cube."""
        return (np.asarray(X, dtype=float) - self.lo) / (self.hi - self.lo)

    def from_unit(self, U: np.ndarray) -> np.ndarray:
        """Map points from the unit cube to the user's box (clipped into the bounds)."""
        X = self.lo + np.clip(np.asarray(U, dtype=float), 0.0, 1.0) * (self.hi - self.lo)
        return np.clip(X, self.lo, self.hi)

    def ask(self, n: int = 1) -> np.ndarray:
        """Propose ``n`` points to evaluate.

        Parameters
        ----------
        n : int
            Number of points, >= 1.

        Returns
        -------
        ndarray, shape (n, d)
            Points inside the bounds.
        """
        if not pos_int(n):
            raise ConfigError("n", n, "an integer >= 1")
        U, tags = self._ask(int(n))
        U = np.clip(np.asarray(U, dtype=float).reshape(int(n), self.dim), 0.0, 1.0)
        X = self.from_unit(U)
        for i in range(int(n)):
            self._pending.setdefault(X[i].tobytes(), deque()).append((U[i].copy(), tags[i]))
        self.n_asked += int(n)
        return X

    def tell(self, X: np.ndarray, y: Sequence[float] | np.ndarray) -> None:
        """Report the objective values of evaluated points.

        Parameters
        ----------
        X : array_like, shape (n, d)
            Evaluated points (normally rows returned by :meth:`ask`).
        y : array_like, shape (n,)
            Objective values; nan/inf mark failed evaluations and count as the worst value.
        """
        X = np.atleast_2d(np.asarray(X, dtype=float))
        yv = np.asarray(y, dtype=float).reshape(-1)
        if X.shape[1] != self.dim or X.shape[0] != yv.shape[0]:
            raise ConfigError("tell(X, y)", f"X{X.shape}, y{yv.shape}",
                              f"X of shape (n, {self.dim}) and y of shape (n,)")
        yv = np.where(np.isfinite(yv), yv, np.inf)
        U = np.empty_like(X)
        tags: list[Any] = []
        for i in range(X.shape[0]):
            q = self._pending.get(X[i].tobytes())
            if q:
                u, tag = q.popleft()
                if not q:
                    del self._pending[X[i].tobytes()]
            else:
                u, tag = np.clip(self.to_unit(X[i]), 0.0, 1.0), None
            U[i] = u
            tags.append(tag)
            self._arch_U.append(u)
            self._arch_y.append(float(yv[i]))
        self.n_told += X.shape[0]
        self._tell(U, yv, tags)

    def recommend(self) -> np.ndarray:
        """The point the optimiser would deploy now, shape (d,), following
        :attr:`recommendation_rule`; the box centre before anything was told."""
        if not self._arch_y:
            return self.from_unit(np.full(self.dim, 0.5))
        return self.from_unit(self._recommend_unit())

    @property
    def done(self) -> bool:
        """True once the algorithm's own stopping rule fired or ``budget`` results were told."""
        if self.budget is not None and self.n_told >= self.budget:
            return True
        return bool(self._done())

    def replay(self, X_all: np.ndarray, y_all: Sequence[float] | np.ndarray,
               batch_size: int = 1) -> bool:
        """Rebuild the state of a run from its told history (resume a study).

        The history is re-asked and re-told in chunks of ``batch_size`` in the order given.
        With the same seed and the batch size of the original run, the re-asked points equal the
        recorded ones and the state is identical to the original's.

        Parameters
        ----------
        X_all : array_like, shape (n, d)
            Told points in tell order.
        y_all : array_like, shape (n,)
            Their values.
        batch_size : int
            Ask/tell chunk size of the original run.

        Returns
        -------
        bool
            True when every re-asked point matched the recorded one (an exact resume); on a
            mismatch the recorded points are still told (as foreign points).
        """
        X_all = np.atleast_2d(np.asarray(X_all, dtype=float))
        y_all = np.asarray(y_all, dtype=float).reshape(-1)
        exact = True
        for s in range(0, X_all.shape[0], batch_size):
            Xr = X_all[s:s + batch_size]
            Xa = self.ask(Xr.shape[0])
            if not np.array_equal(Xa, Xr):
                exact = False
                for i in range(Xa.shape[0]):  # forget the unmatched asks
                    k = Xa[i].tobytes()
                    q = self._pending.get(k)
                    if q:
                        q.pop()
                        if not q:
                            del self._pending[k]
            self.tell(Xr, y_all[s:s + batch_size])
        return exact

    # ------------------------------------------------------------------ helpers
    @property
    def archive(self) -> tuple[np.ndarray, np.ndarray]:
        """All told points (unit cube) and values (failed = +inf), in tell order."""
        if not self._arch_y:
            return np.empty((0, self.dim)), np.empty(0)
        return np.asarray(self._arch_U), np.asarray(self._arch_y)

    def _argmin_observed(self) -> np.ndarray:
        U, y = self.archive
        return U[int(np.argmin(y))]

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(name={self.name!r}, dim={self.dim}, noisy={self.noisy}, "
                f"told={self.n_told}, rule={self.recommendation_rule!r})")
