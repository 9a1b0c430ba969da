"""The compiled harness: one closed-loop simulator for every plant of :mod:`pamtune.plants`.

A plant (:class:`pamtune.plants.protocol.Plant`) declares its fields, states, actuation and
right-hand side; the harness supplies everything else, compiled once per plant and configuration:

* the scenario (a set-point step at ``scenario.step_time_s``, the duration, the step size);
* the sensor: dead time (``sensor.delay_s``, in controller samples), Gaussian noise (one
  splitmix64 stream per instance, a function of the seed and the instance only) and quantisation;
* the controller: :func:`pamtune.control.pid.pid_update` at ``controller.rate_hz`` (every step by
  default), with the plant's optional command dead times;
* the integrator: semi-implicit Euler (positions advance with the new velocities of the plant's
  ``kinematics``) or classical RK4, generic over the plant's state vector;
* health (non-finite state -> status 3, outside the plant's ``valid`` domain -> status 4), the
  online metrics of :data:`pamtune.sim.kernel.OUT_FIELDS` (IAE/ITAE/ISE, t10/t90/t98, overshoot,
  settling, peak, early stops), and recording.

How it is compiled
------------------
The harness *generates* the source of one block function per (plant, block width, method,
switches, controller options) with every row of its work matrix a literal constant, binds the
plant's functions into it by their argument names, writes it to a file named by a digest of
everything compiled (the generated text, the plant's source files, :mod:`pamtune.models`,
:mod:`pamtune.control.pid`, this file, numba's version) and compiles it with numba's on-disk
cache (the digest is :func:`pamtune.sim.cache.kernel_digest`, which adds the Python, NumPy, numba
and llvmlite versions and the CPU and its features). So the cache key covers everything compiled,
and variants are compiled on demand: a switch that is never used costs nothing, and one
configuration costs one compile.

Each step of a block is three lane loops (controller | actuation + plant | health + metrics),
written without early exits or short-circuit conditions (bitwise ``&`` on booleans, selects
between values already loaded), over a work matrix ``W`` of shape ``(rows, WIDTH)`` whose rows
are compile-time constants: LLVM can then prove that its rows do not overlap and vectorise the
lane loops (AVX2: 4 lanes, AVX-512: 8 lanes per instruction). ``WIDTH`` is chosen so that the rows
the loops touch fit in 24 KiB of the 32 KiB L1 data cache. See docs/plants.md.
"""
from __future__ import annotations

import hashlib
import importlib.util
import math
import os
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import ConfigError
from . import kernel as _K
from .kernel import splitmix



#: Metric columns of ``out`` (the classic kernel's, so objectives and reports read both alike).
OUT_FIELDS = list(_K.OUT_FIELDS)
STATUS_NAMES = dict(_K.STATUS_NAMES)
STATUS_NAMES[4] = "state left the plant's valid domain"
#: The harness-only column after OUT_FIELDS when switches are counted (``count_switches``):
#: on/off valve switches (valve plants) or command reversals (other plants) over the run.
SWITCH_FIELD = "switches"
#: A command reversal counts when ``u`` moves back by more than this fraction of
#: ``controller.output_limit`` from its last extreme (a hysteresis band: noise-free holding is 0).
REVERSAL_BAND = 0.02
#: Signals every recording starts with; then the plant's states, memory and outputs.
BASE_SIGNALS = ["t", "setpoint", "y_measured", "y", "u"]

OPT_NAMES = ["n_steps", "ctrl_every", "nbuf", "rec_every", "n_rec", "stop_cross", "cap_metric", "ncbuf"]
_FASTMATH = {"contract", "arcp", "nsz", "afn", "reassoc"}
#: Bytes of the L1 data cache the rows touched per step may use (of 32 KiB).
L1_BUDGET = 24 * 1024
WIDTHS = (8, 16, 32, 64)
#: Metrics whose update is "a new value or the one already there" (two banks, see _Gen.metrics_loop).
KEPT = ["status", "tend", "t10", "t90", "t98", "os", "peak", "tpeak", "tset", "tlast", "pmax", "iae", "itae", "ise"]
_METRIC_ROWS = ["u", "integ", "dprev", "eprev", "yprev", "ymeas", "iae", "itae", "ise", "t98", "t10", "t90", "tlast",
                "tset", "os", "peak", "tpeak", "pmax", "status", "active", "tend", "y0", "step", "dir", "dirstep", "iquant",
                "dfilt_a"]


# ---------------------------------------------------------------------------------------------------
# packing
@dataclass
class Packed:
    """Per-instance columns of a batch: ``P[:, j]`` is lane quantity ``names[j]``."""

    names: list[str]
    P: np.ndarray
    values: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return self.P.shape[0]

    def col(self, name: str) -> np.ndarray:
        return self.P[:, self.names.index(name)]


def batch_size(inputs: Mapping[str, Any]) -> int:
    n = 1
    for key, v in inputs.items():
        a = np.asarray(v, dtype=float)
        if a.ndim > 1:
            raise ConfigError(key, f"array of shape {a.shape}", "a scalar or a 1-D array")
        if a.ndim == 1 and a.size != 1:
            if n not in (1, a.size):
                raise ConfigError(key, f"array of length {a.size}", f"length {n}, matching the other inputs, or a scalar")
            n = a.size
    return n


def lane_values(plant, params: Mapping[str, Any], inputs: Mapping[str, Any] | None, n: int | None,
                dt: float) -> tuple[dict[str, Any], int]:
    """Per-instance values by identifier (fields, overrides, then ``derive`` and ``initial``).

    Every per-instance field is an array of length ``n`` (overrides validated against the field's
    bounds); batch-wide fields are scalars or text. ``derive`` is the only place derived
    quantities are computed.
    """
    from ..plants.protocol import ident

    resolved = {plant.resolve(k): v for k, v in (inputs or {}).items()}
    if n is None:
        n = batch_size(resolved)
    fk = plant.field_by_key
    vals: dict[str, Any] = {}
    for f in plant.fields:
        if f in plant.lane_fields:
            vals[ident(f.key)] = np.full(n, float(params[f.key]))
        else:
            vals[ident(f.key)] = params[f.key]
    for key, v in resolved.items():
        a = np.asarray(v, dtype=float)
        f = fk[key]
        bad = ~np.isfinite(a) | ((a < f.lo) if f.lo is not None else False) | ((a > f.hi) if f.hi is not None else False)
        if np.any(bad):
            val = a.flat[int(np.argmax(bad))] if a.ndim else float(a)
            raise ConfigError(key, float(val), f"finite numbers in [{f.lo:g}, {f.hi:g}] {f.unit}")
        vals[ident(key)] = np.array(np.broadcast_to(a, (n,)), dtype=float)
    if plant.derive is not None:
        der = plant.derive(vals, dt)
        missing = set(plant.derived) - set(der)
        if missing:
            raise ConfigError(f"plant {plant.name}.derive", sorted(missing), "every declared derived name")
        vals.update({k: np.broadcast_to(np.asarray(v, dtype=float), (n,)) for k, v in der.items()})
    init = plant.initial(vals) if plant.initial is not None else {}
    for s in (*plant.states, *plant.memory):
        vals["init_" + s] = np.broadcast_to(np.asarray(init.get(s, 0.0), dtype=float), (n,))
    return vals, n


