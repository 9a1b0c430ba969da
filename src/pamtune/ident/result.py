"""The result of a dynamic fit (:class:`DynamicFit`): estimates, uncertainties, errors, TOML, plot."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..params import ParameterSet
from .problem import _Problem


@dataclass
class DynamicFit:
    """Result of :func:`fit_dynamic`.

    Attributes
    ----------
    params : ParameterSet
        The configured set with the fitted fields replaced (``.to_toml()`` for every command).
    estimates, stderr : dict
        Fitted values and their uncertainty (SI): ``stderr`` is ``stderr_hac`` and
        ``stderr_roughness`` in quadrature (see the module notes).
    stderr_iid, stderr_hac, stderr_roughness : dict
        The textbook ``s^2 (J^T J)^-1`` errors (white residuals; too small here), the
        Newey-West errors, and the half-widths from the cost's PWM jitter.
    cost_jitter : float
        RMS jitter of the cost about its local quadratic trend (cost units, 0.5 chi-square).
    initial : dict
        The configured values the fit started from.
    rms : dict
        RMS fit error per signal: ``position`` (m or deg) and ``pressure_pa`` when fitted.
    rms_pct : dict
        The position RMS in % of each experiment's step (``experiment name -> %``) and
        ``"all"`` (RMS over all samples in % of the mean step).
    sigma : dict
        Noise levels used as weights (``position``, ``pressure_pa``) and their source.
    n_simulations, n_calls : int
        Simulated instances (candidates x experiments) and simulator calls.
    wall_s, sim_wall_s : float
        Wall time of the fit and of its simulator calls.
    """

    params: ParameterSet
    estimates: dict[str, float]
    stderr: dict[str, float]
    stderr_iid: dict[str, float]
    stderr_hac: dict[str, float]
    stderr_roughness: dict[str, float]
    cost_jitter: float
    initial: dict[str, float]
    bounds: dict[str, tuple[float, float]]
    at_bound: list[str]
    rms: dict[str, float]
    rms_pct: dict[str, float]
    sigma: dict[str, Any]
    cost: float
    reduced_chi2: float
    n_residuals: int
    n_simulations: int
    n_calls: int
    wall_s: float
    sim_wall_s: float
    law: str
    seed: int
    correlation: np.ndarray
    rank_deficient: bool
    stages: dict[str, Any]
    _problem: _Problem = field(repr=False)
    _best_x: np.ndarray = field(repr=False)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data summary (JSON-ready)."""
        return {"law": self.law, "seed": self.seed,
                "estimates": dict(self.estimates), "stderr": dict(self.stderr),
                "stderr_iid": dict(self.stderr_iid), "stderr_hac": dict(self.stderr_hac),
                "stderr_roughness": dict(self.stderr_roughness), "cost_jitter": self.cost_jitter,
                "rel_stderr_pct": {k: 100.0 * self.stderr[k] / abs(v) if v else math.nan
                                   for k, v in self.estimates.items()},
                "initial": dict(self.initial), "bounds": {k: list(v) for k, v in self.bounds.items()},
                "at_bound": list(self.at_bound), "rms": dict(self.rms), "rms_pct_of_step": dict(self.rms_pct),
                "sigma": dict(self.sigma), "cost": self.cost, "reduced_chi2": self.reduced_chi2,
                "n_residuals": self.n_residuals, "n_simulations": self.n_simulations,
                "n_simulator_calls": self.n_calls, "wall_s": self.wall_s, "sim_wall_s": self.sim_wall_s,
                "correlation": self.correlation.tolist(), "rank_deficient": self.rank_deficient,
                "stages": dict(self.stages)}

    def to_toml(self, source: str = "", problems: Sequence[str] = ()) -> str:
        """The fitted parameter set as TOML (loadable by :func:`pamtune.load_params`), with a
        ``[fit]`` table of the estimates, standard errors and fit errors, and a
        ``[fit.verdict]`` (``trusted = false``, ``problems``) when ``problems`` are given."""
        from ..io import dumps_toml

        fit: dict[str, Any] = {"kind": "dynamic", "source": source, "law": self.law,
                               "rms_position": self.rms["position"], "rms_pct_of_step": self.rms_pct["all"],
                               "reduced_chi2": self.reduced_chi2, "n_simulations": self.n_simulations,
                               "stderr": dict(self.stderr)}
        if problems:
            fit["verdict"] = {"trusted": False, "problems": list(problems)}
        return self.params.to_toml().rstrip("\n") + "\n\n" + dumps_toml({"fit": fit})

    def write_toml(self, path: str | Path, source: str = "", problems: Sequence[str] = ()) -> Path:
        """Write :meth:`to_toml` to ``path``; returns the path."""
        p = Path(path)
        p.write_text(self.to_toml(source, problems))
        return p

    def plot(self, path: str | Path | None = None):
        """Measured vs fitted position (and pressure) of every experiment
        (:func:`pamtune.ident.plots.plot_dynamic_fit`).

        Returns
        -------
        matplotlib.figure.Figure
        """
        from .plots import plot_dynamic_fit

        return plot_dynamic_fit(self, path)
