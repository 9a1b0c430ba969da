"""The result of a tuning study: recommendation, history, noise-free scores, report."""
from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from ..io import jsonable

__all__ = ["TuneResult", "THESIS_GAINS"]

#: The thesis's SA results (Table 2: direct penalisation; Table 3: IAE, score in 1e-4 units there).
THESIS_GAINS: list[dict[str, Any]] = [
    {"table": 2, "test": 1, "objective": "direct", "kp": 778.1981, "ki": 33.0148, "kd": 16.2071, "score": 0.1501},
    {"table": 2, "test": 2, "objective": "direct", "kp": 817.6187, "ki": 251.7287, "kd": 18.8097, "score": 0.1492},
    {"table": 2, "test": 3, "objective": "direct", "kp": 808.1250, "ki": 113.9967, "kd": 17.6768, "score": 0.1512},
    {"table": 2, "test": 4, "objective": "direct", "kp": 770.8543, "ki": 136.3697, "kd": 16.4484, "score": 0.1505},
    {"table": 3, "test": 1, "objective": "iae", "kp": 737.3473, "ki": 371.0319, "kd": 16.3310, "score": 16.3775e-4},
    {"table": 3, "test": 2, "objective": "iae", "kp": 1690.7083, "ki": 1.9676, "kd": 14.4064, "score": 18.2092e-4},
    {"table": 3, "test": 3, "objective": "iae", "kp": 384.6905, "ki": 264.2752, "kd": 2.1301, "score": 16.1116e-4},
    {"table": 3, "test": 4, "objective": "iae", "kp": 2049.9084, "ki": 147.7134, "kd": 19.9065, "score": 18.0224e-4},
]


#: Fresh noise/variation realisations per deployed score (issue 14: K >= 100).
DEPLOY_K = 200


def _mean_ci(c: np.ndarray) -> dict[str, Any]:
    """Mean of the finite costs with a 95 % t interval, and the count of failed realisations."""
    from scipy import stats

    fin = c[np.isfinite(c)]
    out: dict[str, Any] = {"k": int(c.size), "failed": int(c.size - fin.size)}
    if fin.size == 0:
        return {**out, "mean": math.inf, "ci": [math.nan, math.nan]}
    m = float(fin.mean())
    h = float(stats.t.ppf(0.975, fin.size - 1) * fin.std(ddof=1) / math.sqrt(fin.size)) if fin.size > 1 else math.nan
    return {**out, "mean": m, "ci": [m - h, m + h]}


def _f(v: float) -> float | str | None:
    """A float in the JSON convention of :mod:`pamtune.io` (NaN -> None, ±inf -> "inf"/"-inf")."""
    return jsonable(float(v))


def _dep_json(d: dict[str, Any] | None) -> dict[str, Any] | None:
    if d is None:
        return None
    return {"mean": _f(d["mean"]), "ci": [_f(v) for v in d["ci"]], "k": d["k"], "failed": d["failed"],
            "what": "expected objective over fresh noise realisations"}