# ---------------------------------------------------------------------------------------------------
# code generation
class _Gen:
    """Builds the source of one block function (see :func:`generate`)."""

    def __init__(self, plant, width: int, method: str, switches: Mapping[str, int], aw: bool, dmeas: bool,
                 corr: int, scenario: tuple[str, str] = ("step", "none"), law: tuple = ("pid",),
                 count_switches: bool = False):
        from ..plants.protocol import HARNESS_LANE, ident

        self.plant, self.width, self.method = plant, width, method
        # the controller law (compile-time): ("pid",) or ("mlp", n_in, H1, H2) -- see
        # pamtune.control.policy; ("pid",) without switch counting generates exactly the PID code
        self.law = tuple(law)
        self.count_switches = bool(count_switches)
        #: PWM valves of the plant (memory on-states, :data:`pamtune.sim.stepper.PWM_VALVES`): their
        #: switches are counted; a plant without them counts the command's reversals (switch_count)
        from .stepper import PWM_VALVES
        self.valves = list(PWM_VALVES) if all(m in plant.memory for m, _ in PWM_VALVES) else []
        # the scenario's compile-time part (pamtune.sim.scenario): (profile, replay); ("step",
        # "none") generates exactly the code of a plain step
        self.profile, self.replay = scenario
        self.switches = dict(switches)
        self.aw, self.dmeas, self.corr = aw, dmeas, corr
        args = plant.function_args()
        self.args = args
        lane_ids = {ident(f.key) for f in plant.lane_fields} | set(plant.derived)
        special = {"u", "dt", "t", "replay"} | set(self.switches) | {f"u_delayed_{j}" for j in range(len(plant.command_delays))}
        known = set(plant.states) | set(plant.memory) | set(plant.inputs) | set(plant.outputs)
        used: list[str] = []
        for fn, names in args.items():
            for a in names:
                if a in lane_ids:
                    if a not in used:
                        used.append(a)
                elif a not in special and a not in known:
                    raise ConfigError(f"plant {plant.name}.{fn}", a,
                                      "an argument naming a state, memory, input, output, per-instance field "
                                      "(section_name), derived quantity, switch, u, dt, t or u_delayed_J")
        self.harness = {k: ident(v) for k, v in HARNESS_LANE.items()}
        params = list(dict.fromkeys([*self.harness.values(), "cap",
                                     *[f"udelay_{j}" for j in range(len(plant.command_delays))], *used]))
        if self.law[0] == "mlp":
            params.append("pidx")   # the row of this instance's weights in the policy matrix
        self.params = params
        rows: dict[str, int] = {}
        for p in params:
            rows["p:" + p] = len(rows)
        for s in plant.states:
            rows["x:" + s] = len(rows)
        for s in plant.memory:
            rows["m:" + s] = len(rows)
        for s in plant.inputs:
            rows["i:" + s] = len(rows)   # the actuation's inputs of the last step (for recording)
        if plant.peak is not None:
            rows["o:" + plant.peak[0]] = len(rows)   # the peak output at the start of this step
        for s in _METRIC_ROWS:
            rows["s:" + s] = len(rows)
        for j in range(len(plant.command_delays)):
            rows[f"s:ud{j}"] = len(rows)
        for s in KEPT + ["integ"]:   # the second bank of the kept metrics (see metrics_loop), integral
            rows["k:" + s] = len(rows)
        if self.count_switches:   # switch count, and the reversal detector's extreme and direction
            for s in ["swn", "swext", "swdir"] + [f"sw_{v}" for v, _ in self.valves]:
                rows["s:" + s] = len(rows)
        self.rows = rows
        self.lines: list[str] = []

    def r(self, key: str) -> int:
        return self.rows[key]

    def emit(self, s: str, ind: int) -> None:
        self.lines.append("    " * ind + s)

    def bind(self, fn: str, env: Mapping[str, str]) -> str:
        """Argument list of plant function ``fn`` from ``env`` (name -> expression)."""
        out = []
        for a in self.args[fn]:
            if a in env:
                out.append(env[a])
            elif a in self.switches:
                out.append(str(int(self.switches[a])))
            elif ("p:" + a) in self.rows:
                out.append(f"W[{self.r('p:' + a)}, i]")
            elif a == "dt":
                out.append("dt")
            elif a == "t":
                out.append("t")
            elif a == "replay":
                if self.replay != "input":
                    raise ConfigError(f"plant {self.plant.name}.{fn}", a,
                                      "a replayed input trace: scenario=Scenario.replay_input(table) in Python, or "
                                      "pamtune simulate SET --scenario FILE with a replay table (examples/scenario/)")
                out.append("rep_v")
            elif a.startswith("u_delayed_"):
                out.append(f"W[{self.r('s:ud' + a[len('u_delayed_'):])}, i]")
            else:
                raise ConfigError(f"plant {self.plant.name}.{fn}", a, "an argument available to this function")
        return ", ".join(out)

    def state_env(self) -> dict[str, str]:
        env = {s: f"W[{self.r('x:' + s)}, i]" for s in self.plant.states}
        env.update({s: f"W[{self.r('m:' + s)}, i]" for s in self.plant.memory})
        env.update({s: f"W[{self.r('i:' + s)}, i]" for s in self.plant.inputs})
        env["u"] = f"W[{self.r('s:u')}, i]"
        return env

    def source(self) -> str:
        p, W = self.plant, self.width
        R = self.r
        H = {k: R("p:" + v) for k, v in self.harness.items()}
        nd = len(p.command_delays)
        e = self.emit
        mlp = self.law[0] == "mlp"
        pol_args = ", pol, polsc" if mlp else ""   # the policy's weight rows (flat) and its scales
        if self.plain_step:
            e(f"def run(P, opts, dt, seeds, out, rec{pol_args}):", 0)
        else:   # a scenario's batch-wide arrays (pamtune.sim.scenario.Scenario.arrays)
            e(f"def run(P, opts, dt, seeds, out, rec, prof, tab_t, tab_v, rep_t, rep_v_{pol_args}):", 0)
        e(f'"""Generated by pamtune.sim.harness for plant {p.name!r}: width {W}, method {self.method}."""', 1)
        e("n = P.shape[0]", 1)
        e("n_steps = opts[0]; ctrl_every = opts[1]; nbuf = opts[2]; rec_every = opts[3]; n_rec = opts[4]", 1)
        e("stop_cross = opts[5] != 0; cap_metric = opts[6]; ncbuf = opts[7]", 1)
        e("Ts = ctrl_every * dt", 1)
        e("inv_Ts = 1.0 / Ts", 1)
        if mlp:   # pamtune.control.policy.MLPSpec.scales
            e("pys = polsc[0]; pts = polsc[1]; pps = polsc[2]; pic = polsc[3]; pul = polsc[4]", 1)
        if not self.plain_step:
            e("prof_idwell = prof[0]; prof_n = prof[1]; prof_in = prof[2]; prof_iramp = prof[3]", 1)
            e("prof_a = prof[4]; prof_w = prof[5]; prof_hold = prof[6] != 0.0", 1)
            e("sp_tab = 0.0; rep_v = 0.0", 1)
        e("for s0 in range(0, n, WIDTH):", 1)
        e("nl = min(WIDTH, n - s0)", 2)
        e("W = np.zeros((NROWS, WIDTH))", 2)
        e("Rng = np.empty(WIDTH, dtype=np.uint64)", 2)
        e("noise = np.zeros(WIDTH)", 2)
        e("buf = np.empty((nbuf, WIDTH))", 2)
        e("cbuf = np.zeros((ncbuf, WIDTH))", 2)
        if mlp:
            e(f"hb = np.empty({self.law[2]})", 2)
        e("any_noise = False", 2)
        e("for i in range(WIDTH):", 2)
        e("src = s0 + min(i, nl - 1)", 3)
        self.lane_init(H, 3)
        env = self.state_env()
        e("k_rec = 0; pos = 0; cpos = 0; cur = 0; cb = 0", 2)
        e("for step in range(n_steps):", 2)
        e("t = step * dt", 3)
        if self.profile == "table":   # batch-wide: once per step, outside the lane loops
            e("sp_tab = interp1(tab_t, tab_v, t, prof_hold)", 3)
        if self.replay == "command":
            e("rep_v = interp1(rep_t, rep_v_, t, False)", 3)
        elif self.replay == "input":   # the middle of the step (second order for a smooth trace)
            e("rep_v = interp1(rep_t, rep_v_, t + 0.5 * dt, False)", 3)
        # ---- controller
        e("if step % ctrl_every == 0:", 3)
        e("if any_noise:", 4)
        e("for i in range(WIDTH):", 5)
        e(f"noise[i] = normal(Rng, i, W[{H['noise']}, i]) if W[{H['noise']}, i] > 0.0 else 0.0", 6)
        e("old = pos + 1", 4)
        e("if old >= nbuf:", 4)
        e("old = 0", 5)
        # four copies of the lane loop, so that no per-lane branch remains in any of them: the first
        # sample (no derivative history) or not, and a plain sensor (no dead time, no noise) or not
        # the integral lives in two banks alternating by controller sample (as the kept metrics, see
        # metrics_loop: the anti-windup's "new integral or the old one" would be a masked store)
        e("plain = (nbuf == 1) and not any_noise", 4)
        k = 0
        for ib in (0, 1):
            for first, plain in ((True, True), (True, False), (False, True), (False, False)):
                if first and ib == 1:
                    continue   # the first sample reads bank 0
                e(("if" if k == 0 else "elif") + f" (step == 0) == {first} and plain == {plain} and cb == {ib}:", 4)
                self.controller_loop(first, plain, env, H, nd, 5, ib)
                k += 1
        e("cb = 1 - cb", 4)
        e("pos = old", 4)
        e("cpos = cpos + 1 if cpos + 1 < ncbuf else 0", 4)
        # ---- actuation + plant
        self.plant_loop(3)
        # ---- health + metrics, in two copies: even steps read bank 0 of the "kept" metrics and
        # write bank 1, odd steps the reverse. A store of "this value or the one already there" is
        # turned by LLVM into a masked store (vmaskmovpd), which AMD CPUs execute slowly (the
        # metrics loop then cost as much as the plant); with two banks every store is plain.
        e("t_new = t + dt", 3)
        e("if step % 2 == 0:", 3)
        self.metrics_loop(env, H, 0, 4)
        e("else:", 3)
        self.metrics_loop(env, H, 1, 4)
        e("cur = 1 - cur", 3)
        # ---- recording
        e("if n_rec > 0 and step % rec_every == 0 and k_rec < n_rec:", 3)
        e("for i in range(nl):", 4)
        e("rec[s0 + i, k_rec, 0] = t_new", 5)
        if self.plain_step or self.profile == "step":
            e(f"rec[s0 + i, k_rec, 1] = W[{H['sp']}, i] if t_new - 1e-12 >= W[{H['tstep']}, i] else W[{R('s:y0')}, i]", 5)
        elif self.profile == "table":
            e("rec[s0 + i, k_rec, 1] = interp1(tab_t, tab_v, t_new, prof_hold)", 5)
        else:
            sp_rec = self.sp_expr("t_new", f"W[{H['sp']}, i]", f"W[{H['tstep']}, i]", f"W[{R('s:y0')}, i]")
            e(f"rec[s0 + i, k_rec, 1] = {sp_rec}", 5)
        e(f"rec[s0 + i, k_rec, 2] = W[{R('s:ymeas')}, i]", 5)
        e(f"rec[s0 + i, k_rec, 3] = measure({self.bind('measure', env)})", 5)
        e(f"rec[s0 + i, k_rec, 4] = W[{R('s:u')}, i]", 5)
        for j, key in enumerate(self.signal_rows):
            e(f"rec[s0 + i, k_rec, {5 + j}] = W[{R(key)}, i]", 5)
        if p.outputs:   # the outputs of the recorded (end-of-step) state, with the step's inputs
            outs = [f"_d{k}" for k in range(len(p.states))] + [f"ro_{o}" for o in p.outputs]
            e(f"{', '.join(outs)}{',' if len(outs) == 1 else ''} = rhs({self.bind('rhs', env)})", 5)
            for j, o in enumerate(p.outputs):
                e(f"rec[s0 + i, k_rec, {5 + len(self.signal_rows) + j}] = ro_{o}", 5)
        e("k_rec += 1", 4)
        e("if step % 256 == 255:", 3)
        e("alive = 0.0", 4)
        e("for i in range(WIDTH):", 4)
        e(f"alive += W[{R('s:active')}, i]", 5)
        e("if alive == 0.0:", 4)
        e("break", 5)
        e("if cur == 1:   # the latest kept metrics are in bank 1", 2)
        e("for i in range(WIDTH):", 3)
        for m in KEPT:
            e(f"W[{self.r('s:' + m)}, i] = W[{self.r('k:' + m)}, i]", 4)
        e("for k in range(k_rec, n_rec):", 2)
        e("for i in range(nl):", 3)
        e("for j in range(rec.shape[2]):", 4)
        e("rec[s0 + i, k, j] = math.nan", 5)
        # ---- finish
        e("for i in range(nl):", 2)
        e("o = s0 + i", 3)
        e(f"status = W[{R('s:status')}, i]", 3)
        e("bad = (status == 3.0) | (status == 4.0)", 3)
        O = {name: j for j, name in enumerate(OUT_FIELDS)}
        e(f"out[o, {O['iae']}] = math.inf if bad else W[{R('s:iae')}, i]", 3)
        e(f"out[o, {O['itae']}] = math.inf if bad else W[{R('s:itae')}, i]", 3)
        e(f"out[o, {O['ise']}] = math.inf if bad else W[{R('s:ise')}, i]", 3)
        e(f"out[o, {O['t98']}] = W[{R('s:t98')}, i] if W[{R('s:t98')}, i] >= 0.0 else math.nan", 3)
        e(f"out[o, {O['overshoot']}] = W[{R('s:os')}, i] if W[{R('s:os')}, i] > 0.0 else 0.0", 3)
        e(f"out[o, {O['t_last_over']}] = W[{R('s:tlast')}, i] if W[{R('s:tlast')}, i] >= 0.0 else math.nan", 3)
        e(f"out[o, {O['final_y']}] = measure({self.bind('measure', env)})", 3)
        e(f"out[o, {O['peak_y']}] = W[{R('s:peak')}, i]", 3)
        e(f"out[o, {O['t_peak']}] = W[{R('s:tpeak')}, i]", 3)
        e(f"out[o, {O['t10']}] = W[{R('s:t10')}, i] if W[{R('s:t10')}, i] >= 0.0 else math.nan", 3)
        e(f"out[o, {O['t90']}] = W[{R('s:t90')}, i] if W[{R('s:t90')}, i] >= 0.0 else math.nan", 3)
        e(f"out[o, {O['t_settle']}] = W[{R('s:tset')}, i]", 3)
        e(f"out[o, {O['t_end']}] = W[{R('s:tend')}, i]", 3)
        e(f"out[o, {O['status']}] = status", 3)
        if self.profile != "step":   # step metrics are defined for a step only
            for m in ("t98", "overshoot", "t_last_over", "t10", "t90", "t_settle"):
                e(f"out[o, {O[m]}] = math.nan", 3)
        e(f"out[o, {O['y0']}] = W[{R('s:y0')}, i]", 3)
        e(f"out[o, {O['max_pressure_pa']}] = W[{R('s:pmax')}, i]", 3)
        if self.count_switches:   # harness-only column after OUT_FIELDS (SWITCH_FIELD)
            e(f"out[o, {len(OUT_FIELDS)}] = W[{R('s:swn')}, i]", 3)
        return "\n".join(self.lines) + "\n"

    def lane_init(self, H, ind: int) -> None:
        """Lane ``i``'s start: parameters from ``P[src]``, states and memory, the initial
        measurement and step metrics, the sensor buffer and noise stream (inside a lane loop,
        at indent ``ind``; also used by :mod:`pamtune.sim.stepper`)."""
        p, R, e = self.plant, self.r, self.emit
        b = ind - 3
        for name in self.params:
            e(f"W[{R('p:' + name)}, i] = P[src, {self.col[name]}]", b + 3)
        for s in p.states:
            e(f"W[{R('x:' + s)}, i] = P[src, {self.col['init_' + s]}]", b + 3)
        for s in p.memory:
            e(f"W[{R('m:' + s)}, i] = P[src, {self.col['init_' + s]}]", b + 3)
        env = self.state_env()
        e(f"y0 = measure({self.bind('measure', env)})", b + 3)
        e(f"W[{R('s:y0')}, i] = y0; W[{R('s:ymeas')}, i] = y0; W[{R('s:peak')}, i] = y0", b + 3)
        e(f"stp = abs(W[{H['sp']}, i] - y0)", b + 3)
        e(f"W[{R('s:step')}, i] = stp if stp > 0.0 else 1.0", b + 3)
        e(f"W[{R('s:dir')}, i] = 1.0 if W[{H['sp']}, i] >= y0 else -1.0", b + 3)
        e(f"W[{R('s:dirstep')}, i] = W[{R('s:dir')}, i] / W[{R('s:step')}, i]", b + 3)
        e(f"W[{R('s:active')}, i] = 1.0", b + 3)
        e(f"W[{R('s:iquant')}, i] = 1.0 / W[{H['quant']}, i] if W[{H['quant']}, i] > 0.0 else 0.0", b + 3)
        e(f"W[{R('s:dfilt_a')}, i] = derivative_filter_coefficient(W[{H['tf']}, i], Ts)", b + 3)
        for m in ("t98", "t10", "t90", "tlast"):
            e(f"W[{R('s:' + m)}, i] = -1.0", b + 3)
        e(f"W[{R('s:os')}, i] = -1e300", b + 3)
        e("for j in range(nbuf):", b + 3)
        e("buf[j, i] = y0", b + 4)
        e("Rng[i] = seeds[src]", b + 3)
        e(f"if W[{H['noise']}, i] > 0.0:", b + 3)
        e("any_noise = True", b + 4)

    def plant_loop(self, ind: int) -> None:
        """The actuation + plant lane loop of one step (``for i ...`` at indent ``ind``; also used
        by :mod:`pamtune.sim.stepper`)."""
        p, R, e = self.plant, self.r, self.emit
        b = ind - 3
        e("for i in range(WIDTH):", b + 3)
        e(f"u = W[{R('s:u')}, i]", b + 4)
        loc = {"u": "u"}
        for s in p.memory:
            e(f"mo_{s} = W[{R('m:' + s)}, i]", b + 4)
        if p.actuate is not None:
            aenv = dict(loc)
            aenv.update({s: f"mo_{s}" for s in p.memory})
            aenv.update({s: f"x_{s}" for s in p.states})
            for s in p.states:
                e(f"x_{s} = W[{R('x:' + s)}, i]", b + 4)
            outs = [f"mn_{s}" for s in p.memory] + [f"in_{s}" for s in p.inputs]
            e(f"{', '.join(outs)}{',' if len(outs) == 1 else ''} = actuate({self.bind('actuate', aenv)})", b + 4)
            for s in p.memory:
                e(f"W[{R('m:' + s)}, i] = mn_{s}", b + 4)
        else:
            for s in p.states:
                e(f"x_{s} = W[{R('x:' + s)}, i]", b + 4)
        renv = dict(loc)
        renv.update({s: f"mn_{s}" if p.actuate is not None else f"mo_{s}" for s in p.memory})
        renv.update({s: f"in_{s}" for s in p.inputs})

        def call(stage: str, xs: Mapping[str, str]) -> list[str]:
            env2 = dict(renv)
            env2.update(xs)
            ds = [f"{stage}_{s}" for s in p.states]
            os_ = [f"o_{o}" if stage == "k1" else "_" for o in p.outputs]
            lhs = ", ".join(ds + os_)
            e(f"{lhs}{',' if len(ds + os_) == 1 else ''} = rhs({self.bind('rhs', env2)})", b + 4)
            return ds

        x0 = {s: f"x_{s}" for s in p.states}
        if self.method == "rk4":
            call("k1", x0)
            call("k2", {s: f"(x_{s} + 0.5 * dt * k1_{s})" for s in p.states})
            call("k3", {s: f"(x_{s} + 0.5 * dt * k2_{s})" for s in p.states})
            call("k4", {s: f"(x_{s} + dt * k3_{s})" for s in p.states})
            for s in p.states:
                e(f"x_{s} = x_{s} + dt / 6.0 * (k1_{s} + 2.0 * k2_{s} + 2.0 * k3_{s} + k4_{s})", b + 4)
        else:
            call("k1", x0)
            vel = set(p.kinematics.values())
            for s in p.states:   # velocities (and plain states) first ...
                if s not in p.kinematics:
                    e(f"x_{s} = x_{s} + k1_{s} * dt", b + 4)
            for s, v in p.kinematics.items():   # ... then positions with the new velocity
                e(f"x_{s} = x_{s} + x_{v} * dt", b + 4)
            del vel
        for s in p.states:
            e(f"W[{R('x:' + s)}, i] = x_{s}", b + 4)
        for s in p.inputs:
            e(f"W[{R('i:' + s)}, i] = in_{s}", b + 4)
        if p.peak is not None:
            e(f"W[{R('o:' + p.peak[0])}, i] = o_{p.peak[0]}", b + 4)

    def metrics_loop(self, env, H, src: int, ind: int) -> None:
        """One copy of the health + metrics lane loop, reading bank ``src`` of the kept metrics and
        writing bank ``1 - src`` (see :meth:`source`)."""
        e = self.emit
        R = self.r
        p = self.plant
        dst = 1 - src
        b = ind - 3

        def K(name: str, bank: int) -> int:
            return self.r(("s:" if bank == 0 else "k:") + name)

        e("for i in range(WIDTH):", b + 3)
        e(f"active = W[{R('s:active')}, i] > 0.5", b + 4)
        fin = " & ".join(f"(abs(W[{R('x:' + s)}, i]) < math.inf)" for s in p.states) or "True"
        e(f"finite = {fin}", b + 4)
        if p.valid is not None:
            e(f"inside = valid({self.bind('valid', env)})", b + 4)
        else:
            e("inside = True", b + 4)
        e("ok = active & finite & inside", b + 4)
        e(f"status = W[{K('status', src)}, i]", b + 4)
        e("status = 3.0 if (active & (not finite)) else status", b + 4)
        e("status = 4.0 if (active & finite & (not inside)) else status", b + 4)
        e(f"tend = W[{K('tend', src)}, i]", b + 4)
        e(f"W[{K('tend', dst)}, i] = t_new if ok else tend", b + 4)
        e(f"y0 = W[{R('s:y0')}, i]; spf = W[{H['sp']}, i]; tst = W[{H['tstep']}, i]", b + 4)
        e("sp = " + self.sp_expr("t", "spf", "tst", "y0"), b + 4)
        e(f"y = measure({self.bind('measure', env)})", b + 4)
        e("err = sp - y", b + 4)
        e("aerr = abs(err)", b + 4)
        e(f"iae0 = W[{K('iae', src)}, i]; itae0 = W[{K('itae', src)}, i]; ise0 = W[{K('ise', src)}, i]", b + 4)
        e("iae = iae0 + aerr * dt", b + 4)
        e("itae = itae0 + t_new * aerr * dt", b + 4)
        e("ise = ise0 + err * err * dt", b + 4)
        e(f"W[{K('iae', dst)}, i] = iae if ok else iae0", b + 4)
        e(f"W[{K('itae', dst)}, i] = itae if ok else itae0", b + 4)
        e(f"W[{K('ise', dst)}, i] = ise if ok else ise0", b + 4)
        if p.peak is not None:
            e(f"pk = W[{R('o:' + p.peak[0])}, i]; pm = W[{K('pmax', src)}, i]", b + 4)
            e(f"W[{K('pmax', dst)}, i] = pk if (ok & (pk > pm)) else pm", b + 4)
        e("stepped = ok & (t_new >= tst)", b + 4)
        e("tr = t_new - tst", b + 4)
        e(f"direction = W[{R('s:dir')}, i]; stp = W[{R('s:step')}, i]", b + 4)
        e(f"prog = (y - y0) * W[{R('s:dirstep')}, i]", b + 4)
        for m, lev in (("t10", 0.1), ("t90", 0.9), ("t98", 0.98)):
            e(f"tm = W[{K(m, src)}, i]", b + 4)
            e(f"W[{K(m, dst)}, i] = tr if (stepped & (prog >= {lev}) & (tm < 0.0)) else tm", b + 4)
        e("over = direction * (y - spf)", b + 4)
        e(f"osv = W[{K('os', src)}, i]", b + 4)
        e(f"W[{K('os', dst)}, i] = over if (stepped & (over > osv)) else osv", b + 4)
        e(f"peak = W[{K('peak', src)}, i]; tpk = W[{K('tpeak', src)}, i]", b + 4)
        e("higher = stepped & (direction * (y - peak) > 0.0)", b + 4)
        e(f"W[{K('peak', dst)}, i] = y if higher else peak", b + 4)
        e(f"W[{K('tpeak', dst)}, i] = tr if higher else tpk", b + 4)
        e(f"tsv = W[{K('tset', src)}, i]", b + 4)
        e(f"W[{K('tset', dst)}, i] = tr if (stepped & (abs(y - spf) > 0.02 * stp)) else tsv", b + 4)
        e("crossed = stepped & (over > 0.0)", b + 4)
        e(f"tl = W[{K('tlast', src)}, i]", b + 4)
        e(f"W[{K('tlast', dst)}, i] = tr if crossed else tl", b + 4)
        e("status = 1.0 if (crossed & stop_cross) else status", b + 4)
        e("val = iae if cap_metric == 0 else (itae if cap_metric == 1 else ise)", b + 4)
        e(f"capv = W[{R('p:cap')}, i]", b + 4)
        e("status = 2.0 if (ok & (cap_metric >= 0) & (val > capv)) else status", b + 4)
        e(f"W[{K('status', dst)}, i] = status", b + 4)
        if self.count_switches:
            self.switch_count(b + 4)
        e(f"W[{R('s:active')}, i] = 1.0 if (ok & (status == 0.0)) else 0.0", b + 4)

    @property
    def pressure(self) -> str | None:
        """The output fed to a policy as its pressure feature (None: no pressure feature)."""
        from ..control.policy import pressure_output
        return pressure_output(self.plant)

    @property
    def n_weights(self) -> int:
        from ..control.policy import MLPSpec
        _, n_in, h1, h2 = self.law
        return MLPSpec(n_in=n_in, hidden=(h1, h2)).n_weights

    @property
    def plain_step(self) -> bool:
        return self.profile == "step" and self.replay == "none"

    def sp_expr(self, tv: str, spf: str, tst: str, y0: str) -> str:
        """The set-point at time ``tv`` of this lane: an expression without per-lane branches
        (selects and min/max) specialised at compile time on the profile."""
        k = self.profile
        if k == "step":
            return f"{spf} if {tv} >= {tst} else {y0}"
        if k == "staircase":
            return (f"{y0} + ({spf} - {y0}) * (min(max(math.floor(({tv} - {tst}) * prof_idwell) + 1.0, 0.0), prof_n)"
                    f" * prof_in)")
        if k == "ramp":
            return f"{y0} + ({spf} - {y0}) * min(max(({tv} - {tst}) * prof_iramp, 0.0), 1.0)"
        if k == "sine":
            return f"({spf} + prof_a * math.sin(prof_w * ({tv} - {tst}))) if {tv} >= {tst} else {y0}"
        if k == "table":
            return "sp_tab"
        raise ConfigError("scenario.profile", k, "step, staircase, ramp, sine or table")

    def controller_loop(self, first: bool, plain: bool, env, H, nd: int, ind: int, ib: int = 0) -> None:
        """One copy of the controller lane loop (``first``, ``plain`` and the integral's bank ``ib``
        are compile-time)."""
        e = self.emit
        R = self.r
        IR = R("s:integ" if ib == 0 else "k:integ")
        IW = R("k:integ" if ib == 0 else "s:integ")
        b = ind - 4
        e("for i in range(WIDTH):", b + 4)
        e(f"y0 = W[{R('s:y0')}, i]", b + 5)
        e(f"spf = W[{H['sp']}, i]", b + 5)
        e("sp = " + self.sp_expr("t", "spf", f"W[{H['tstep']}, i]", "y0"), b + 5)
        if plain:
            e(f"y = measure({self.bind('measure', env)})", b + 5)
        else:
            e(f"buf[pos, i] = measure({self.bind('measure', env)})", b + 5)
            e("y = buf[old, i] + noise[i]", b + 5)
        e(f"quant = W[{H['quant']}, i]", b + 5)
        e(f"yq = quant * math.floor(y * W[{R('s:iquant')}, i] + 0.5)", b + 5)
        e("y = yq if quant > 0.0 else y", b + 5)
        e("e = sp - y", b + 5)
        e(f"ep = W[{H['b']}, i] * sp - y", b + 5)   # set-point weighting (b = 1: ep = e)
        if self.law[0] == "mlp":   # pamtune.control.policy: features, then the MLP of this lane's weights
            _, n_in, h1, h2 = self.law
            pk = self.pressure
            press = "0.0"
            if pk is not None:   # the measured pressure now: the plant's output at the current state
                outs = [f"_pd{k}" for k in range(len(self.plant.states))] + [f"po_{o}" for o in self.plant.outputs]
                e(f"{', '.join(outs)} = rhs({self.bind('rhs', env)})", b + 5)
                press = f"po_{pk}"
            e(f"x0, x1, x2, x3, x4, integ, dnew = policy_features(e, y, W[{R('s:eprev')}, i], W[{R('s:yprev')}, i], "
              f"W[{IR}, i], W[{R('s:dprev')}, i], sp, {press}, Ts, inv_Ts, W[{R('s:dfilt_a')}, i], {first}, "
              f"{self.dmeas}, pys, pts, pps, pic)", b + 5)
            e(f"u = mlp_forward(pol, int(W[{R('p:pidx')}, i]) * {self.n_weights}, x0, x1, x2, x3, x4, {n_in}, {h1}, "
              f"{h2}, pul, hb)", b + 5)
        else:
            e(f"u, integ, dnew = pid_update_r(e, ep, y, W[{R('s:eprev')}, i], W[{R('s:yprev')}, i], W[{IR}, i], "
              f"W[{R('s:dprev')}, i], Ts, inv_Ts, W[{R('s:dfilt_a')}, i], W[{H['kp']}, i], W[{H['ki']}, i], "
              f"W[{H['kd']}, i], W[{H['ulim']}, i], {self.aw}, {self.dmeas}, {first}, {self.corr})", b + 5)
        if self.replay == "command":   # open loop: the recorded command replaces the PID's output
            e("u = rep_v", b + 5)
        e(f"W[{R('s:dprev')}, i] = dnew", b + 5)
        e(f"W[{IW}, i] = integ; W[{R('s:eprev')}, i] = e; W[{R('s:yprev')}, i] = y", b + 5)
        e(f"W[{R('s:ymeas')}, i] = y; W[{R('s:u')}, i] = u", b + 5)
        if nd:
            e("cbuf[cpos, i] = u", b + 5)
            for j in range(nd):
                e(f"back = cpos - int(W[{R(f'p:udelay_{j}')}, i])", b + 5)
                e("back = back + ncbuf if back < 0 else back", b + 5)
                e(f"W[{R(f's:ud{j}')}, i] = cbuf[back, i]", b + 5)

    def switch_count(self, ind: int) -> None:
        """Count switches while the lane is active (metrics loop). PWM valve plants: each change of a
        valve's energised state (PWM on-phase with the duty on that valve's side), once per step --
        the rule of :mod:`pamtune.sim.stepper`'s ``valve_switches``; other plants: each reversal of
        the command ``u`` by more than :data:`REVERSAL_BAND` of ``controller.output_limit`` from its
        last extreme."""
        from ..models.pwm import DUTY_EPS

        e, R = self.emit, self.r
        e(f"swn = W[{R('s:swn')}, i]", ind)
        if self.valves:
            e(f"uc = W[{R('s:u')}, i]", ind)
            for v, side in self.valves:
                e(f"st = 1.0 if ((W[{R('m:' + v)}, i] > 0.5) & ({side} * uc > {DUTY_EPS!r})) else 0.0", ind)
                e(f"swn = swn + abs(st - W[{R('s:sw_' + v)}, i])", ind)
                e(f"W[{R('s:sw_' + v)}, i] = st", ind)
        else:
            e(f"uc = W[{R('s:u')}, i]; ext = W[{R('s:swext')}, i]; dr = W[{R('s:swdir')}, i]", ind)
            e(f"band = {REVERSAL_BAND!r} * W[{R('p:' + self.harness['ulim'])}, i]", ind)
            e("ext = max(ext, uc) if dr > 0.0 else (min(ext, uc) if dr < 0.0 else ext)", ind)
            e("up = uc > ext + band", ind)
            e("dn = uc < ext - band", ind)
            e("swn = swn + (1.0 if ((up & (dr < 0.0)) | (dn & (dr > 0.0))) else 0.0)", ind)
            e(f"W[{R('s:swdir')}, i] = 1.0 if up else (-1.0 if dn else dr)", ind)
            e(f"W[{R('s:swext')}, i] = uc if (up | dn) else ext", ind)
        e(f"W[{R('s:swn')}, i] = swn if ok else W[{R('s:swn')}, i]", ind)

    @property
    def signal_rows(self) -> list[str]:
        p = self.plant
        return [f"x:{s}" for s in p.states] + [f"m:{s}" for s in p.memory]


