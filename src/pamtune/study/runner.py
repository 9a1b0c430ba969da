"""The tuning loop: ask -> evaluate -> persist -> tell, with resume by replay.

Resume semantics (see docs/studies.md):

* Every finished evaluation is written to the storage as soon as its batch returns, before the
  optimiser is told; nothing else is written per evaluation, so after a SIGKILL at any moment the
  storage holds a prefix of batches, possibly with the last batch partly written.
* On restart with the same study name, a fresh optimiser (same name, options, seed, budget) is
  driven through the stored history: each stored batch is re-asked with its recorded size, the
  asked points must equal the stored ones (else :class:`StudyMismatchError`), and the stored costs
  are told. A partly written last batch is re-asked identically and only its missing points are
  evaluated. Nothing finished is evaluated again and nothing finished is lost.
* Asked-but-unfinished evaluations are never written (there are no RUNNING pamtune trials): they
  are re-asked by the replayed optimiser with the same trial ids, so a bench server that caches
  results by trial id can replay them and a simulator with injected noise draws the same noise.
"""
from __future__ import annotations

import hashlib
import math
import os
import re
import socket
import sys
import time
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from ..errors import ConfigError, PamtuneError
from .evaluator import Evaluator, NoiseSpec, SimEvaluator
from .storage import StudyStore, TrialRecord

if TYPE_CHECKING:
    from .result import TuneResult

__all__ = ["Study", "StudyMismatchError", "StudyFailedError", "tune", "default_study_name", "parse_bounds",
           "DEFAULT_BOUNDS", "trial_id_for"]

#: The SA exploration area of the thesis (6.8.1.2): kp 0-5000, ki 0-4000, kd 0-20.
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {"kp": (0.0, 5000.0), "ki": (0.0, 4000.0), "kd": (0.0, 20.0)}

#: Relative tolerance (of each parameter's range) for "the replayed point equals the stored one".
REPLAY_RTOL = 1e-9


class StudyMismatchError(ConfigError):
    """The stored study cannot be replayed with the requested settings."""


class StudyFailedError(PamtuneError):
    """No evaluation of the study gave a finite cost: nothing can be recommended.

    Attributes
    ----------
    reasons : dict of str to int
        Why the evaluations failed (a bench's abort reasons, the simulator's status), with counts.
    n_evaluations : int
    """

    def __init__(self, message: str, reasons: Mapping[str, int], n_evaluations: int):
        self.reasons = dict(reasons)
        self.n_evaluations = int(n_evaluations)
        super().__init__(message)


#: Names of failure statuses (simulator 1-4, bench 5-6) for evaluations whose reason is not known.
_STATUS_WHY = {0: "non-finite cost", 1: "stopped at set-point crossing", 2: "objective above cap",
               3: "diverged", 4: "geometry out of range", 5: "aborted by the bench", 6: "bench fault"}


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name)[:96] or "study"


def trial_id_for(study_name: str, eval_index: int, x: np.ndarray) -> str:
    """The trial id of evaluation ``eval_index`` at point ``x``: ``NAME:000042-1a2b3c4d``.

    A pure function of the study name, the evaluation index and the point's bits, so a re-asked
    evaluation gets the same id; ids match the bench protocol's ``[A-Za-z0-9_.:-]{1,128}``.
    """
    h = hashlib.blake2b(np.ascontiguousarray(x, dtype=float).tobytes(), digest_size=4).hexdigest()
    return f"{_safe(study_name)}:{int(eval_index):06d}-{h}"


