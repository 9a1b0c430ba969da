"""The harness as a backend of the classic API (``backend="harness"``).

:func:`run_harness` has the signature of the classic backends (:mod:`pamtune.sim.backends`): it
takes the classic parameter matrix and options of :mod:`pamtune.sim.pack` and fills the classic
``out`` and ``rec`` arrays, running the ``pam-valves`` plant on the compiled harness. So every
caller of :func:`pamtune.simulate_batch` (sweeps, studies, the virtual bench) can use it, and the
shared instrument ``../shared/bench/speed_vs_c.py`` can time it (``PAMTUNE_BACKEND=harness``).
"""
from __future__ import annotations

import numpy as np

from . import harness as H
from . import kernel as K

#: classic recorded signal -> (harness signal, scale by the output scale)
_REC_MAP = {"t": ("t", False), "setpoint": ("setpoint", False), "y_measured": ("y_measured", False),
            "y": ("y", False), "y_dot": ("qd", True), "pressure_gauge_pa": ("pressure_gauge_pa", False),
            "u": ("u", False), "fill_valve": ("a_fill", False), "exhaust_valve": ("a_exh", False),
            "tension_n": ("tension_n", False)}


def run_harness(P, opts, dt, seeds, out, rec, threads: int | None = None, gpu: bool = False) -> None:
    """Run a classic packed batch on the harness (see the module docstring); ``gpu``: on an NVIDIA
    GPU, one thread per instance (:mod:`pamtune.sim.gpu`, ``backend="cuda"``)."""
    from ..models.valves import LAWS
    from ..plants import valves
    from . import gpu as G

    n = P.shape[0]
    if n == 0:
        return
    vals = valves.values_from_matrix(P, float(dt))
    on0 = np.unique(P[:, K.I_PWM0])
    if on0.size != 1:
        raise ValueError("the harness backend needs one pwm.start_phase per batch")
    law = {v: k for k, v in LAWS.items()}[int(opts[K.OPT_LAW])]
    S = G if gpu else H
    c = S.compile_plant(valves.PLANT, method="rk4" if int(opts[K.OPT_METHOD]) == K.METHOD_RK4 else "euler",
                        switches={"valve.law": law, "pwm.start_phase": "on" if on0[0] == 1.0 else "off"},
                        anti_windup=bool(opts[K.OPT_AW]), d_on_meas=bool(opts[K.OPT_DMEAS]),
                        correction=int(opts[K.OPT_CORR]))
    Pm = np.empty((n, len(c.columns)))
    for j, name in enumerate(c.columns):
        Pm[:, j] = vals[name]
    n_rec = int(opts[K.OPT_N_REC])
    hopts = np.array([opts[K.OPT_N_STEPS], opts[K.OPT_CTRL_EVERY], opts[K.OPT_DELAY] + 1, opts[K.OPT_REC_EVERY],
                      n_rec, opts[K.OPT_STOP_CROSS], opts[K.OPT_CAP_METRIC], 1], dtype=np.int64)
    hrec = np.empty((n, max(n_rec, 1), len(c.signals)))
    S.run_compiled(c, Pm, hopts, float(dt), seeds, out, hrec, threads=threads)
    if n_rec > 0:
        scale = P[:, K.I_SCALE][:, None]
        for j, name in enumerate(K.REC_SIGNALS):
            src, scaled = _REC_MAP[name]
            col = hrec[:, :, c.signals.index(src)]
            rec[:, :, j] = col * scale if scaled else col