def command_reversals(u: Any, band: float) -> int:
    """The reversals of a command sequence ``u`` by more than ``band`` from its last extreme: the
    rule ``count_switches`` compiles for plants without PWM valves (``band = REVERSAL_BAND *
    controller.output_limit``), in plain Python for sequences from elsewhere (MPC, a bench)."""
    ext, d, n = 0.0, 0, 0
    for v in np.asarray(u, dtype=float):
        ext = max(ext, v) if d > 0 else (min(ext, v) if d < 0 else ext)
        if v > ext + band:
            n += d < 0
            d, ext = 1, v
        elif v < ext - band:
            n += d > 0
            d, ext = -1, v
    return int(n)


def touched_rows(plant) -> int:
    """Rows of the work matrix the lane loops touch per step (for the L1 budget)."""
    g = _Gen(plant, 8, "euler", {k: 0 for k in _switch_idents(plant)}, True, False, 0)
    return len(g.rows)


def choose_width(plant) -> int:
    """The widest block (8-64 lanes) whose touched rows fit :data:`L1_BUDGET`."""
    rows = touched_rows(plant)
    best = WIDTHS[0]
    for w in WIDTHS:
        if rows * 8 * w <= L1_BUDGET:
            best = w
    return best


def _switch_idents(plant) -> dict[str, Mapping[str, int]]:
    from ..plants.protocol import ident
    return {ident(k): v for k, v in plant.switches.items()}