def parse_bounds(bounds: Any, names: Sequence[str] | None = None, check_fields: bool = True
                 ) -> tuple[list[str], np.ndarray]:
    """Validate bounds given as ``{"kp": (0, 5000), ...}``, ``"kp=0:5000,ki=0:4000"`` or a list of
    pairs (with ``names``). ``check_fields=False``: the names are not simulator fields (a policy's
    weights, :mod:`pamtune.study.learn`); only the pairs are checked.

    Returns
    -------
    (names, ndarray of shape (d, 2))

    Raises
    ------
    pamtune.errors.ConfigError
        Naming ``bounds`` or ``bounds.NAME`` and the offending value.
    """
    allowed = "NAME=LO:HI[,NAME=LO:HI...] with finite LO < HI, e.g. kp=0:5000,ki=0:4000,kd=0:20"
    if bounds is None:
        bounds = {n: DEFAULT_BOUNDS[n] for n in (names or DEFAULT_BOUNDS)} if \
            all(n in DEFAULT_BOUNDS for n in (names or DEFAULT_BOUNDS)) else None
        if bounds is None:
            raise ConfigError("bounds", None, "bounds for every tuned parameter: " + allowed)
    if isinstance(bounds, str):
        d: dict[str, Any] = {}
        for part in [p.strip() for p in bounds.split(",") if p.strip()]:
            if "=" not in part or ":" not in part.split("=", 1)[1]:
                raise ConfigError("bounds", bounds, allowed)
            k, rng = part.split("=", 1)
            lo, hi = rng.split(":", 1)
            try:
                d[k.strip()] = (float(lo), float(hi))
            except ValueError:
                raise ConfigError(f"bounds.{k.strip()}", rng, "LO:HI with numbers LO < HI") from None
        if not d:
            raise ConfigError("bounds", bounds, allowed)
        bounds = d
    if isinstance(bounds, Mapping):
        nm = [str(k) for k in bounds]
        pairs = list(bounds.values())
    else:
        try:
            pairs = list(bounds)
        except TypeError:
            raise ConfigError("bounds", bounds, allowed) from None
        nm = list(names) if names is not None else list(DEFAULT_BOUNDS)[:len(pairs)]
        if len(nm) != len(pairs):
            raise ConfigError("bounds", bounds, f"{len(nm)} (lo, hi) pairs for {nm}")
    if not nm:
        raise ConfigError("bounds", bounds, allowed)
    if names is not None and list(names) != nm:
        raise ConfigError("bounds", bounds, f"bounds for exactly the parameters {list(names)}")
    from ..params.spec import FIELD_BY_KEY
    from ..sim.pack import resolve_key

    out = np.empty((len(nm), 2))
    for i, (k, p) in enumerate(zip(nm, pairs)):
        try:
            lo, hi = (float(v) for v in p)
        except (TypeError, ValueError):
            raise ConfigError(f"bounds.{k}", p, "a (lo, hi) pair of numbers") from None
        if not (math.isfinite(lo) and math.isfinite(hi)) or not lo < hi:
            raise ConfigError(f"bounds.{k}", f"{p[0]}:{p[1]}", "finite LO < HI")
        if not check_fields:
            out[i] = lo, hi
            continue
        try:
            key = resolve_key(k)
        except ConfigError:
            raise ConfigError(f"bounds.{k}", k, "a per-instance simulator input: kp, ki, kd, "
                              "setpoint, supply or a section.name field") from None
        f = FIELD_BY_KEY[key]
        if (f.lo is not None and lo < f.lo) or (f.hi is not None and hi > f.hi):
            raise ConfigError(f"bounds.{k}", f"{lo:g}:{hi:g}",
                              f"a range inside the field's [{f.lo:g}, {f.hi:g}] {f.unit}")
        out[i] = lo, hi
    return nm, out


def default_study_name(config: str, objective: str, optimizer: str, seed: int,
                       noise: NoiseSpec | None = None, bench: bool = False) -> str:
    """``CONFIG-OBJECTIVE-OPTIMIZER-seedS`` (+ ``-noiseX-jitterY`` / ``-bench``)."""
    stem = os.path.splitext(os.path.basename(str(config)))[0] or "config"
    name = f"{stem}-{objective}-{optimizer}-seed{seed}"
    if noise is not None and noise.active:
        name += f"-noise{noise.sensor_std:g}-jitter{noise.jitter:g}"
    if bench:
        name += "-bench"
    return name


