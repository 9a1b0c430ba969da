"""Benchmark of the batched simulator (issue 2): throughput, compile time, the python-control peer
and the step-size convergence study.

Prints Markdown tables (or one JSON object with ``--json``):

1. throughput in instance-steps per second on the Table 1 closed loop (5 s at dt = 1e-4 s, PID
   every step as in the thesis, and at 1 kHz), with 1 and 2 threads, by wall time and by CPU time;
   the time of a 1 000-instance batch;
2. first-call time: compiling the kernel from scratch (``PAMTUNE_NO_CACHE=1``) and loading it from
   the on-disk cache, each in a fresh process;
3. the same closed loop (pamtune's model functions, one Euler step per sample) as a discrete-time
   ``control.nlsys`` simulated by ``control.input_output_response``: time per simulation and its IAE
   against pamtune's;
4. step-size convergence: IAE at dt = 1e-4 ... 1e-5 s (Euler and RK4) against RK4 at 1e-6 s, with
   the controller at a fixed 10 kHz;
5. the plant harness (issues 11, 12; ``--harness`` runs only this): the CPU model and its SIMD
   flags; the compiler's own output (numba ``inspect_asm``) of each compiled harness, counting packed
   double arithmetic on ymm/zmm registers (vectorised lanes) against scalar ``...sd`` arithmetic;
   instance-steps per CPU-second on one thread for every shipped plant, the classic kernel on the
   same Table 1 batch, and the hand-vectorised C port of ``../shared/bench/cport.c`` (built here
   with gcc, same gains, same CPU-time measure) with the ratio to it.

CPU time (``time.process_time`` of the one working thread) is what is compared: on a machine
shared with other jobs it is far less disturbed than wall time (the C port's figure under load 9
on 2 cores was within 2 % of its idle figure).

Usage::

    .venv/bin/python benchmarks/bench_sim.py [--quick] [--json] [--harness]
"""
from __future__ import annotations

import argparse
import json
import inspect
import math
import os
import platform
import subprocess
import sys
import time

import numpy as np

import pamtune
from pamtune.sim import simulate_batch

REPRESENTATIVE = {"kp": [778.1981, 737.3473, 384.6905, 2049.9084], "ki": [33.0148, 371.0319, 264.2752, 147.7134],
                  "kd": [16.2071, 16.3310, 2.1301, 19.9065]}  # thesis Tables 2 and 3