# ---------------------------------------------------------------------------------------------------
# compiling
def cache_dir() -> Path:
    """Where generated sources and their compiled code live: ``$PAMTUNE_CACHE_DIR`` or
    ``~/.cache/pamtune/harness``."""
    d = os.environ.get("PAMTUNE_CACHE_DIR", "").strip()
    p = Path(d) if d else Path.home() / ".cache" / "pamtune" / "harness"
    p.mkdir(parents=True, exist_ok=True)
    return p


#: Files of pamtune compiled into every harness (with the plant's own source files).
HARNESS_SOURCES = ("models/*.py", "control/pid.py", "params/spec.py", "sim/kernel.py", "sim/harness.py",
                   "plants/protocol.py")


def _library_digest(plant_files=()) -> str:
    """:func:`pamtune.sim.cache.kernel_digest` (file contents, Python/NumPy/numba/llvmlite
    versions, the CPU and its features) over the harness's sources and the plant's files."""
    from .cache import kernel_digest, source_files

    return kernel_digest(source_files(HARNESS_SOURCES) + list(plant_files))


def resolve_switches(plant, method: str, switches: Mapping[str, str] | None) -> dict[str, int]:
    """Check ``method`` and turn the plant's chosen switch values into the integer constants the
    generated code is compiled with (``{identifier: code}``; unset switches take their field's default).

    Raises
    ------
    ConfigError
        An unknown method, or a switch value outside its field's choices.
    """
    from ..plants.protocol import ident

    if method not in ("euler", "rk4"):
        raise ConfigError("simulation.method", method, "'euler' or 'rk4'")
    chosen: dict[str, int] = {}
    for key, table in plant.switches.items():
        val = (switches or {}).get(key, plant.field_by_key[key].default)
        if val not in table:
            raise ConfigError(key, val, "one of " + ", ".join(table))
        chosen[ident(key)] = int(table[val])
    return chosen