def _check_int(field: str, v: Any, lo: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        raise ConfigError(field, v, f"an integer >= {lo}")
    return int(v)


def _jsonable(v: Any) -> Any:
    if isinstance(v, Mapping):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return v


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class Study:
    """A persistent tuning study: optimiser + evaluator + Optuna storage.

    Parameters
    ----------
    evaluator : Evaluator
        Simulator or bench (see :class:`pamtune.study.Evaluator`).
    bounds : mapping, str or sequence
        Box bounds per name of ``evaluator.names`` (see :func:`parse_bounds`).
    optimizer : str
        A name from :func:`pamtune.optim.available`.
    budget : int
        Total evaluations of the study (including stored ones).
    batch : int or None
        Points per ask (``None``: ``evaluator.preferred_batch`` or 1, at most the optimiser's
        ``natural_batch`` where it declares one, e.g. a CMA-ES population).
    seed : int
        Optimiser seed.
    options : mapping, optional
        Optimiser options.
    storage : str, PathLike, optuna storage or None
        ``None`` in memory; a SQLite path; an Optuna RDB URL.
    study_name : str
        Optuna study name.
    params : ParameterSet, optional
        The system (recorded with the study, used to score recommendations without noise);
        default ``evaluator.params``.
    objective : str, optional
        Objective name recorded with the study (default ``evaluator.objective_name``).
    takeover : bool
        Run even if the study's last writer on this host still looks alive.
    """

    def __init__(self, evaluator: Evaluator, bounds: Any = None, *, optimizer: str | None = None,
                 budget: int = 200, batch: int | None = None, seed: int = 0,
                 options: Mapping[str, Any] | None = None, storage: Any = None,
                 study_name: str = "pamtune", params: Any = None, objective: str | None = None,
                 takeover: bool = False) -> None:
        from .. import __version__, optim

        if not isinstance(evaluator, Evaluator):
            raise ConfigError("evaluator", evaluator, "an object with names, noisy and evaluate(X, trial_ids)")
        self.evaluator = evaluator
        self.names, self.bounds = parse_bounds(bounds, list(evaluator.names),
                                               check_fields=not getattr(evaluator, "free_parameters", False))
        if optimizer is None:  # the measured default for noisy, budgeted studies (issue 14)
            optimizer = optim.DEFAULT
        if not isinstance(optimizer, str) or optimizer not in optim.available():
            raise ConfigError("optimizer", optimizer, "one of " + ", ".join(optim.available()))
        self.optimizer = optimizer
        self.budget = _check_int("budget", budget, 1)
        batch_given = batch
        if batch is None:
            batch = int(getattr(evaluator, "preferred_batch", 1))
        self.batch = _check_int("batch", batch, 1)
        self.seed = _check_int("seed", seed, 0)
        self.options = dict(options or {})
        if not isinstance(study_name, str) or not study_name.strip():
            raise ConfigError("study_name", study_name, "a non-empty string")
        self.study_name = study_name
        self.params = params if params is not None else getattr(evaluator, "params", None)
        self.objective = objective or getattr(evaluator, "objective_name", None) or "unknown"
        self.noisy = bool(evaluator.noisy)
        self.takeover = takeover
        # validate the optimiser settings now (ConfigError naming the option)
        natural = getattr(self._make_optimizer(), "natural_batch", None)
        if batch_given is None and natural:  # e.g. a CMA-ES generation: asking more repeats it
            self.batch = min(self.batch, int(natural))
        config_toml = self.params.to_toml() if self.params is not None else ""
        describe = getattr(evaluator, "describe", None)
        self.settings = _jsonable({
            "format": 1, "version": __version__, "optimizer": optimizer, "options": self.options,
            "seed": self.seed, "names": self.names, "bounds": self.bounds.tolist(),
            "objective": self.objective, "batch": self.batch, "budget": self.budget,
            "noisy": self.noisy,
            "evaluator": describe() if callable(describe) else {"kind": type(evaluator).__name__},
            "config": getattr(self.params, "name", None),
            "config_sha256": hashlib.sha256(config_toml.encode()).hexdigest(),
        })
        self.store = StudyStore(storage, study_name, self.names, self.bounds)
        self._config_toml = config_toml
        self._failures: dict[str, int] = {}  # why evaluations of this run failed (with counts)
        self._fail_example: dict[str, str] = {}  # the first full reason of each

    def _make_optimizer(self, budget: int | None = None) -> Any:
        from .. import optim

        try:
            return optim.make(self.optimizer, self.bounds.tolist(), seed=self.seed, noisy=self.noisy,
                              budget=int(budget or self.budget), **self.options)
        except ConfigError as exc:
            if exc.field in ("name", "bounds", "seed", "budget"):
                raise ConfigError(exc.field if exc.field != "name" else "optimizer", exc.value,
                                  exc.allowed) from None
            raise ConfigError(f"option {exc.field}", exc.value, exc.allowed) from None

    # ------------------------------------------------------------------ main loop
    def run(self, progress: bool = False) -> "TuneResult":
        """Resume (replay) the stored history, then evaluate until the budget is spent.

        Parameters
        ----------
        progress : bool
            Show a tqdm bar on stderr (best observed cost, evaluations per second).

        Returns
        -------
        TuneResult
        """
        from .result import TuneResult

        t0 = time.perf_counter()
        stored = self.store.open(self.settings, self._config_toml,
                                 compare=("optimizer", "options", "seed", "names", "bounds",
                                          "objective", "noisy", "evaluator", "config_sha256"))
        self._check_owner()
        # the optimiser's schedule keeps the budget the study was created with; a larger
        # ``budget`` on resume extends the study past the planned end
        opt_budget = int(stored.get("budget", self.budget))
        opt = self._make_optimizer(opt_budget)
        hist = _History(len(self.names))
        records = self.store.finished()
        n_replayed, n_new = self._replay(opt, records, hist, stored)
        self._set_recommended(opt, hist)
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=self.budget, initial=min(hist.n, self.budget), unit="eval",
                       file=sys.stderr, desc=self.study_name[:40], dynamic_ncols=True)
        t_loop = time.perf_counter()
        n_loop = 0
        try:
            while hist.n < self.budget and not _own_stop(opt):
                n = min(self.batch, self.budget - hist.n)
                X = opt.ask(n)
                b = hist.n_batches
                recs = self._evaluate(X, b, list(range(n)), n, hist.n)
                self.store.write(recs)
                hist.add_batch(recs)
                opt.tell(X, [r.cost for r in recs])
                self._set_recommended(opt, hist)
                n_new += n
                n_loop += n
                if bar is not None:
                    dt = time.perf_counter() - t_loop
                    bar.update(n)
                    bar.set_postfix(best=f"{hist.best_cost():.4g}", rate=f"{n_loop / max(dt, 1e-9):.0f}/s",
                                    refresh=False)
        finally:
            if bar is not None:
                bar.close()
        if not any(math.isfinite(r.cost) for r in hist.records):
            self._fail(hist)
        self._set_recommended(opt, hist, finished=True)
        wall = time.perf_counter() - t0
        return TuneResult(study=self, optimizer=opt, history=hist, n_replayed=n_replayed,
                          n_evaluated=n_new, wall_s=wall)

    # ------------------------------------------------------------------ pieces
    def _evaluate(self, X: np.ndarray, batch: int, positions: list[int], batch_size: int,
                  start: int) -> list[TrialRecord]:
        """Evaluate rows ``X`` (positions ``positions`` of batch ``batch`` starting at eval
        ``start``) and return their records."""
        evals = [start + p for p in positions]
        ids = [trial_id_for(self.study_name, e, X[i]) for i, e in enumerate(evals)]
        res = self.evaluator.evaluate(np.asarray(X, dtype=float), ids)
        if res.costs.shape[0] != X.shape[0]:
            raise ConfigError("evaluator.evaluate", f"{res.costs.shape[0]} costs",
                              f"{X.shape[0]} costs, one per row")
        out = []
        why = list((res.info or {}).get("bench_status") or [])  # a bench: the server's reasons
        for i, (e, p) in enumerate(zip(evals, positions)):
            c = float(res.costs[i])
            if not math.isfinite(c):
                w = str(why[i]) if i < len(why) and why[i] and why[i] != "ok" else \
                    _STATUS_WHY.get(int(res.status[i]), f"status {int(res.status[i])}")
                key = w.split(" (", 1)[0]
                self._failures[key] = self._failures.get(key, 0) + 1
                self._fail_example.setdefault(key, w)
            out.append(TrialRecord(e, batch, p, batch_size, np.asarray(X[i], dtype=float).copy(),
                                   c if math.isfinite(c) else math.inf, int(res.status[i]), ids[i],
                                   {k: float(v[i]) for k, v in res.metrics.items()}))
        return out

    def _replay(self, opt: Any, records: list[TrialRecord], hist: "_History",
                stored: Mapping[str, Any]) -> tuple[int, int]:
        """Drive ``opt`` through the stored batches; complete a partly written last batch."""
        if not records:
            return 0, 0
        # drop duplicates (a second writer); keep the first stored
        seen: dict[int, TrialRecord] = {}
        for r in records:
            seen.setdefault(r.eval, r)
        batches: dict[int, list[TrialRecord]] = {}
        for r in seen.values():
            batches.setdefault(r.batch, []).append(r)
        order = sorted(batches)
        if order != list(range(len(order))):
            raise StudyMismatchError("--study-name", self.study_name,
                                     f"a study with consecutive batches (stored batches {order[:10]}...)")
        n_replayed = n_new = 0
        start = 0
        span = self.bounds[:, 1] - self.bounds[:, 0]
        for b in order:
            rs = sorted(batches[b], key=lambda r: r.pos)
            bs = rs[0].batch_size
            if any(r.batch_size != bs for r in rs) or any(r.eval != start + r.pos for r in rs) \
                    or any(not 0 <= r.pos < bs for r in rs):
                raise StudyMismatchError("--study-name", self.study_name,
                                         f"a consistent pamtune study (batch {b} has inconsistent "
                                         "evaluation indices)")
            missing = sorted(set(range(bs)) - {r.pos for r in rs})
            if missing and b != order[-1]:
                raise StudyMismatchError("--study-name", self.study_name,
                                         f"a study without gaps (batch {b} misses positions "
                                         f"{missing} but later batches exist)")
            Xa = opt.ask(bs)
            for r in rs:
                if np.any(np.abs(Xa[r.pos] - r.x) > REPLAY_RTOL * span + 1e-300):
                    raise StudyMismatchError(
                        "--study-name", self.study_name,
                        "a study created with these settings: stored evaluation "
                        f"{r.eval} is at {self._fmt(r.x)} but the replayed optimiser asks "
                        f"{self._fmt(Xa[r.pos])} (the optimiser's code or its dependencies differ "
                        f"from pamtune {stored.get('version')} that created it; use another "
                        "--study-name)")
            full: list[TrialRecord | None] = [None] * bs
            for r in rs:
                r.x = Xa[r.pos].copy()  # tell the optimiser its own bits
                full[r.pos] = r
            if missing:
                new = self._evaluate(Xa[missing], b, missing, bs, start)
                self.store.write(new)
                for r in new:
                    full[r.pos] = r
                n_new += len(new)
            recs = [r for r in full if r is not None]
            hist.add_batch(recs)
            opt.tell(Xa, [r.cost for r in recs])
            if hist.due():
                hist.add_recommendation(opt, self.names)
            n_replayed += len(rs)
            start += bs
        return n_replayed, n_new

    def _fail(self, hist: "_History") -> None:
        """Every evaluation failed: store that nothing is recommended and raise, saying why."""
        n = hist.n
        reasons = dict(self._failures)
        known = sum(reasons.values())
        if known < n:  # replayed failures: only their status codes are stored
            for r in hist.records[:n - known]:
                w = _STATUS_WHY.get(int(r.status), f"status {int(r.status)}")
                reasons[w] = reasons.get(w, 0) + 1
        top = sorted(reasons.items(), key=lambda kv: -kv[1])
        text = "; ".join(f"{k} x{v}" + (f", e.g. {self._fail_example[k][len(k):].strip(' ()')}"
                                        if self._fail_example.get(k, k) != k else "") for k, v in top[:5])
        text += f"; {len(top) - 5} more reasons" if len(top) > 5 else ""
        self.store.set_attr("recommended", {"gains": None, "rule": None, "n_evals": n, "time": time.time(),
                                            "owner": self._owner(), "finished": True,
                                            "failed": "no finite evaluation", "reasons": reasons})
        raise StudyFailedError(
            f"study {self.study_name}: none of its {n} evaluations gave a finite {self.objective} "
            f"({text}); nothing is recommended (stored in {self.store.url})", reasons, n)

    def _fmt(self, x: np.ndarray) -> str:
        return "{" + ", ".join(f"{n}={v:.10g}" for n, v in zip(self.names, x)) + "}"

    def _owner(self) -> dict[str, Any]:
        return {"host": socket.gethostname(), "pid": os.getpid()}

    def _check_owner(self) -> None:
        rec = self.store.get_attr("recommended")
        if self.takeover or not isinstance(rec, dict) or rec.get("finished", True):
            return
        own = rec.get("owner") or {}
        if own.get("host") == socket.gethostname() and isinstance(own.get("pid"), int) \
                and own["pid"] != os.getpid() and _pid_alive(own["pid"]):
            raise ConfigError("--study-name", self.study_name,
                              f"a study no other process is running (pid {own['pid']} on this host "
                              "is writing it; wait for it, kill it, or pass --takeover)")

    def _set_recommended(self, opt: Any, hist: "_History", finished: bool = False) -> None:
        # a recommendation can be costly (a GP fit, skopt's expected_minimum): one call, on the
        # history's schedule (every batch early on, then about every 15 % more evaluations) and
        # at the end; replay follows the same schedule, so resumed studies stay identical
        if not finished and not hist.due():
            return
        x = np.asarray(opt.recommend(), dtype=float).copy()
        hist.add_recommendation(opt, self.names, x)
        self.store.set_attr("recommended", {
            "gains": {n: float(v) for n, v in zip(self.names, x)}, "rule": opt.recommendation_rule,
            "n_evals": hist.n, "time": time.time(), "owner": self._owner(), "finished": finished})


