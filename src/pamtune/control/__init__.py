"""Controllers: the PID of thesis 6.5-6.6 (one scalar update shared by the simulator kernels and
the bench), and a stateful Python wrapper."""
from .pid import PID, pid_update, correction  # noqa: F401