def import_generated(kind: str, plant, src: str, extra_files: Sequence[Path] = (),
                     env: Mapping[str, Any] | None = None) -> tuple[Any, Path]:
    """Write a generated source to the cache once and import it as a module.

    Parameters
    ----------
    kind : str
        What it is (``"harness"``, ``"stepper"``, ``"cuda"``): the file's and module's prefix.
    plant : Plant
        The plant it was generated for (its name and source files enter the file name's digest).
    src : str
        The generated text.
    extra_files : sequence of Path
        Further files whose contents the compiled code depends on (the generator itself, a policy).
    env : mapping, optional
        Names bound in the module before it runs (the plant's functions, the controller's).

    Returns
    -------
    module, Path
        The imported module and the file it was loaded from, named
        ``<kind>_<plant>_<digest>.py`` with the digest of the text and of every compiled source
        (:func:`_library_digest`), written atomically so concurrent processes never read half a file.
    """
    h = hashlib.sha256(src.encode())
    h.update(_library_digest(list(plant.source_files()) + list(extra_files)).encode())
    digest = h.hexdigest()[:24]
    safe = "".join(c if c.isalnum() else "_" for c in plant.name)
    path = cache_dir() / f"{kind}_{safe}_{digest}.py"
    if not path.exists():
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(src)
        os.replace(tmp, path)
    modname = f"_pamtune_{kind}_{safe}_{digest}"
    spec = importlib.util.spec_from_file_location(modname, path)
    mod = importlib.util.module_from_spec(spec)
    mod.__dict__.update(env or {})
    spec.loader.exec_module(mod)
    sys.modules[modname] = mod
    return mod, path