def _own_stop(opt: Any) -> bool:
    """The optimiser's own stopping rule (its planned budget is not a stop: the study's is)."""
    own = getattr(opt, "_done", None)
    return bool(own()) if callable(own) else bool(opt.done and opt.n_told < (opt.budget or 0))


class _History:
    """Evaluations in tell order and the recommendations along the way."""

    def __init__(self, d: int) -> None:
        self.d = d
        self.records: list[TrialRecord] = []
        self.n_batches = 0
        self.rec_n: list[int] = []
        self.rec_x: list[np.ndarray] = []

    @property
    def n(self) -> int:
        return len(self.records)

    def add_batch(self, recs: Sequence[TrialRecord]) -> None:
        self.records.extend(recs)
        self.n_batches += 1

    #: Recommendations are recorded after every batch up to this many evaluations, then each time
    #: the evaluations have grown by :attr:`REC_GROWTH` since the last one (and at the end).
    REC_EVERY_UP_TO = 20
    REC_GROWTH = 1.15

    def due(self) -> bool:
        """True when the recommendation after the current batch belongs to the history."""
        if self.rec_n and self.rec_n[-1] == self.n:
            return False
        return (self.n <= self.REC_EVERY_UP_TO or not self.rec_n
                or self.n >= self.REC_GROWTH * self.rec_n[-1])

    def add_recommendation(self, opt: Any, names: Sequence[str], x: np.ndarray | None = None) -> None:
        if self.rec_n and self.rec_n[-1] == self.n:
            return
        self.rec_n.append(self.n)
        self.rec_x.append(np.asarray(opt.recommend() if x is None else x, dtype=float).copy())

    def best_cost(self) -> float:
        c = [r.cost for r in self.records if math.isfinite(r.cost)]
        return min(c) if c else math.inf


