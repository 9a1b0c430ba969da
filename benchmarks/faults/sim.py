"""Issue 10, the simulator (items 1-5 and the kernel-compile part of 17), reproduced as a user would: public API calls, a copy of
the installed package edited the way a contributor edits it, an independent ODE solution.

Each check returns ``(ok, detail)``; ``benchmarks/fault_list.py`` runs them. Each takes a few
seconds once the kernel is compiled (the first run on a machine compiles it: see item 17).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import pamtune
from pamtune.sim import simulate, simulate_batch

GAINS = dict(kp=778.2, ki=33.0, kd=16.2)


def check_per_instance_inputs() -> tuple[bool, str]:
    """Item 1: per-instance load.* and gas.initial_pressure_pa inputs are used, and equal one-by-one
    runs of ParameterSet.replace (the issue's repro, plus the arm's inertia and the initial pressure)."""
    bad = []
    for name, key, vals in (("thesis-table1", "load.mass_kg", [0.1, 0.5, 2.0]),
                            ("thesis-table1", "gas.initial_pressure_pa", [101325.0, 2e5, 3e5]),
                            ("thesis-arm", "load.inertia_kg_m2", [0.02, 0.05, 0.1])):
        p = pamtune.load_params(name)
        g = GAINS if name == "thesis-table1" else {}
        b = simulate_batch(p, inputs={key: vals}, objective="iae", **g)
        one = [simulate_batch(p.replace({key: v}), objective="iae", n=1, **g).cost[0] for v in vals]
        if len(set(b.cost.tolist())) != len(vals) or not np.array_equal(b.cost, one):
            bad.append(f"{name} {key}: batch {b.cost.tolist()} vs one-by-one {one}")
    try:
        simulate_batch("thesis-table1", inputs={"load.inertia_kg_m2": [0.1, 0.2]}, duration_s=0.01)
        bad.append("an arm field on the mass-spring was silently accepted")
    except pamtune.errors.ConfigError:
        pass
    return (not bad, "; ".join(bad) or "batch == one-by-one for mass, initial pressure, arm inertia; other-load field refused")


def check_stale_kernel_cache() -> tuple[bool, str]:
    """Item 2: a contributor adds a field to params/spec.py in a checkout whose kernels are cached.
    At the next start the cached machine code of both compiled kernels (simulator, virtual bench)
    must be dropped (it has the old column layout compiled in), without anyone clearing caches."""
    src = Path(pamtune.__file__).resolve().parent
    tmp = Path(tempfile.mkdtemp(prefix="pamtune-faults-sim-"))
    try:
        # a cached kernel of the current sources in the copy
        from pamtune.bench import virtual
        from pamtune.sim import backends, cache
        simulate("thesis-table1", duration_s=0.01)
        virtual.advance_lane(np.zeros((pamtune.sim.kernel.N_ROWS, 1)), 0.0, 1e-4, 0, 0.0, 0.0, 0, 0)
        mine = [f.relative_to(src) for d in (backends._compile_numba(), virtual._compile()) for f in cache.cache_files(d)]
        shutil.copytree(src, tmp / "pamtune", copy_function=shutil.copy2)
        cached = [tmp / "pamtune" / f for f in mine if f.suffix == ".nbi" and (tmp / "pamtune" / f).is_file()]
        if len(cached) < 2:
            return False, f"setup: expected cached kernels in the copy, found {[p.name for p in cached]}"
        spec = tmp / "pamtune" / "params" / "spec.py"
        text = spec.read_text()
        anchor = 'FIELDS: list[Field] = [\n'
        spec.write_text(text.replace(anchor, anchor + '    F("muscle", "extra_field", 1.0, "-", 0.0, 2.0, doc="added"),\n', 1))
        code = ("import pamtune, pamtune.sim.backends as B, pamtune.bench.virtual as V; B._compile_numba(); "
                "V._compile(); print(pamtune.__file__)")
        env = dict(os.environ, PYTHONPATH=str(tmp))
        env.pop("NUMBA_CACHE_DIR", None)
        r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120, cwd=tmp)
        if r.returncode != 0:
            return False, f"start-up failed: {r.stderr.strip().splitlines()[-1:]}"
        if not r.stdout.strip().startswith(str(tmp)):
            return False, f"setup: the copy was not the package imported ({r.stdout.strip()})"
        left = [p.name for p in cached if p.exists()]
        if left:
            return False, f"stale cached kernels kept after a spec.py edit: {left}"
        return True, f"{len(cached)} stale cached kernels dropped at start-up after a spec.py edit (digest: sources, spec, versions, CPU)"
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _fill_phase(p, t_eval):
    from scipy.integrate import solve_ivp
    from pamtune.models import geometry, muscle, valves
    Lt, n, l0 = p["muscle.thread_length_m"], p["muscle.turns"], p["muscle.initial_length_m"]
    R, T, patm = p["gas.gas_constant_j_per_kg_k"], p["gas.temperature_k"], p["gas.atmospheric_pressure_pa"]
    M, k, g = p["load.mass_kg"], p["load.spring_n_per_m"], p["load.gravity_m_per_s2"]
    psup = patm + p["supply.gauge_pressure_pa"]
    C, b, tau = p["valve.sonic_conductance_m3_per_s_pa"], p["valve.critical_pressure_ratio"], p["valve.switching_time_s"]
    c, kb, lr = p["muscle.damping_n_s_per_m"], p["muscle.braid_stiffness_n_per_m"], p["muscle.rest_length_m"]

    def parts(s):
        z, zd, m, a = s
        l = l0 - z
        P = m * R * T / geometry.volume(l, Lt, n)
        return P, muscle.pressure_tension(P - patm, l, Lt, n) + kb * max(l - lr, 0.0) + c * (-zd)

    def rhs(t, s):
        P, Tm = parts(s)
        return [s[1], (Tm - k * s[0] - M * g) / M, s[3] * valves.iso6358_flow(psup, P, C, b, T), (1.0 - s[3]) / tau]

    m0 = patm * geometry.volume(l0, Lt, n) / (R * T)
    sol = solve_ivp(rhs, (0, t_eval[-1]), [0.0, 0.0, m0, 0.0], method="LSODA", rtol=1e-11,
                    atol=[1e-13, 1e-11, 1e-15, 1e-13], t_eval=t_eval)
    pt = np.array([parts(sol.y[:, j]) for j in range(sol.y.shape[1])])
    return pt[:, 0] - patm, pt[:, 1]


def check_recorded_signals_in_step() -> tuple[bool, str]:
    """Item 3: recorded pressure and tension at their time stamps against an independent LSODA
    solution of the fill phase (the issue measured 2.3e-3 and 2e-2 of the maxima before)."""
    p = pamtune.load_params("thesis-table1", {"scenario.setpoint": 0.2, "controller.kp": 1e6,
                                              "controller.ki": 0.0, "controller.kd": 0.0})
    r = simulate(p, duration_s=0.1, method="rk4", dt_s=1e-4, record=1)
    pg, tn = _fill_phase(p, r.t)
    ep = np.max(np.abs(r.signals["pressure_gauge_pa"] - pg)) / np.max(pg)
    et = np.max(np.abs(r.signals["tension_n"] - tn)) / np.max(np.abs(tn))
    return (ep < 1e-4 and et < 1e-3,
            f"max error / max: pressure {ep:.1e} (one step of lag: 2.4e-3), tension {et:.1e} (lag: 3.3e-2)")


def check_pwm_start_phase() -> tuple[bool, str]:
    """Item 4: the start phase is an explicit option with a documented default; both work."""
    from pamtune.params.spec import FIELD_BY_KEY
    f = FIELD_BY_KEY.get("pwm.start_phase")
    if f is None:
        return False, "no pwm.start_phase option"
    kw = dict(kp=25.0, ki=0.0, kd=0.0, duration_s=0.012, record=1)   # duty 0.5 at the start
    on = simulate(pamtune.load_params("thesis-table1", {"pwm.start_phase": "on"}), **kw)
    off = simulate(pamtune.load_params("thesis-table1", {"pwm.start_phase": "off"}), **kw)
    a_on, a_off, t = on.signals["fill_valve"], off.signals["fill_valve"], on.t
    first_open_off = float(t[np.argmax(a_off > 0)])
    shown = subprocess.run([str(Path(sys.executable).with_name("pamtune")), "params", "show", "thesis-table1", "--reasons"],
                           capture_output=True, text=True, timeout=60).stdout
    ok = (f.default == "on" and a_on[0] > 0 and 0.0049 < first_open_off < 0.0052 and "start_phase" in shown
          and "RM0090" in shown)
    return ok, (f"default {f.default!r}; 'on' opens the valve in the first step, 'off' after {1e3 * first_open_off:.2f} ms "
                f"((1-d)/f = 5 ms); `params show --reasons` {'cites' if 'RM0090' in shown else 'does not cite'} the peripherals")


#: The figures documented in docs/simulator.md and README for the default 5 s scenario
#: (benchmarks/bench_convergence.py): the largest |IAE error| of a single run of the default
#: Euler at 1e-4 s against RK4 at 1e-6/2e-6 s, over the Table 2/3 gains, controller at 10 kHz.
DOCUMENTED_EULER_1E4_PCT = 6.0


def check_default_accuracy_is_documented() -> tuple[bool, str]:
    """Item 5: the documented accuracy of the default 5 s objective holds: Euler at 1e-4 s against
    RK4 at 1e-5 s (a cheap stand-in for the study's reference), each the mean of 4 micro-perturbed
    runs, is within the documented figure, and README and docs state it."""
    root = Path(__file__).resolve().parents[2]
    docs = (root / "docs" / "simulator.md").read_text()
    readme = (root / "README.md").read_text()
    p = pamtune.load_params("thesis-table1", {"controller.rate_hz": 10000.0})
    g = {"kp": np.array([778.1981, 737.3473, 384.6905, 2049.9084]), "ki": np.array([33.0148, 371.0319, 264.2752, 147.7134]),
         "kd": np.array([16.2071, 16.3310, 2.1301, 19.9065])}
    k = 4   # the default loop's limit cycle is chaotic: compare means over micro-perturbed set-points
    g = {key: np.repeat(v, k) for key, v in g.items()}
    sp = np.tile(p["scenario.setpoint"] * (1.0 + 1e-12 * np.arange(k)), 4)
    ref = simulate_batch(p, method="rk4", dt_s=1e-5, setpoint=sp, **g).iae.reshape(4, k).mean(axis=1)
    eul = simulate_batch(p, setpoint=sp, **g).iae.reshape(4, k).mean(axis=1)
    err = float(np.max(np.abs(eul / ref - 1))) * 100
    stated = f"up to {DOCUMENTED_EULER_1E4_PCT:g} %"
    ok = err <= DOCUMENTED_EULER_1E4_PCT and stated in docs and stated in readme and "5 s" in docs
    return ok, f"Euler 1e-4 s vs RK4 1e-5 s over the default 5 s: max {err:.2f} %; documented bound {stated} " \
               f"({'in' if stated in docs else 'MISSING from'} docs/simulator.md, {'in' if stated in readme else 'MISSING from'} README)"


def check_compile_notice() -> tuple[bool, str]:
    """Item 17 (the kernel part): the first compile of a kernel says so on stderr, at once; a run
    from the cache says nothing. The compile itself is not waited for: the process is ended as soon
    as its notice appears (a fresh, empty numba cache folder makes it compile)."""
    import select
    import time

    exe = str(Path(sys.executable).with_name("pamtune"))
    args = [exe, "simulate", "thesis-table1", "--method", "rk4", "--duration", "0.01", "--json"]
    warm = subprocess.run(args, capture_output=True, text=True, timeout=600)   # compiles if not cached yet
    cached = subprocess.run(args, capture_output=True, text=True, timeout=120)
    if cached.returncode != 0 or "compiling" in cached.stderr:
        return False, f"a run from the cache printed {cached.stderr.strip()!r} (exit {cached.returncode})"
    tmp = tempfile.mkdtemp(prefix="pamtune-faults-numba-")
    proc = subprocess.Popen(args, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
                            env=dict(os.environ, NUMBA_CACHE_DIR=tmp, PAMTUNE_CACHE_DIR=tmp))
    t0, line = time.monotonic(), ""
    try:
        while time.monotonic() - t0 < 60:
            ready, _, _ = select.select([proc.stderr], [], [], 1.0)
            if ready:
                line = proc.stderr.readline()
                if "compiling" in line or not line:
                    break
    finally:
        proc.kill()
        proc.wait()
        shutil.rmtree(tmp, ignore_errors=True)
    waited = time.monotonic() - t0
    # the classic kernel's notice or the plant harness's (the default backend since issue 11)
    ok = ("compiling" in line and "rk4" in line
          and ("cached afterwards" in line or "once per machine" in line))
    return ok, (f"notice after {waited:.1f} s: {line.strip()!r}; nothing printed from the cache"
                if ok else f"no notice within {waited:.0f} s of a real compile (got {line.strip()!r}); {warm.returncode}")


CHECKS = [
    ("1", "per-instance load/initial-pressure inputs count", check_per_instance_inputs),
    ("2", "stale compiled kernel after a spec.py edit", check_stale_kernel_cache),
    ("3", "recorded pressure/tension at their time stamps", check_recorded_signals_in_step),
    ("4", "PWM start phase explicit and documented", check_pwm_start_phase),
    ("5", "default 5 s objective accuracy as documented", check_default_accuracy_is_documented),
    ("17", "first kernel compile announced on stderr, cache loads silent", check_compile_notice),
]