class TuneResult:
    """What :func:`pamtune.study.tune` returns.

    Attributes
    ----------
    recommended : dict of str to float
        The gains the optimiser recommends (by :attr:`recommendation_rule`), to deploy.
    recommendation_rule : str
    history : (ndarray, ndarray)
        ``X`` (n, d) and observed (possibly noisy) costs ``y`` (n,) in evaluation order; failed
        evaluations have ``y = inf``.
    best_observed : dict
        The evaluation with the lowest *observed* cost (``gains``, ``cost``, ``eval``,
        ``trial_id``): under noise this is biased low and is not what to deploy.
    n_evaluations, n_replayed, n_evaluated : int
        Stored evaluations in total, replayed from storage, evaluated in this run.
    wall_s : float
        Wall time of :meth:`Study.run` (storage, replay, evaluations).
    study_name, storage_url : str
    """

    def __init__(self, study: Any, optimizer: Any, history: Any, n_replayed: int, n_evaluated: int,
                 wall_s: float) -> None:
        self._study = study
        self._opt = optimizer
        self._hist = history
        self.names: list[str] = list(study.names)
        self.objective: str = study.objective
        self.optimizer: str = study.optimizer
        self.seed: int = study.seed
        self.batch: int = study.batch
        self.budget: int = study.budget
        self.noisy: bool = study.noisy
        self.study_name: str = study.study_name
        self.storage_url: str = study.store.url
        self.n_replayed = int(n_replayed)
        self.n_evaluated = int(n_evaluated)
        self.wall_s = float(wall_s)
        x = optimizer.recommend()
        self.recommended: dict[str, float] = {n: float(v) for n, v in zip(self.names, x)}
        self.recommendation_rule: str = optimizer.recommendation_rule
        recs = history.records
        X = np.array([r.x for r in recs]).reshape(len(recs), len(self.names))
        y = np.array([r.cost for r in recs], dtype=float)
        self.history: tuple[np.ndarray, np.ndarray] = (X, y)
        self.status = np.array([r.status for r in recs], dtype=int)
        self.trial_ids: list[str] = [r.trial_id for r in recs]
        self.metrics: list[dict[str, float]] = [r.metrics for r in recs]
        self.recommendation_history: tuple[np.ndarray, np.ndarray] = (
            np.array(history.rec_n, dtype=int), np.array(history.rec_x).reshape(len(history.rec_n), len(self.names)))
        if len(y) and np.isfinite(y).any():
            i = int(np.nanargmin(np.where(np.isfinite(y), y, np.inf)))
            self.best_observed: dict[str, Any] = {"gains": {n: float(v) for n, v in zip(self.names, X[i])},
                                                  "cost": float(y[i]), "eval": i, "trial_id": self.trial_ids[i]}
        else:
            self.best_observed = {"gains": None, "cost": math.inf, "eval": None, "trial_id": None}
        self._scores: dict[str, Any] | None = None
        self._ref: Any = None

    @property
    def n_evaluations(self) -> int:
        return int(self.history[1].shape[0])

    # ------------------------------------------------------------------ noise-free scoring
    def reference_evaluator(self) -> Any:
        """A noise-free :class:`~pamtune.study.SimEvaluator` of the study's system and objective
        (for a bench study: the model's prediction)."""
        if self._ref is None:
            from .evaluator import SimEvaluator

            from ..plants import PlantEvaluator

            ev = self._study.evaluator
            if isinstance(ev, (SimEvaluator, PlantEvaluator)):   # a plant's evaluator is noise-free
                self._ref = ev.noise_free()
            else:
                self._ref = SimEvaluator(self._study.params, self.objective, self.names)
        return self._ref

    def noise_free_cost(self, X: np.ndarray) -> np.ndarray:
        """Noise-free simulated objective at the rows of ``X`` (one simulator call)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.shape[0] == 0:
            return np.empty(0)
        return self.reference_evaluator().evaluate(X, [f"ref:{i}" for i in range(X.shape[0])]).costs

    def deployed_cost(self, X: np.ndarray, k: int = DEPLOY_K) -> list[dict[str, Any]] | None:
        """Expected objective of gains as deployed: each row of ``X`` re-run ``k`` times with fresh
        realisations of the study's noise and run-to-run variation (trial ids ``deploy:i:j``,
        never used by the study), in one simulator call.

        Returns
        -------
        list of dict or None
            Per row ``mean`` (over the finite costs), ``ci`` (95 % t interval), ``k``, ``failed``
            (realisations whose run failed); None for a noise-free or a bench study.
        """
        from .evaluator import SimEvaluator

        ev = self._study.evaluator
        if not (isinstance(ev, SimEvaluator) and ev.noisy):
            return None
        X = np.atleast_2d(np.asarray(X, dtype=float))
        ids = [f"deploy:{i}:{j}" for i in range(X.shape[0]) for j in range(int(k))]
        c = ev.evaluate(np.repeat(X, int(k), axis=0), ids).costs.reshape(X.shape[0], int(k))
        return [_mean_ci(row) for row in c]

    def _thesis_rows(self) -> list[dict[str, Any]]:
        if self.names != ["kp", "ki", "kd"]:
            return []
        from ..params.labels import labels_for
        params = getattr(self._study, "params", None)
        if params is not None and not labels_for(params).thesis_gains:  # tuned for another system
            return []
        return [dict(r) for r in THESIS_GAINS]

    def scores(self) -> dict[str, Any]:
        """Noise-free objective at the recommendation, the best observed point and the thesis's
        gains (Tables 2 and 3), computed once in one simulator call; for a noisy simulated study
        also ``deployed``: the expected objective of the recommendation and of the best observed
        point over :data:`DEPLOY_K` fresh noise realisations with a 95 % CI
        (:meth:`deployed_cost`), which is what the user gets with the noise in the loop."""
        if self._scores is None:
            rows = self._thesis_rows()
            pts = [list(self.recommended.values())]
            bo = self.best_observed["gains"]
            pts.append(list(bo.values()) if bo else list(self.recommended.values()))
            pts += [[r["kp"], r["ki"], r["kd"]] for r in rows]
            c = self.noise_free_cost(np.array(pts))
            for r, v in zip(rows, c[2:]):
                r["cost"] = float(v)
            self._scores = {"recommended": float(c[0]), "best_observed": float(c[1]) if bo else math.inf,
                            "thesis": rows}
            dep = self.deployed_cost(np.array(pts[:2]))
            self._scores["deployed"] = (None if dep is None else
                                        {"recommended": dep[0], "best_observed": dep[1] if bo else None})
        return self._scores

    def convergence(self) -> dict[str, np.ndarray]:
        """Best-so-far observed cost per evaluation and the noise-free cost of the recommendations
        recorded along the study (every batch up to 20 evaluations, then about every 15 % more).

        Returns
        -------
        dict
            ``evals`` (1..n), ``best_so_far``, ``rec_evals``, ``rec_cost``.
        """
        y = self.history[1]
        best = np.minimum.accumulate(np.where(np.isfinite(y), y, np.inf)) if y.size else y
        rn, rx = self.recommendation_history
        keep = rn > 0
        return {"evals": np.arange(1, y.size + 1), "best_so_far": best, "rec_evals": rn[keep],
                "rec_cost": self.noise_free_cost(rx[keep])}

    # ------------------------------------------------------------------ output
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (the ``--json`` output of ``pamtune tune``)."""
        s = self.scores()
        return {
            "study": {"name": self.study_name, "storage": self.storage_url},
            "objective": self.objective, "optimizer": self.optimizer, "seed": self.seed,
            "batch": self.batch, "budget": self.budget, "noisy": self.noisy,
            "bounds": {n: [float(lo), float(hi)] for n, (lo, hi) in zip(self.names, self._study.bounds)},
            "recommended": dict(self.recommended), "recommendation_rule": self.recommendation_rule,
            "noise_free_objective": _f(s["recommended"]),
            "deployed_objective": _dep_json((s.get("deployed") or {}).get("recommended")),
            "best_observed": {**self.best_observed, "cost": _f(self.best_observed["cost"]),
                              "noise_free_objective": _f(s["best_observed"]),
                              "deployed_objective": _dep_json((s.get("deployed") or {}).get("best_observed"))},
            "thesis": [{**r, "cost": _f(r["cost"])} for r in s["thesis"]],
            "evaluations": self.n_evaluations, "evaluated_this_run": self.n_evaluated,
            "replayed": self.n_replayed,
            "failed": int(np.sum(~np.isfinite(self.history[1]))),
            "wall_s": self.wall_s,
        }

    def summary_markdown(self, plots: dict[str, str] | None = None) -> str:
        """Markdown summary of the study."""
        s = self.scores()
        g = ", ".join(f"{k} = {v:.6g}" for k, v in self.recommended.items())
        lines = [f"# Tuning study `{self.study_name}`", "",
                 f"- storage: `{self.storage_url}`",
                 f"- objective: `{self.objective}`; optimiser: `{self.optimizer}` (seed {self.seed}, "
                 f"batch {self.batch}); noisy evaluations: {self.noisy}",
                 "- bounds: " + ", ".join(f"{n} in [{lo:g}, {hi:g}]"
                                          for n, (lo, hi) in zip(self.names, self._study.bounds)),
                 f"- evaluations: {self.n_evaluations} ({self.n_replayed} replayed from storage, "
                 f"{self.n_evaluated} evaluated in this run, "
                 f"{int(np.sum(~np.isfinite(self.history[1])))} failed); wall time {self.wall_s:.2f} s",
                 "", "## Recommendation", "",
                 f"**{g}** (rule `{self.recommendation_rule}`): noise-free {self.objective} = "
                 f"{s['recommended']:.6g}", ""]
        dep = s.get("deployed")
        if dep:
            for key, what in (("recommended", "recommendation"), ("best_observed", "best observed point")):
                d = dep.get(key)
                if d:
                    lines += [f"Deployed {what} (noise in the loop): expected {self.objective} = "
                              f"{d['mean']:.6g} [95 % CI {d['ci'][0]:.6g}, {d['ci'][1]:.6g}] over "
                              f"{d['k']} fresh noise realisations" +
                              (f" ({d['failed']} failed runs excluded)" if d["failed"] else ""), ""]
        bo = self.best_observed
        if bo["gains"]:
            lines += [f"Best *observed* evaluation #{bo['eval']} (`{bo['trial_id']}`): "
                      + ", ".join(f"{k} = {v:.6g}" for k, v in bo["gains"].items())
                      + f", observed {bo['cost']:.6g}, noise-free {s['best_observed']:.6g}"
                      + (" (observed values are noisy: the minimum observed is biased low)" if self.noisy else ""),
                      ""]
        if s["thesis"]:
            lines += ["## Against the thesis's gains (noise-free, this simulator)", "",
                      f"| gains | kp | ki | kd | thesis score | {self.objective} here |", "|---|---|---|---|---|---|",
                      f"| **recommended** | {self.recommended['kp']:.4f} | {self.recommended['ki']:.4f} | "
                      f"{self.recommended['kd']:.4f} | | {s['recommended']:.6g} |"]
            for r in s["thesis"]:
                lines.append(f"| Table {r['table']} test {r['test']} ({r['objective']}) | {r['kp']} | {r['ki']} | "
                             f"{r['kd']} | {r['score']:.6g} | {r['cost']:.6g} |")
            lines += ["", "The thesis's scores come from its own simulator settings (set-point, supply, "
                      "valves, not all given in the thesis); only the last column compares like with like.", ""]
        for k, p in (plots or {}).items():
            lines.append(f"![{k}]({os.path.basename(p)})")
        return "\n".join(lines) + "\n"

    def plot(self, path: str | None = None, ax: Any = None) -> Any:
        """Convergence plot: best observed cost so far and the noise-free cost of the
        recommendation along the study (every batch up to 20 evaluations, then about every 15 % more), against evaluations.

        Parameters
        ----------
        path : str, optional
            Save the figure there (PNG, ...).
        ax : matplotlib Axes, optional
            Draw into these axes (default: a new figure).

        Returns
        -------
        matplotlib.figure.Figure
        """
        from matplotlib.figure import Figure

        conv = self.convergence()
        if ax is None:
            fig = Figure(figsize=(7, 4))
            ax = fig.subplots()
        else:
            fig = ax.figure
        ax.plot(conv["evals"], conv["best_so_far"], label=f"{self.optimizer}: best observed so far")
        if conv["rec_evals"].size:
            ax.plot(conv["rec_evals"], conv["rec_cost"], "o-", ms=3,
                    label=f"{self.optimizer}: recommended point, noise-free")
        y = conv["best_so_far"]
        if y.size and np.all(np.isfinite(y[-max(1, y.size // 2):])) and np.nanmin(y) > 0:
            ax.set_yscale("log")
        ax.set_xlabel("evaluations")
        params = getattr(self._study, "params", None)
        if params is not None:
            from ..params.labels import labels_for
            ax.set_ylabel(labels_for(params).objective_label(self.objective))
        else:
            ax.set_ylabel(self.objective)
        ax.set_title(f"{self.study_name}: {self.optimizer}, {self.objective}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        if path:
            fig.savefig(path, dpi=110)
        return fig

    def report(self, out_dir: str) -> dict[str, str]:
        """Write ``convergence.png``, ``response.png``, ``summary.md`` and ``result.json``.

        Parameters
        ----------
        out_dir : str
            Directory (created if needed).

        Returns
        -------
        dict
            Paths by kind.
        """
        from .. import simulate
        from ..io import write_json
        from ..sim.plots import plot_response

        os.makedirs(out_dir, exist_ok=True)
        paths: dict[str, str] = {}
        conv = self.convergence()
        paths["convergence"] = os.path.join(out_dir, "convergence.png")
        self.plot(paths["convergence"])

        p = self._study.params
        ref = self.reference_evaluator()
        gains = [("recommended", self.recommended)]
        s = self.scores()
        for table in (2, 3):
            rows = [r for r in s["thesis"] if r["table"] == table]
            if rows:
                r = min(rows, key=lambda r: r["cost"] if math.isfinite(r["cost"]) else math.inf)
                gains.append((f"thesis Table {table} test {r['test']}",
                              {"kp": r["kp"], "ki": r["ki"], "kd": r["kd"]}))
        try:
            results = [simulate(p, duration_s=ref.duration_s,
                                inputs={k: float(v) for k, v in g.items()}) for _, g in gains]
            labels = [f"{lab}: " + ", ".join(f"{k}={v:.4g}" for k, v in g.items()) for lab, g in gains]
            paths["response"] = os.path.join(out_dir, "response.png")
            plot_response(results, labels=labels, path=paths["response"],
                          title=f"noise-free step responses ({p.name})")
        except Exception as exc:  # pragma: no cover - a plot must not lose the study's result
            paths["response_error"] = repr(exc)
        d = self.to_dict()
        d["convergence"] = {k: v.tolist() for k, v in conv.items()}
        paths["json"] = os.path.join(out_dir, "result.json")
        write_json(d, paths["json"], indent=1)
        md = self.summary_markdown({k: v for k, v in paths.items() if v.endswith(".png")})
        paths["summary"] = os.path.join(out_dir, "summary.md")
        with open(paths["summary"], "w") as fh:
            fh.write(md)
        return paths

    def __repr__(self) -> str:
        g = ", ".join(f"{k}={v:.6g}" for k, v in self.recommended.items())
        return (f"TuneResult({self.study_name!r}, recommended={{{g}}}, rule={self.recommendation_rule!r}, "
                f"evaluations={self.n_evaluations})")