def tune(params: Any = "thesis-table1", objective: Any = "iae", optimizer: str | None = None,
         budget: int = 200, bounds: Any = None, batch: int | None = None, seed: int = 0,
         storage: Any = None, study_name: str | None = None,
         noise: NoiseSpec | float | Mapping[str, Any] | None = None, evaluator: Evaluator | None = None,
         progress: bool = False, options: Mapping[str, Any] | None = None,
         takeover: bool = False) -> "TuneResult":
    """Tune controller gains against an objective, in simulation (default) or on a bench.

    Parameters
    ----------
    params : ParameterSet or str
        The system: a parameter set, a named set (``"thesis-table1"``) or a TOML path.
    objective : str or callable
        See :func:`pamtune.objectives.available` (``iae``, ``itae``, ``ise``, ``direct``, ...).
    optimizer : str, optional
        See :func:`pamtune.optim.available`; default :data:`pamtune.optim.DEFAULT`.
    budget : int
        Total evaluations.
    bounds : mapping, str or sequence, optional
        ``{"kp": (0, 5000), "ki": (0, 4000), "kd": (0, 20)}``. Default: the parameter set's
        ``[tuning]`` bounds (:func:`pamtune.params.labels.labels_for`; for Table 1 the thesis's SA area).
    batch : int, optional
        Points per ask (default: 64 on the simulator, one simulator block; 1 otherwise).
    seed : int
        Optimiser seed (and, unless ``noise`` says otherwise, the noise seed).
    storage : str, PathLike, optuna storage or None
        ``None``: in memory; a SQLite path (``runs.db``) or an Optuna RDB URL for a persistent,
        resumable study.
    study_name : str, optional
        Default :func:`default_study_name`.
    noise : NoiseSpec, float or mapping, optional
        Noise injected into the simulator (ignored with ``evaluator``).
    evaluator : Evaluator, optional
        Use this evaluator (e.g. a ``BenchEvaluator``) instead of the simulator.
    progress : bool
        tqdm progress bar on stderr.
    options : mapping, optional
        Optimiser options.
    takeover : bool
        See :class:`Study`.

    Returns
    -------
    TuneResult
    """
    import optuna

    from ..sim import as_params

    p = as_params(params)
    if bounds is None:  # the parameter set's own box, in the units of its output
        from ..params.labels import labels_for
        bounds = labels_for(p).bounds
    if evaluator is None:
        if isinstance(bounds, (Mapping, str)):
            names = parse_bounds(bounds)[0]  # ConfigError naming bounds.NAME for a bad entry
        else:
            names = ["kp", "ki", "kd"]
        spec = NoiseSpec.from_any(noise)
        if spec is not None and spec.active and "seed" not in (noise if isinstance(noise, Mapping) else {}) \
                and not isinstance(noise, NoiseSpec):
            spec = NoiseSpec(spec.sensor_std, spec.jitter, spec.jitter_fields, _check_int("seed", seed, 0))
        evaluator = SimEvaluator(p, objective, names, spec)
    obj_name = getattr(evaluator, "objective_name", None) or (objective if isinstance(objective, str)
                                                              else getattr(objective, "__name__", "user"))
    if optimizer is None:
        from ..optim import DEFAULT as optimizer
    if study_name is None:
        study_name = default_study_name(p.name, obj_name, optimizer, seed,
                                        getattr(evaluator, "noise", None),
                                        bench=not isinstance(evaluator, SimEvaluator))
    verbosity = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        st = Study(evaluator, bounds, optimizer=optimizer, budget=budget, batch=batch, seed=seed,
                   options=options, storage=storage, study_name=study_name, params=p,
                   objective=obj_name, takeover=takeover)
        return st.run(progress=progress)
    finally:
        optuna.logging.set_verbosity(verbosity)
