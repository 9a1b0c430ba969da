"""What a gradient NMPC would cost per control step on pamtune's regulator rig (issue 15, item 1).

    pip install casadi            # not a pamtune dependency: this script only measures
    python examples/mpc/nmpc_cost.py --horizon 0.3 --period 0.01 --steps 40

A *reduced* model of ``regulator-dmsp10`` as a gradient NMPC needs it smooth: the regulator's
dead band as a softplus, its two lags as one 50 ms lag, the 44/96 ms dead times dropped (a Pade
state per dead time would add two states and make it harder), the Gaylord tension of the shipped
muscle with ``load.mass_kg`` hanging from it (braid and dashpot dropped). Direct multiple shooting
over the horizon (one RK4 step of the period per interval, 4 substeps), the cost ``sum |e| dt``
smoothed to ``sqrt(e^2 + eps^2)``, the command in ``[0, 1]``, solved by IPOPT (CasADi, exact
Hessian, the graph expanded to SX, warm-started from the previous solution) in closed loop on the reduced model itself.
It prints the solve time per control step (median, 95th percentile, max; one thread) - the figure
MPPI's cost is compared with in docs/mpc.md. It does not control the full plant: the dead times and
the dead band it drops are what MPPI keeps.
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--horizon", type=float, default=0.3, help="horizon [s] (default 0.3)")
    ap.add_argument("--period", type=float, default=0.01, help="control period [s] (default 0.01)")
    ap.add_argument("--steps", type=int, default=40, help="closed-loop steps timed (default 40)")
    a = ap.parse_args(argv)
    import casadi as ca

    import pamtune.plants as pl

    p = pl.load("regulator-dmsp10")
    L, n, M = p["muscle.thread_length_m"], p["muscle.turns"], p["load.mass_kg"]
    g, sp = p["load.gravity_m_per_s2"], p["scenario.setpoint"]
    fs, db, gain, pmax = (p[f"regulator.{k}"] for k in ("command_full_scale_v", "dead_band_v", "gain_pa_per_v", "p_max_pa"))
    tau = p["regulator.up_tau_fast_s"]
    kn = 1.0 / (4.0 * math.pi * n * n)

    def tension(P, l):   # Gaylord: P L^2/(4 pi n^2) (3 (l/L)^2 - 1)
        return P * L * L * kn * (3.0 * (l / L) ** 2 - 1.0)

    # initial muscle length: hanging at rest at zero pressure would collapse the model, so start at
    # the length where 1 bar holds the load (the reduced model's own equilibrium)
    P0 = 1e5
    l0 = L * math.sqrt((M * g / (P0 * L * L * kn) + 1.0) / 3.0)
    x = ca.SX.sym("x", 3)   # stroke q [m], its rate [m/s], pressure [Pa]
    u = ca.SX.sym("u")
    v = u * fs
    p_cmd = gain * ca.log1p(ca.exp((v - db) / 0.05)) * 0.05      # softplus dead band
    p_cmd = pmax - ca.log1p(ca.exp((pmax - p_cmd) / 2e3)) * 2e3    # soft saturation
    l = l0 - x[0]
    xdot = ca.vertcat(x[1], (tension(x[2], l) - M * g) / M, (p_cmd - x[2]) / tau)
    f = ca.Function("f", [x, u], [xdot])
    dt = a.period
    H = max(1, int(round(a.horizon / dt)))
    X, U = ca.SX.sym("X", 3), ca.SX.sym("U")
    xx = X
    h = dt / 4
    for _ in range(4):
        k1 = f(xx, U)
        k2 = f(xx + h / 2 * k1, U)
        k3 = f(xx + h / 2 * k2, U)
        k4 = f(xx + h * k3, U)
        xx = xx + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    F = ca.Function("F", [X, U], [xx])
    opti = ca.Opti()
    Xs = opti.variable(3, H + 1)
    Us = opti.variable(1, H)
    x0p = opti.parameter(3)
    J = 0
    opti.subject_to(Xs[:, 0] == x0p)
    for k in range(H):
        opti.subject_to(Xs[:, k + 1] == F(Xs[:, k], Us[k]))
        e = sp - Xs[0, k + 1]
        J = J + ca.sqrt(e * e + 1e-8) * dt
    opti.subject_to(opti.bounded(0.0, Us, 1.0))
    opti.minimize(J)
    opti.solver("ipopt", {"print_time": False, "expand": True}, {"print_level": 0, "max_iter": 200, "tol": 1e-6,
                                                  "warm_start_init_point": "yes"})
    u_hold = (P0 / gain + db) / fs
    state = np.array([0.0, 0.0, P0])
    opti.set_initial(Us, u_hold)
    opti.set_initial(Xs, np.repeat(state[:, None], H + 1, axis=1))
    times, iters = [], []
    for k in range(a.steps):
        opti.set_value(x0p, state)
        c0 = time.thread_time()
        try:
            sol = opti.solve()
            ok = True
        except RuntimeError:
            sol = opti.debug
            ok = False
        times.append(time.thread_time() - c0)
        iters.append(int(sol.stats()["iter_count"]))
        Uv = np.atleast_1d(sol.value(Us))
        Xv = sol.value(Xs)
        state = np.array(F(state, float(Uv[0]))).reshape(3)
        opti.set_initial(Us, np.concatenate([Uv[1:], Uv[-1:]]))
        opti.set_initial(Xs, np.concatenate([Xv[:, 1:], Xv[:, -1:]], axis=1))
        if not ok:
            print(f"step {k}: IPOPT did not converge", flush=True)
    ms = 1e3 * np.array(times)
    print(f"NMPC (CasADi {ca.__version__} + IPOPT), reduced regulator model, 3 states, horizon {H} x {dt:g} s: "
          f"{np.median(ms):.1f} ms median, {np.percentile(ms, 95):.1f} ms p95, {ms.max():.1f} ms max per step "
          f"({np.median(iters):.0f} IPOPT iterations median), final stroke {state[0]:.4f} m (set-point {sp} m)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