@dataclass
class Compiled:
    """One compiled configuration: the numba dispatcher and what it was generated from."""

    key: tuple
    width: int
    source: str
    path: Path
    fn: Any
    columns: list[str]
    signals: list[str]
    scenario: tuple = ("step", "none")
    #: ("pid",) or ("mlp", n_in, H1, H2)
    law: tuple = ("pid",)
    #: columns of ``out`` (OUT_FIELDS, then SWITCH_FIELD when switches are counted)
    n_out: int = len(OUT_FIELDS)


_COMPILED: dict[tuple, Compiled] = {}
_LOCK = threading.Lock()


def _normal(R, i, std):  # pragma: no cover - compiled
    """A Gaussian sample (Box-Muller on lane i's splitmix64 stream), as the classic kernel's noise."""
    r, u1 = splitmix(R[i])
    r, u2 = splitmix(r)
    R[i] = r
    return std * math.sqrt(-2.0 * math.log(u1)) * math.cos(6.283185307179586 * u2)


def _interp1(xs, ys, x, hold):  # pragma: no cover - compiled
    """``ys`` at ``x`` (linear between the rows of a table, or the last row at or before ``x`` when
    ``hold``; the end values outside it), by bisection: batch-wide, once per step."""
    m = xs.shape[0]
    if x <= xs[0]:
        return ys[0]
    if x >= xs[m - 1]:
        return ys[m - 1]
    lo = 0
    hi = m - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xs[mid] <= x:
            lo = mid
        else:
            hi = mid
    if hold:
        return ys[lo]
    w = (x - xs[lo]) / (xs[hi] - xs[lo]) if xs[hi] > xs[lo] else 1.0
    return ys[lo] + w * (ys[hi] - ys[lo])