def _gains(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {"kp": rng.uniform(300, 3000, n), "ki": rng.uniform(0, 1000, n), "kd": rng.uniform(0, 20, n)}


def throughput(n: int, threads: int, params, repeats: int = 3) -> dict:
    g = _gains(n)
    simulate_batch(params, duration_s=0.01, threads=threads, **g)  # compile / load
    steps = round(params["scenario.duration_s"] / params["simulation.dt_s"])
    best_w, best_c = math.inf, math.inf
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        simulate_batch(params, threads=threads, **g)
        best_w = min(best_w, time.perf_counter() - t0)
        best_c = min(best_c, time.process_time() - c0)
    return {"n": n, "threads": threads, "wall_s": best_w, "cpu_s": best_c,
            "Msteps_per_s_wall": n * steps / best_w / 1e6, "Msteps_per_cpu_s": n * steps / best_c / 1e6,
            "Msteps_per_s_per_thread_wall": n * steps / best_w / 1e6 / threads}


def first_call(no_cache: bool) -> float:
    code = ("import time;t=time.perf_counter();import numpy as np;from pamtune.sim import simulate_batch;"
            "simulate_batch('thesis-table1', kp=np.array([800.0]), ki=100.0, kd=16.0, duration_s=0.01);"
            "print(time.perf_counter()-t)")
    env = dict(os.environ, **({"PAMTUNE_NO_CACHE": "1"} if no_cache else {}))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def python_control_peer(duration_s: float) -> dict:
    """The Table 1 loop as a discrete-time control.nlsys built from pamtune's model functions."""
    import control as ct

    from pamtune.control.pid import pid_update
    from pamtune.models import geometry, muscle, pwm, valves
    from pamtune.models.loads import acceleration

    p = pamtune.load_params("thesis-table1")
    dt = p["simulation.dt_s"]
    Lt, nt, l0, lr = p["muscle.thread_length_m"], p["muscle.turns"], p["muscle.initial_length_m"], p["muscle.rest_length_m"]
    R, T, patm = p["gas.gas_constant_j_per_kg_k"], p["gas.temperature_k"], p["gas.atmospheric_pressure_pa"]
    M, k, g = p["load.mass_kg"], p["load.spring_n_per_m"], p["load.gravity_m_per_s2"]
    psup = patm + p["supply.gauge_pressure_pa"]
    C, b = p["valve.sonic_conductance_m3_per_s_pa"], p["valve.critical_pressure_ratio"]
    kv, kvbar = pwm.valve_filter(p["valve.switching_time_s"], dt)
    c, kb, f = p["muscle.damping_n_s_per_m"], p["muscle.braid_stiffness_n_per_m"], p["pwm.frequency_hz"]
    kp, ki, kd = REPRESENTATIVE["kp"][0], REPRESENTATIVE["ki"][0], REPRESENTATIVE["kd"][0]

    def update(t, x, u, params):
        z, zd, m, qf, onf, qe, one, af, ae, integ, eprev, first = x
        e = u[0] - z
        uc, integ = pid_update(e, z, eprev, z, integ, dt, kp, ki, kd, 1.0, True, False, first > 0.5, 0)
        qf, onf, mf = pwm.pwm_step(qf, onf, max(uc, 0.0), f, dt)
        qe, one, me = pwm.pwm_step(qe, one, max(-uc, 0.0), f, dt)
        af, afm = pwm.valve_opening_step(af, mf, kv, kvbar)
        ae, aem = pwm.valve_opening_step(ae, me, kv, kvbar)
        l = l0 - z
        P = m * R * T / geometry.volume(l, Lt, nt)
        Tm = muscle.tension(P - patm, l, -zd, Lt, nt, lr, kb, c)
        zdd = acceleration(Tm, z, zd, M, 1.0, k, 0.0, 0.0, M * g)
        mdot = afm * valves.iso6358_flow(psup, P, C, b, T) - aem * valves.iso6358_flow(P, patm, C, b, T)
        zd = zd + zdd * dt
        return [z + zd * dt, zd, m + mdot * dt, qf, onf, qe, one, af, ae, integ, e, 0.0]

    sys_ = ct.nlsys(update, lambda t, x, u, params: x[0:1], inputs=["setpoint"], outputs=["z"], states=12, dt=dt,
                    name="pam_table1")
    nsteps = round(duration_s / dt)
    Tv = np.arange(nsteps + 1) * dt
    m0 = patm * geometry.volume(l0, Lt, nt) / (R * T)
    x0 = [0.0, 0.0, m0, 0, 0, 0, 0, 0, 0, 0, 0, 1.0]
    t0 = time.perf_counter()
    resp = ct.input_output_response(sys_, Tv, np.full_like(Tv, p["scenario.setpoint"]), x0)
    wall = time.perf_counter() - t0
    iae_peer = float(np.sum(np.abs(p["scenario.setpoint"] - resp.outputs[:-1])) * dt)
    ours = simulate_batch(p, duration_s=duration_s, kp=np.array([kp]), ki=ki, kd=kd).iae[0]
    return {"steps": nsteps, "wall_s": wall, "s_per_5s_sim": wall * 50_000 / nsteps,
            "Msteps_per_s": nsteps / wall / 1e6, "iae_python_control": iae_peer, "iae_pamtune": float(ours),
            "iae_rel_diff": iae_peer / float(ours) - 1}


def convergence(duration_s: float) -> list[dict]:
    p = pamtune.load_params("thesis-table1", {"controller.rate_hz": 10000.0})
    g = {k: np.array(v) for k, v in REPRESENTATIVE.items()}
    ref = simulate_batch(p, duration_s=duration_s, method="rk4", dt_s=1e-6, **g).iae
    rows = []
    for method in ("euler", "rk4"):
        for dt in (1e-4, 5e-5, 2e-5, 1e-5):
            iae = simulate_batch(p, duration_s=duration_s, method=method, dt_s=dt, **g).iae
            err = 100 * (iae / ref - 1)
            rows.append({"method": method, "dt_s": dt, "err_pct": err.tolist(), "max_abs_err_pct": float(np.max(np.abs(err)))})
    return rows


def cpu_info() -> dict:
    """CPU model and the SIMD flags that matter for the kernel."""
    model, flags = platform.processor() or "?", set()
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
            elif line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
    except OSError:
        pass
    simd = [f for f in ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512dq", "avx512vl") if f in flags]
    return {"model": model, "simd": simd}


def _cport_rate(n: int, steps: int) -> float | None:
    """M instance-steps per CPU-second of the C port of ../shared/bench (None without gcc or the port)."""
    import ctypes
    import shutil
    import tempfile
    from pathlib import Path

    here = Path(__file__).resolve().parents[2] / "shared" / "bench"
    if not (here / "cport.c").is_file() or shutil.which("gcc") is None:
        return None
    z = np.load(here / "table1_row.npz")
    g = _gains(n, 5)
    P = np.tile(z["row"], (n, 1))
    for k in ("kp", "ki", "kd"):
        P[:, int(z[k])] = g[k]
    P = np.ascontiguousarray(P)
    with tempfile.TemporaryDirectory() as tmp:
        so = os.path.join(tmp, "libcport.so")
        subprocess.run(["gcc", "-O3", "-march=native", "-ffast-math", "-fopenmp", "-shared", "-fPIC", "-DFAITHFUL=0",
                        str(here / "cport.c"), "-o", so, "-lm"], check=True)
        L = ctypes.CDLL(so)
        dp = ctypes.POINTER(ctypes.c_double)
        L.cport_run.argtypes = [dp, ctypes.c_int, ctypes.c_int, ctypes.c_double, ctypes.c_int, dp]
        out = np.empty((n, 16))
        best = math.inf
        for _ in range(3):
            c0 = time.process_time()
            L.cport_run(P.ctypes.data_as(dp), n, steps, float(z["dt"]), 1, out.ctypes.data_as(dp))
            best = min(best, time.process_time() - c0)
    return n * steps / best / 1e6


def harness_section(quick: bool, asm_all: bool = True) -> dict:
    """Section 5: vector registers in the compiled code and throughput of every shipped plant."""
    import pamtune.plants as pl
    from pamtune.sim import harness as H

    out: dict = {"cpu": cpu_info(), "plants": []}
    n = 512 if quick else 2048
    dur = 0.2 if quick else 0.5
    sets = {"pam-valves": "thesis-table1", **{v: k for k, v in pl.available_sets().items() if v != "pam-valves"}}
    from pamtune.sim.scenario import Scenario

    for plant_name, set_name in sets.items():
        p = pl.load(set_name)
        # an open-loop plant driven by a replayed trace (prescribed pressure) is timed on a ramp
        # 0 -> 4 bar gauge over the run, then held
        kw = {}
        act = pl.get(plant_name).actuate
        if act is not None and "replay" in inspect.signature(getattr(act, "py_func", act)).parameters:
            kw["scenario"] = Scenario.replay_input([(0.0, 0.0), (dur, 4e5), (10.0, 4e5)])
        g = _gains(n)
        scale = {k: float(p[f"controller.{k}"]) for k in ("kp", "ki", "kd")}
        gains = {k: scale[k] * (0.5 + np.random.default_rng(1).random(n)) for k in scale} \
            if plant_name != "pam-valves" else g
        t0 = time.perf_counter()
        pl.simulate_batch(p, duration_s=0.01, threads=1, **kw, **{k: v[:8] for k, v in gains.items()})
        first = time.perf_counter() - t0
        steps = round(dur / p["simulation.dt_s"])
        best = math.inf
        for _ in range(3):
            c0 = time.process_time()
            pl.simulate_batch(p, duration_s=dur, threads=1, **kw, **gains)
            best = min(best, time.process_time() - c0)
        c = next(c for c in H._COMPILED.values() if c.key[0] == id(pl.get(plant_name)))
        row = {"plant": plant_name, "set": set_name, "states": len(pl.get(plant_name).states),
               "width": c.width, "rows": H.touched_rows(pl.get(plant_name)), "first_call_s": first,
               "Msteps_per_cpu_s": n * steps / best / 1e6,
               # per step of state: instance-steps x continuous states (issue 12: every plant within 2x
               # of the Table 1 loop on this measure)
               "Mstate_steps_per_cpu_s": n * steps * len(pl.get(plant_name).states) / best / 1e6}
        if asm_all or plant_name == "pam-valves":
            row["asm"] = H.vector_report(c)
        out["plants"].append(row)
    # the classic kernel and the C port on the same Table 1 batch (same gains, 1 thread, CPU time)
    p = pamtune.load_params("thesis-table1")
    g = _gains(n)
    simulate_batch(p, duration_s=0.01, threads=1, backend="numba", **g)   # the default backend is the harness
    steps = round(dur / p["simulation.dt_s"])
    best = math.inf
    for _ in range(3):
        c0 = time.process_time()
        simulate_batch(p, duration_s=dur, threads=1, backend="numba", **g)
        best = min(best, time.process_time() - c0)
    out["classic_kernel_Msteps_per_cpu_s"] = n * steps / best / 1e6
    out["cport_Msteps_per_cpu_s"] = _cport_rate(n, steps)
    return out


def print_harness(h: dict) -> None:
    cpu = h["cpu"]
    print(f"## plant harness\n\nCPU: {cpu['model']}; SIMD: {' '.join(cpu['simd'])}\n")
    print("| plant | set | states | width x rows | first call [s] | M inst-steps per CPU-s (1 thread) | "
          "M state-steps per CPU-s (/ Table 1's) | packed ymm / zmm / scalar arithmetic, vdivpd, vsqrtpd, vmaskmovpd |")
    print("|---|---|---|---|---|---|---|---|")
    ref = next((r for r in h["plants"] if r["set"] == "thesis-table1"), h["plants"][0]).get("Mstate_steps_per_cpu_s")
    for r in h["plants"]:
        a = r.get("asm")
        asm = (f"{a['packed_ymm']} / {a['packed_zmm']} / {a['scalar']}, {a['vdivpd']}, {a['vsqrtpd']}, "
               f"{a['vmaskmov']}") if a else "-"
        ss = r.get("Mstate_steps_per_cpu_s")
        per_state = f"{ss:.1f} ({ss / ref:.2f})" if ss and ref else "-"
        print(f"| {r['plant']} | {r['set']} | {r['states']} | {r['width']} x {r['rows']} | {r['first_call_s']:.2f} | "
              f"{r['Msteps_per_cpu_s']:.1f} | {per_state} | {asm} |")
    t1 = h["plants"][0]["Msteps_per_cpu_s"]
    ck, cp = h["classic_kernel_Msteps_per_cpu_s"], h["cport_Msteps_per_cpu_s"]
    print(f"\nTable 1 (thesis-table1, PID every step): harness {t1:.1f}, classic kernel {ck:.1f}"
          + (f", C port {cp:.1f} M inst-steps per CPU-s: harness / C = {t1 / cp:.2f} (target 0.8)" if cp else
             " (C port not built: no gcc or ../shared/bench)") + "\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller batches, shorter peer run")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--harness", action="store_true", help="only section 5 (the plant harness)")
    a = ap.parse_args(argv)
    if a.harness:
        h = harness_section(a.quick) | {"load_avg": os.getloadavg()}
        if a.json:
            print(json.dumps(h, indent=2))
        else:
            print(f"# bench_sim --harness (load average {h['load_avg'][0]:.1f}, {os.cpu_count()} CPUs)\n")
            print_harness(h)
        return 0
    p = pamtune.load_params("thesis-table1")
    p_1k = p.replace({"controller.rate_hz": 1000.0})
    res: dict = {"machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                             "load_avg": os.getloadavg()}}
    res["first_call_s"] = {"no_cache": first_call(True), "cached": first_call(False)}
    n = 512 if a.quick else 2048
    res["throughput"] = [throughput(n, th, pp) | {"controller": lab}
                         for lab, pp in (("every step (10 kHz)", p), ("1 kHz", p_1k)) for th in (1, 2)]
    res["batch_1000_s"] = {th: throughput(1000, th, p, repeats=2)["wall_s"] for th in (1, 2)}
    res["python_control"] = python_control_peer(0.5 if a.quick else 2.0)
    res["convergence_1s"] = convergence(1.0)
    res["harness"] = harness_section(a.quick)
    res["machine"]["load_avg_end"] = os.getloadavg()
    if a.json:
        print(json.dumps(res, indent=2))
        return 0
    print(f"# bench_sim (load average {res['machine']['load_avg'][0]:.1f} at start, "
          f"{res['machine']['load_avg_end'][0]:.1f} at end, {res['machine']['cpus']} CPUs)\n")
    print(f"first call: {res['first_call_s']['no_cache']:.2f} s compiling, {res['first_call_s']['cached']:.2f} s from the cache\n")
    print("| controller | threads | batch | wall [s] | M inst-steps/s (wall) | per thread | M inst-steps per CPU-s |")
    print("|---|---|---|---|---|---|---|")
    for r in res["throughput"]:
        print(f"| {r['controller']} | {r['threads']} | {r['n']} | {r['wall_s']:.3f} | {r['Msteps_per_s_wall']:.1f} | "
              f"{r['Msteps_per_s_per_thread_wall']:.1f} | {r['Msteps_per_cpu_s']:.1f} |")
    b = res["batch_1000_s"]
    print(f"\n1 000-instance batch (5 s each): {b[1]:.3f} s on 1 thread, {b[2]:.3f} s on 2\n")
    pc = res["python_control"]
    print(f"python-control nlsys peer: {pc['s_per_5s_sim']:.2f} s per 5 s simulation ({pc['Msteps_per_s']:.3f} M steps/s); "
          f"IAE {pc['iae_python_control']:.5g} vs pamtune {pc['iae_pamtune']:.5g} ({100 * pc['iae_rel_diff']:+.3f} %)\n")
    print("step-size convergence, 1 s, controller 10 kHz, IAE error vs RK4 at 1e-6 s [%] (Table 2 #1, Table 3 #1, #3, #4)\n")
    print("| method | dt [s] | errors [%] | max abs [%] |\n|---|---|---|---|")
    for r in res["convergence_1s"]:
        print(f"| {r['method']} | {r['dt_s']:g} | {', '.join(f'{e:+.2f}' for e in r['err_pct'])} | {r['max_abs_err_pct']:.2f} |")
    print()
    print_harness(res["harness"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
