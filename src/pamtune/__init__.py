"""pamtune: design, simulate, sense and tune systems driven by pneumatic artificial muscles.

The common case::

    import pamtune
    p = pamtune.load_params("thesis-table1")
    r = pamtune.simulate(p, kp=800, ki=100, kd=16)
    r.metrics["iae"], r.plot("step.png")

Rooms: :mod:`pamtune.models` (physics), :mod:`pamtune.params` (parameter sets),
:mod:`pamtune.control` (PID), :mod:`pamtune.sim` (simulator), :mod:`pamtune.objectives`,
:mod:`pamtune.optim`, :mod:`pamtune.study`, :mod:`pamtune.sweep`, :mod:`pamtune.ident`,
:mod:`pamtune.design`, :mod:`pamtune.bench`, :mod:`pamtune.sensing`, :mod:`pamtune.cli`,
:mod:`pamtune.report`.
"""
from __future__ import annotations

__version__ = "0.1.0"

from .params import ParameterSet, available_sets, load_params  # noqa: E402
from .sim import BatchResult, SimulationResult, simulate, simulate_batch, static_equilibrium  # noqa: E402
from .study import tune  # noqa: E402  (optuna is imported only when a study runs)

__all__ = ["ParameterSet", "available_sets", "load_params", "simulate", "simulate_batch", "BatchResult",
           "SimulationResult", "static_equilibrium", "tune", "__version__"]