def compile_plant(plant, *, method: str = "euler", switches: Mapping[str, str] | None = None,
                  anti_windup: bool = True, d_on_meas: bool = False, correction: int = 0,
                  width: int | None = None, progress: bool = True, scenario: Any = None, law: Any = "pid",
                  count_switches: bool = False) -> Compiled:
    """Generate, compile (or load from the on-disk cache) the harness of ``plant``.

    Parameters
    ----------
    plant : Plant
    method : {"euler", "rk4"}
    switches : mapping, optional
        Batch-wide text fields (``section.name`` -> choice) of ``plant.switches``.
    anti_windup, d_on_meas, correction
        PID options (see :func:`pamtune.control.pid.pid_update`).
    width : int, optional
        Lanes per block (default :func:`choose_width`).
    progress : bool
        Print a line on stderr while compiling (not when loading from the cache).
    scenario : Scenario or (profile, replay), optional
        The scenario's compile-time part (:mod:`pamtune.sim.scenario`); default today's step.
        A non-step scenario's function takes its arrays (:meth:`Scenario.arrays`) after ``rec``.
    law : "pid" or MLPSpec
        The controller law: the PID (default), or an MLP policy of this shape
        (:class:`pamtune.control.policy.MLPSpec`; only ``n_in`` and ``hidden`` are compiled in).
        An MLP function takes, last, the policy matrix flattened (``(n_policies * n_weights,)``)
        and the spec's :meth:`~pamtune.control.policy.MLPSpec.scales`; column ``pidx`` of ``P``
        is each instance's row of the matrix.
    count_switches : bool
        Add the column :data:`SWITCH_FIELD` after :data:`OUT_FIELDS` to ``out`` (valve switches
        or command reversals, see ``_Gen.switch_count``). Off: the code of before, exactly.
    """
    import numba
    from numba.extending import register_jitable

    from ..control.pid import derivative_filter_coefficient, pid_update, pid_update_r
    from ..control.policy import mlp_forward, policy_features

    chosen = resolve_switches(plant, method, switches)
    width = int(width or choose_width(plant))
    skind = ("step", "none") if scenario is None else tuple(getattr(scenario, "kind", scenario))
    if isinstance(law, str) and law == "pid":
        lkey: tuple = ("pid",)
    elif hasattr(law, "n_in") and hasattr(law, "hidden"):
        from ..control.policy import pressure_output
        if law.n_in != (5 if pressure_output(plant) else 4):
            raise ConfigError("policy.n_in", law.n_in, f"{5 if pressure_output(plant) else 4} for plant {plant.name!r} "
                              "(the pressure feature exactly where the plant measures a pressure)")
        lkey = ("mlp", int(law.n_in), int(law.hidden[0]), int(law.hidden[1]))
    else:
        raise ConfigError("controller.law", law, "'pid' or an MLP policy spec (pamtune.control.policy.MLPSpec)")
    key = (id(plant), width, method, tuple(sorted(chosen.items())), bool(anti_windup), bool(d_on_meas), int(correction))
    if skind != ("step", "none"):
        key = key + (skind,)
    if lkey != ("pid",) or count_switches:
        key = key + (lkey, bool(count_switches))
    with _LOCK:
        if key in _COMPILED:
            return _COMPILED[key]
        g = _Gen(plant, width, method, chosen, bool(anti_windup), bool(d_on_meas), int(correction), skind, lkey,
                 bool(count_switches))
        g.col = {name: j for j, name in enumerate(g.params)}
        init_names = [f"init_{s}" for s in (*plant.states, *plant.memory)]
        for j, nm in enumerate(init_names):
            g.col[nm] = len(g.params) + j
        columns = list(g.params) + init_names
        body = g.source()
        header = ["# generated by pamtune.sim.harness - do not edit", "import math", "import numpy as np",
                  f"WIDTH = {width}", f"NROWS = {len(g.rows)}", ""]
        src = "\n".join(header) + body
        mod, path = import_generated(
            "harness", plant, src, [_policy_file()] if lkey[0] == "mlp" else [],
            dict(rhs=plant.rhs, actuate=plant.actuate, measure=plant.measure, valid=plant.valid,
                 pid_update=pid_update, pid_update_r=pid_update_r,
                 derivative_filter_coefficient=derivative_filter_coefficient, normal=register_jitable(_normal),
                 mlp_forward=mlp_forward, policy_features=policy_features, interp1=register_jitable(_interp1)))
        cache = os.environ.get("PAMTUNE_NO_CACHE", "") == ""
        fn = numba.njit(nogil=True, cache=cache, fastmath=_FASTMATH, error_model="numpy")(mod.run)
        signals = BASE_SIGNALS + list(plant.states) + list(plant.memory) + list(plant.outputs)
        c = Compiled(key, width, src, path, fn, columns, signals, skind, lkey, len(OUT_FIELDS) + int(bool(count_switches)))
        # compile now (or load the cached machine code), with a message when it is a real compile
        P = np.zeros((1, len(columns)))
        opts = np.zeros(len(OPT_NAMES), dtype=np.int64)
        opts[1] = opts[2] = opts[3] = opts[7] = 1
        cached = _is_cached(fn)
        if progress and not cached:
            print(f"pamtune: compiling the {plant.name} harness ({method}, width {width}; once per machine, "
                  f"~10-60 s) ...", file=sys.stderr, flush=True)
        extra = () if skind == ("step", "none") else (np.zeros(8), np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1))
        if lkey[0] == "mlp":
            extra = extra + (np.zeros(g.n_weights), np.ones(5))
        import warnings

        with warnings.catch_warnings():
            # numba's internal "pedantic" SSA check warns about the inlined plant functions'
            # variables (NumbaIRAssumptionWarning, "please report"); the compiled code is tested
            # against the reference backend, and a user should not see numba's internal notes
            warnings.simplefilter("ignore", numba.core.errors.NumbaIRAssumptionWarning)
            fn(P, opts, 1e-4, np.zeros(1, np.uint64), np.zeros((1, len(OUT_FIELDS) + int(bool(count_switches)))),
               np.zeros((1, 1, len(signals))), *extra)
        _COMPILED[key] = c
        return c


