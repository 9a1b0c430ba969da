"""Controllers: the PID of thesis 6.5-6.6 (one scalar update shared by the simulator kernels and
the bench) and its stateful Python wrapper, and a learned MLP policy (:mod:`pamtune.control.policy`;
gain scheduling: :mod:`pamtune.control.schedule`, MPPI: :mod:`pamtune.control.mpc`)."""
from .pid import PID, pid_update, correction  # noqa: F401
from .policy import MLPSpec, Policy, PolicyController  # noqa: F401