def _policy_file() -> Path:
    """The policy module's file (compiled into an MLP harness: part of its cache key)."""
    from ..control import policy
    return Path(policy.__file__).resolve()


def _is_cached(fn) -> bool:
    try:
        return Path(fn._cache._cache_file._index_path).exists()
    except AttributeError:  # pragma: no cover - numba internals changed, or no cache
        return False


# ---------------------------------------------------------------------------------------------------
# running
def options(params: Mapping[str, Any], *, n_delays: int = 0, max_delay_samples: int = 0, record_every: int = 0,
            stop_on_cross: bool = False, cap_metric: str | None = None, duration_s: float | None = None,
            dt_s: float | None = None) -> tuple[np.ndarray, float, int]:
    """Batch-wide integer options, the step ``dt`` and the controller decimation."""
    from .pack import timing

    dt, n_steps, ctrl_every, delay = timing(params, duration_s=duration_s, dt_s=dt_s)
    caps = {None: -1, "iae": 0, "itae": 1, "ise": 2}
    if cap_metric not in caps:
        raise ConfigError("cap_metric", cap_metric, "one of iae, itae, ise")
    n_rec = 0 if record_every <= 0 else (n_steps + record_every - 1) // record_every
    opts = np.zeros(len(OPT_NAMES), dtype=np.int64)
    opts[:] = [n_steps, ctrl_every, delay + 1, max(record_every, 1), n_rec, bool(stop_on_cross), caps[cap_metric],
               max_delay_samples + 1]
    return opts, dt, ctrl_every


def default_threads() -> int:
    from .backends import default_threads as dt
    return dt()


_POOL: Any = None


def _pool(threads: int):
    global _POOL
    from concurrent.futures import ThreadPoolExecutor

    if _POOL is None or _POOL._max_workers < threads:
        _POOL = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="pamtune-harness")
    return _POOL


def run_compiled(c: Compiled, P: np.ndarray, opts: np.ndarray, dt: float, seeds: np.ndarray, out: np.ndarray,
                 rec: np.ndarray, threads: int | None = None, extra: tuple = ()) -> None:
    """Run a packed batch on ``threads`` threads, one contiguous slice of whole blocks each
    (``extra``: a non-step scenario's batch-wide arrays, :meth:`pamtune.sim.scenario.Scenario.arrays`)."""
    n = P.shape[0]
    if n == 0:
        return
    nt = default_threads() if threads is None else max(1, int(threads))
    nblocks = -(-n // c.width)
    nt = max(1, min(nt, nblocks))
    per = -(-nblocks // nt) * c.width
    slices = [(s, min(s + per, n)) for s in range(0, n, per)]

    def work(se):
        s, e = se
        c.fn(P[s:e], opts, dt, seeds[s:e], out[s:e], rec[s:e], *extra)

    if len(slices) == 1:
        work(slices[0])
    else:
        list(_pool(len(slices)).map(work, slices))


__all__ = ["compile_plant", "run_compiled", "lane_values", "options", "choose_width", "OUT_FIELDS",
           "STATUS_NAMES", "BASE_SIGNALS", "cache_dir", "Compiled"]


def compiled_asm(c: Compiled) -> str:
    """Assembly of the compiled block function. numba cannot show cached code, so a cached
    dispatcher is compiled again without the cache (one compile)."""
    import warnings

    import numba

    fn = c.fn
    loaded = any(fn.stats.cache_hits.values()) if hasattr(fn, "stats") else True
    if loaded:   # machine code loaded from the cache cannot be inspected: compile it again
        fn = numba.njit(nogil=True, cache=False, fastmath=_FASTMATH, error_model="numpy")(c.fn.py_func)
        for sig in c.fn.signatures:
            fn.compile(sig)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return "\n".join(fn.inspect_asm().values())


def vector_report(c: Compiled) -> dict[str, int]:
    """Count arithmetic instructions in the compiled machine code (numba's ``inspect_asm``):
    packed double on ymm/zmm registers (vectorised lanes: 4 or 8 per instruction) vs scalar
    double (``...sd``). The harness's lane loops are vectorised when the packed count is large."""
    import re

    asm = compiled_asm(c)
    ops = r"(?:add|sub|mul|div|sqrt|max|min|fmadd\d*|fmsub\d*|fnmadd\d*|fnmsub\d*|blendv|cmp)"
    packed_y = len(re.findall(rf"\bv{ops}pd\s+[^\n]*%ymm", asm))
    packed_z = len(re.findall(rf"\bv{ops}pd\s+[^\n]*%zmm", asm))
    scalar = len(re.findall(rf"\bv{ops}sd\s", asm))
    return {"packed_ymm": packed_y, "packed_zmm": packed_z, "scalar": scalar,
            "vdivpd": len(re.findall(r"\bvdivpd\s+[^\n]*%[yz]mm", asm)),
            "vsqrtpd": len(re.findall(r"\bvsqrtpd\s+[^\n]*%[yz]mm", asm)),
            "vmaskmov": len(re.findall(r"\bvmaskmovpd\b|\bvpmaskmovq\b", asm))}
