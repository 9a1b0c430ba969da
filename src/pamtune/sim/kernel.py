"""The closed-loop step of the whole system, written once, run by every backend.

The system (muscle + valves + PWM + load + PID + sensor) is advanced for a *block* of
independent instances ("lanes") at a time: :func:`lane_controller` (sensor sample and PID, at the
controller's rate) and :func:`lane_plant` (PWM, valve opening, one integration step, health
checks and the online objectives) each update one lane ``i`` of the state matrix ``S``. They are
plain Python over scalars calling the physics of :mod:`pamtune.models` and
:func:`pamtune.control.pid.pid_update`, so

* the ``numba`` backend compiles the block functions (:data:`RUN_BLOCK`, built by
  :func:`make_run_block`) with all of them inlined, the lane loop
  innermost so that consecutive independent lanes overlap in the CPU's pipelines;
* the ``reference`` backend runs exactly the same functions in the Python interpreter;
* a GPU backend could compile the same lane functions with ``numba.cuda`` (one thread per lane).

Layouts
-------
``P`` : ``(n, N_PARAMS)`` per-instance parameters, columns in
:data:`pamtune.params.spec.KERNEL_FIELDS` order followed by :data:`DERIVED` (see
:func:`pamtune.sim.pack.pack`).
``W`` : ``(N_ROWS, BLOCK)`` work matrix of a block: the parameters transposed (rows ``I_*``), then
the lane states (rows ``S_*``). ``R`` : ``(BLOCK,)`` uint64 noise-generator states.
``buf`` : ``(delay + 1, B)`` sensor dead-time ring buffer.
``opts`` : batch-wide integer options ``OPT_*``.
``out`` : ``(B, len(OUT_FIELDS))``; ``rec`` : ``(B, n_record, N_SIGNALS)``.
"""
from __future__ import annotations

import math

import numpy as np

from ..control.pid import derivative_filter_coefficient, pid_update_r
from ..models._jit import physics, physics_inline
from ..models.gas import pressure_rt
from ..models.geometry import volume_k
from ..models.loads import acceleration_r, muscle_length
from ..models.muscle import tension_k
from ..models.pwm import pwm_step_r, valve_filter, valve_opening_step
from ..models.valves import flow_r
from ..params.spec import KERNEL_INDEX

# ---- per-lane parameter rows (kernel fields, then derived ones) --------------------------------
_K = KERNEL_INDEX
I_L_REST = _K["muscle.rest_length_m"]
I_L_INIT = _K["muscle.initial_length_m"]
I_THREAD = _K["muscle.thread_length_m"]
I_TURNS = _K["muscle.turns"]
I_KB = _K["muscle.braid_stiffness_n_per_m"]
I_C = _K["muscle.damping_n_s_per_m"]
I_T = _K["gas.temperature_k"]
I_R = _K["gas.gas_constant_j_per_kg_k"]
I_PATM = _K["gas.atmospheric_pressure_pa"]
I_PSUP = _K["supply.gauge_pressure_pa"]
I_VC = _K["valve.sonic_conductance_m3_per_s_pa"]
I_VB = _K["valve.critical_pressure_ratio"]
I_VTAU = _K["valve.switching_time_s"]
I_EMAX = _K["valve.empirical_m_max_kg_per_s"]
I_ES = _K["valve.empirical_s"]
I_EF = _K["valve.empirical_f"]
I_FPWM = _K["pwm.frequency_hz"]
I_KP = _K["controller.kp"]
I_KI = _K["controller.ki"]
I_KD = _K["controller.kd"]
I_TF = _K["controller.derivative_filter_s"]
I_SPW = _K["controller.setpoint_weight"]
I_ULIM = _K["controller.output_limit"]
I_SP = _K["scenario.setpoint"]
I_TSTEP = _K["scenario.step_time_s"]
I_NOISE = _K["sensor.noise_std"]
I_QUANT = _K["sensor.quantisation"]
_N = len(KERNEL_INDEX)
#: Derived per-lane rows appended after the kernel fields (see :func:`pamtune.sim.pack.derive`);
#: ``pwm_on0`` is the PWM start phase (1.0 = on-phase first, ``pwm.start_phase``); then the
#: per-instance constants of the step (:data:`CONSTANTS`), so that no step divides by a
#: per-instance constant or takes its square root.
CONSTANTS = ["k_n", "rt", "inv_M", "valve_gain", "valve_inv_1mb", "valve_exponent", "p_supply", "inv_p_supply",
             "inv_patm", "inv_dp_ref"]
DERIVED = ["M", "r", "k", "q_s", "c_q", "g", "q_ref", "scale", "q0", "m0", "cap", "pwm_on0"] + CONSTANTS
(I_M, I_RQ, I_KQ, I_QS, I_CQ, I_G, I_QREF, I_SCALE, I_Q0, I_M0, I_CAP, I_PWM0, I_KN, I_RT, I_INVM, I_VGAIN, I_VINV1MB,
 I_VEXP, I_PSA, I_INVPSA, I_INVPATM, I_INVDPREF) = range(_N, _N + len(DERIVED))
N_PARAMS = _N + len(DERIVED)

# ---- batch-wide options ------------------------------------------------------------------------
OPT_NAMES = ["n_steps", "ctrl_every", "delay_samples", "record_every", "n_record", "method", "law",
             "anti_windup", "d_on_meas", "correction", "stop_on_cross", "cap_metric"]
(OPT_N_STEPS, OPT_CTRL_EVERY, OPT_DELAY, OPT_REC_EVERY, OPT_N_REC, OPT_METHOD, OPT_LAW, OPT_AW,
 OPT_DMEAS, OPT_CORR, OPT_STOP_CROSS, OPT_CAP_METRIC) = range(len(OPT_NAMES))
METHOD_EULER = 0
METHOD_RK4 = 1

# ---- lane state rows ---------------------------------------------------------------------------
STATE_NAMES = ["q", "qd", "m", "pwm_q_fill", "pwm_on_fill", "pwm_q_exh", "pwm_on_exh", "a_fill", "a_exh",
               "duty_fill", "duty_exh", "u", "integ", "e_prev", "y_prev", "y_meas", "first",
               "iae", "itae", "ise", "t98", "t10", "t90", "t_last", "t_settle", "os", "peak", "t_peak",
               "p_max", "status", "active", "p_gauge", "t_end", "y0", "step_size", "direction",
               "buf_pos", "valve_k", "valve_kbar", "d_filt"]
(S_Q, S_QD, S_M, S_PQF, S_PONF, S_PQE, S_PONE, S_AF, S_AE, S_DF, S_DE, S_U, S_INTEG, S_EPREV,
 S_YPREV, S_YMEAS, S_FIRST, S_IAE, S_ITAE, S_ISE, S_T98, S_T10, S_T90, S_TLAST, S_TSET, S_OS,
 S_PEAK, S_TPEAK, S_PMAX, S_STATUS, S_ACTIVE, S_PG, S_TEND, S_Y0, S_STEP, S_DIR,
 S_BUFPOS, S_VK, S_VKBAR, S_DFILT) = range(N_PARAMS, N_PARAMS + len(STATE_NAMES))
N_STATE = len(STATE_NAMES)
#: Rows of the work matrix W: parameters, then states.
N_ROWS = N_PARAMS + N_STATE

# ---- outputs -----------------------------------------------------------------------------------
OUT_FIELDS = ["iae", "itae", "ise", "t98", "overshoot", "t_last_over", "final_y", "peak_y", "t_peak",
              "t10", "t90", "t_settle", "t_end", "status", "y0", "max_pressure_pa"]
(O_IAE, O_ITAE, O_ISE, O_T98, O_OS, O_TLAST, O_FINAL, O_PEAK, O_TPEAK, O_T10, O_T90, O_TSET,
 O_TEND, O_STATUS, O_Y0, O_PMAX) = range(len(OUT_FIELDS))
#: Status codes per instance.
STATUS_OK, STATUS_CROSSED, STATUS_CAPPED, STATUS_DIVERGED, STATUS_GEOMETRY = 0, 1, 2, 3, 4
STATUS_NAMES = {0: "ok", 1: "stopped at set-point crossing", 2: "stopped: objective above cap",
                3: "diverged (non-finite state)", 4: "muscle length left (0, L)"}

REC_SIGNALS = ["t", "setpoint", "y_measured", "y", "y_dot", "pressure_gauge_pa", "u", "fill_valve",
               "exhaust_valve", "tension_n"]
N_SIGNALS = len(REC_SIGNALS)


@physics
def splitmix(state):
    """splitmix64 step: returns (new_state, uniform in (0, 1))."""
    mask = np.uint64(0xFFFFFFFFFFFFFFFF)
    state = (state + np.uint64(0x9E3779B97F4A7C15)) & mask
    z = state
    z = ((z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)) & mask
    z = ((z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)) & mask
    z = z ^ (z >> np.uint64(31))
    u = (float(z >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)
    return state, u


@physics_inline
def muscle_state(q, qd, m, W, i):
    """Absolute pressure [Pa] and tension [N] of lane ``i``'s muscle in state ``(q, q', m)``."""
    L = W[I_THREAD, i]
    k_n = W[I_KN, i]
    rq = W[I_RQ, i]
    l = muscle_length(q, W[I_L_INIT, i], rq, W[I_QREF, i])
    V = volume_k(l, L, k_n)
    P = pressure_rt(m, V, W[I_RT, i])
    T = tension_k(P - W[I_PATM, i], l, -rq * qd, L, k_n, W[I_L_REST, i], W[I_KB, i], W[I_C, i])
    return P, T


@physics_inline
def derivatives(q, qd, m, a_fill, a_exh, W, i, law):
    """Right-hand side of lane ``i``: (q'', m', tension [N], gauge pressure [Pa])."""
    P, T = muscle_state(q, qd, m, W, i)
    patm = W[I_PATM, i]
    qdd = acceleration_r(T, q, qd, W[I_INVM, i], W[I_RQ, i], W[I_KQ, i], W[I_QS, i], W[I_CQ, i], W[I_G, i])
    inv_P = 1.0 / P
    psa = W[I_PSA, i]
    b = W[I_VB, i]
    # 1/max(p1, p2) of each valve from the chamber's 1/P and the ports' constant reciprocals
    inv_hi_in = inv_P if P > psa else W[I_INVPSA, i]
    inv_hi_out = inv_P if P > patm else W[I_INVPATM, i]
    gain = W[I_VGAIN, i]
    i1mb = W[I_VINV1MB, i]
    mdot_in = flow_r(law, psa, P, inv_hi_in, gain, b, i1mb, W[I_EMAX, i], W[I_VEXP, i], W[I_INVDPREF, i])
    mdot_out = flow_r(law, P, patm, inv_hi_out, gain, b, i1mb, W[I_EMAX, i], W[I_VEXP, i], W[I_INVDPREF, i])
    return qdd, a_fill * mdot_in - a_exh * mdot_out, T, P - patm


#: Lanes per block. A compile-time constant: with it LLVM can prove that the rows of the work
#: matrix do not overlap and vectorise the lane loops (AVX2/AVX-512: 4-8 lanes per instruction).
BLOCK = 64


@physics
def lane_init(W, R, buf, i, seed):
    """Initial state of lane ``i`` (at rest at its initial coordinate and gas mass)."""
    for v in range(N_PARAMS, N_ROWS):
        W[v, i] = 0.0
    q0 = W[I_Q0, i]
    y0 = q0 * W[I_SCALE, i]
    W[S_Q, i] = q0
    W[S_M, i] = W[I_M0, i]
    W[S_Y0, i] = y0
    W[S_YMEAS, i] = y0
    W[S_PEAK, i] = y0
    step = abs(W[I_SP, i] - y0)
    W[S_STEP, i] = step if step > 0.0 else 1.0
    W[S_DIR, i] = 1.0 if W[I_SP, i] >= y0 else -1.0
    W[S_FIRST, i] = 1.0
    W[S_ACTIVE, i] = 1.0
    W[S_PONF, i] = W[I_PWM0, i]   # the PWM start phase (pamtune.models.pwm)
    W[S_PONE, i] = W[I_PWM0, i]
    W[S_T98, i] = -1.0
    W[S_T10, i] = -1.0
    W[S_T90, i] = -1.0
    W[S_TLAST, i] = -1.0
    W[S_OS, i] = -1e300
    for j in range(buf.shape[0]):
        buf[j, i] = y0
    R[i] = seed


@physics
def lane_noise(R, W, i):
    """A Gaussian sample of lane ``i``'s sensor noise (Box-Muller on its splitmix64 stream)."""
    r, u1 = splitmix(R[i])
    r, u2 = splitmix(r)
    R[i] = r
    return W[I_NOISE, i] * math.sqrt(-2.0 * math.log(u1)) * math.cos(6.283185307179586 * u2)


@physics_inline
def lane_controller(W, buf, i, t, Ts, pos, noise, first, anti_windup, d_on_meas, corr):
    """Sensor sample and PID update of lane ``i`` at time ``t``.

    ``pos`` is the ring-buffer slot written now (the buffer holds ``delay + 1`` samples, so the
    slot after it holds the sample of ``delay`` controller periods ago); ``noise`` is this
    sample's noise value; ``first`` is true at the first sample.
    """
    y0 = W[S_Y0, i]
    sp = W[I_SP, i] if t >= W[I_TSTEP, i] else y0
    nbuf = buf.shape[0]
    buf[pos, i] = W[S_Q, i] * W[I_SCALE, i]
    old = pos + 1
    if old >= nbuf:
        old = 0
    y = buf[old, i] + noise
    quant = W[I_QUANT, i]
    y = quant * math.floor(y / quant + 0.5) if quant > 0.0 else y
    e = sp - y
    u, integ, d = pid_update_r(e, W[I_SPW, i] * sp - y, y, W[S_EPREV, i], W[S_YPREV, i], W[S_INTEG, i],
                               W[S_DFILT, i], Ts, 1.0 / Ts, derivative_filter_coefficient(W[I_TF, i], Ts), W[I_KP, i],
                               W[I_KI, i], W[I_KD, i], W[I_ULIM, i], anti_windup, d_on_meas, first, corr)
    W[S_INTEG, i] = integ
    W[S_DFILT, i] = d
    W[S_EPREV, i] = e
    W[S_YPREV, i] = y
    W[S_YMEAS, i] = y
    W[S_U, i] = u
    W[S_DF, i] = u if u > 0.0 else 0.0
    W[S_DE, i] = -u if u < 0.0 else 0.0


@physics_inline
def lane_plant(W, i, t, dt, method, law, stop_cross, cap_metric):
    """Advance lane ``i`` from ``t`` to ``t + dt``: PWM, valves, plant, health, objectives.

    Written without early exits (every store unconditional, conditions as selects, combined with
    bitwise ``&`` rather than short-circuit ``and``) so that the compiled lane loop vectorises. A lane
    that has stopped keeps integrating, but its results
    are frozen.
    """
    fdt = W[I_FPWM, i] * dt
    inv_fdt = 1.0 / fdt
    on0 = W[I_PWM0, i]
    qf, onf, mean_f = pwm_step_r(W[S_PQF, i], W[S_PONF, i], W[S_DF, i], fdt, inv_fdt, on0)
    qe, one, mean_e = pwm_step_r(W[S_PQE, i], W[S_PONE, i], W[S_DE, i], fdt, inv_fdt, on0)
    W[S_PQF, i] = qf
    W[S_PONF, i] = onf
    W[S_PQE, i] = qe
    W[S_PONE, i] = one
    af_end, af = valve_opening_step(W[S_AF, i], mean_f, W[S_VK, i], W[S_VKBAR, i])
    ae_end, ae = valve_opening_step(W[S_AE, i], mean_e, W[S_VK, i], W[S_VKBAR, i])
    W[S_AF, i] = af_end
    W[S_AE, i] = ae_end
    q = W[S_Q, i]
    qd = W[S_QD, i]
    m = W[S_M, i]
    if method == METHOD_RK4:
        k1a, k1m, Tn, pg = derivatives(q, qd, m, af, ae, W, i, law)
        k1q = qd
        k2q = qd + 0.5 * dt * k1a
        k2a, k2m, _t2, _p2 = derivatives(q + 0.5 * dt * k1q, k2q, m + 0.5 * dt * k1m, af, ae, W, i, law)
        k3q = qd + 0.5 * dt * k2a
        k3a, k3m, _t3, _p3 = derivatives(q + 0.5 * dt * k2q, k3q, m + 0.5 * dt * k2m, af, ae, W, i, law)
        k4q = qd + dt * k3a
        k4a, k4m, _t4, _p4 = derivatives(q + dt * k3q, k4q, m + dt * k3m, af, ae, W, i, law)
        q = q + dt / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q)
        qd = qd + dt / 6.0 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a)
        m = m + dt / 6.0 * (k1m + 2.0 * k2m + 2.0 * k3m + k4m)
    else:
        # semi-implicit (symplectic) Euler: velocity first, then position with the new velocity
        qdd, mdot, Tn, pg = derivatives(q, qd, m, af, ae, W, i, law)
        qd = qd + qdd * dt
        q = q + qd * dt
        m = m + mdot * dt
    W[S_Q, i] = q
    W[S_QD, i] = qd
    W[S_M, i] = m
    active = W[S_ACTIVE, i] > 0.5
    t_new = t + dt
    # ---- health
    L = W[I_THREAD, i]
    l = muscle_length(q, W[I_L_INIT, i], W[I_RQ, i], W[I_QREF, i])
    # conditions combined with bitwise & (no short-circuit branches): selects, not jumps
    finite = math.isfinite(q) & math.isfinite(qd) & math.isfinite(m)
    inside = (l > 1e-3 * L) & (l < L) & (m > 0.0)
    ok = active & finite & inside
    status = W[S_STATUS, i]
    status = STATUS_DIVERGED if (active & (not finite)) else status
    status = STATUS_GEOMETRY if (active & finite & (not inside)) else status
    W[S_PG, i] = pg if ok else W[S_PG, i]  # at the start of the step: what p_max is taken over
    W[S_TEND, i] = t_new if ok else W[S_TEND, i]
    # ---- objectives on the true output
    y0 = W[S_Y0, i]
    sp_final = W[I_SP, i]
    t_step = W[I_TSTEP, i]
    sp = sp_final if t >= t_step else y0
    y = q * W[I_SCALE, i]
    err = sp - y
    aerr = abs(err)
    iae = W[S_IAE, i] + aerr * dt
    itae = W[S_ITAE, i] + t_new * aerr * dt
    ise = W[S_ISE, i] + err * err * dt
    W[S_IAE, i] = iae if ok else W[S_IAE, i]
    W[S_ITAE, i] = itae if ok else W[S_ITAE, i]
    W[S_ISE, i] = ise if ok else W[S_ISE, i]
    W[S_PMAX, i] = pg if (ok & (pg > W[S_PMAX, i])) else W[S_PMAX, i]
    stepped = ok & (t_new >= t_step)
    tr = t_new - t_step
    direction = W[S_DIR, i]
    prog = direction * (y - y0) / W[S_STEP, i]
    W[S_T10, i] = tr if (stepped & (prog >= 0.1) & (W[S_T10, i] < 0.0)) else W[S_T10, i]
    W[S_T90, i] = tr if (stepped & (prog >= 0.9) & (W[S_T90, i] < 0.0)) else W[S_T90, i]
    W[S_T98, i] = tr if (stepped & (prog >= 0.98) & (W[S_T98, i] < 0.0)) else W[S_T98, i]
    over = direction * (y - sp_final)
    W[S_OS, i] = over if (stepped & (over > W[S_OS, i])) else W[S_OS, i]
    higher = stepped & (direction * (y - W[S_PEAK, i]) > 0.0)
    W[S_PEAK, i] = y if higher else W[S_PEAK, i]
    W[S_TPEAK, i] = tr if higher else W[S_TPEAK, i]
    W[S_TSET, i] = tr if (stepped & (abs(y - sp_final) > 0.02 * W[S_STEP, i])) else W[S_TSET, i]
    crossed = stepped & (over > 0.0)
    W[S_TLAST, i] = tr if crossed else W[S_TLAST, i]
    status = STATUS_CROSSED if (crossed & stop_cross) else status
    val = iae if cap_metric == 0 else (itae if cap_metric == 1 else ise)
    status = STATUS_CAPPED if (ok & (cap_metric >= 0) & (val > W[I_CAP, i])) else status
    W[S_STATUS, i] = status
    W[S_ACTIVE, i] = 1.0 if (ok & (status == STATUS_OK)) else 0.0


@physics
def lane_record(W, i, t, rec, k):
    """Write lane ``i``'s signals at time ``t`` (the end of a step) into row ``k`` of its trajectory.

    Every state signal is the end-of-step value: position, velocity, valve openings, and the
    pressure and tension computed from the end-of-step state (so recorded tension = tension of
    the recorded position, velocity and pressure). ``y_measured`` and ``u`` are the controller's
    last sample and output (held over the step that ends at ``t``)."""
    y0 = W[S_Y0, i]
    P, T = muscle_state(W[S_Q, i], W[S_QD, i], W[S_M, i], W, i)
    rec[i, k, 0] = t
    rec[i, k, 1] = W[I_SP, i] if t - 1e-12 >= W[I_TSTEP, i] else y0
    rec[i, k, 2] = W[S_YMEAS, i]
    rec[i, k, 3] = W[S_Q, i] * W[I_SCALE, i]
    rec[i, k, 4] = W[S_QD, i] * W[I_SCALE, i]
    rec[i, k, 5] = P - W[I_PATM, i]
    rec[i, k, 6] = W[S_U, i]
    rec[i, k, 7] = W[S_AF, i]
    rec[i, k, 8] = W[S_AE, i]
    rec[i, k, 9] = T


@physics
def lane_finish(W, i, out):
    """Copy lane ``i``'s accumulated results into ``out[i]`` (NaN where an event never happened)."""
    status = W[S_STATUS, i]
    bad = status == STATUS_DIVERGED or status == STATUS_GEOMETRY
    out[i, O_IAE] = math.inf if bad else W[S_IAE, i]
    out[i, O_ITAE] = math.inf if bad else W[S_ITAE, i]
    out[i, O_ISE] = math.inf if bad else W[S_ISE, i]
    out[i, O_T98] = W[S_T98, i] if W[S_T98, i] >= 0.0 else math.nan
    out[i, O_OS] = W[S_OS, i] if W[S_OS, i] > 0.0 else 0.0
    out[i, O_TLAST] = W[S_TLAST, i] if W[S_TLAST, i] >= 0.0 else math.nan
    out[i, O_FINAL] = W[S_Q, i] * W[I_SCALE, i]
    out[i, O_PEAK] = W[S_PEAK, i]
    out[i, O_TPEAK] = W[S_TPEAK, i]
    out[i, O_T10] = W[S_T10, i] if W[S_T10, i] >= 0.0 else math.nan
    out[i, O_T90] = W[S_T90, i] if W[S_T90, i] >= 0.0 else math.nan
    out[i, O_TSET] = W[S_TSET, i]
    out[i, O_TEND] = W[S_TEND, i]
    out[i, O_STATUS] = status
    out[i, O_Y0] = W[S_Y0, i]
    out[i, O_PMAX] = W[S_PMAX, i]


def make_run_block(width):
    """Build the block function for blocks of ``width`` lanes (a compile-time constant of the
    compiled kernel: its lane loops then have a constant trip count and vectorise)."""

    def run_block(P, opts, dt, seeds, out, rec, method, law, corr):
        """Simulate the lanes of one block to the end or their early stop.

        ``P`` has one row per instance, at most ``width`` rows; the block always computes ``width``
        lanes (spare lanes repeat the last instance and are discarded). ``method``, ``law`` and
        ``corr`` are passed separately so the compiled backend can specialise on them.
        """
        nl = P.shape[0]
        n_steps = opts[OPT_N_STEPS]
        ctrl_every = opts[OPT_CTRL_EVERY]
        rec_every = opts[OPT_REC_EVERY]
        n_rec = opts[OPT_N_REC]
        anti_windup = opts[OPT_AW] != 0
        d_on_meas = opts[OPT_DMEAS] != 0
        stop_cross = opts[OPT_STOP_CROSS] != 0
        cap_metric = opts[OPT_CAP_METRIC]
        nbuf = opts[OPT_DELAY] + 1
        Ts = ctrl_every * dt
        # parameters and states in one matrix of constant shape: the compiler can then prove that
        # its rows never overlap, and vectorise the lane loops without run-time alias checks
        W = np.empty((N_ROWS, width))
        for i in range(width):
            src = min(i, nl - 1)
            for j in range(N_PARAMS):
                W[j, i] = P[src, j]
        R = np.empty(width, dtype=np.uint64)
        noise = np.zeros(width)
        buf = np.empty((nbuf, width))
        any_noise = False
        for i in range(width):
            lane_init(W, R, buf, i, seeds[min(i, nl - 1)])
            W[S_VK, i], W[S_VKBAR, i] = valve_filter(W[I_VTAU, i], dt)
            if W[I_NOISE, i] > 0.0:
                any_noise = True
        k_rec = 0
        pos = 0
        for step in range(n_steps):
            t = step * dt
            if step % ctrl_every == 0:
                if any_noise:
                    for i in range(width):
                        noise[i] = lane_noise(R, W, i) if W[I_NOISE, i] > 0.0 else 0.0
                first = step == 0
                for i in range(width):
                    lane_controller(W, buf, i, t, Ts, pos, noise[i], first, anti_windup, d_on_meas, corr)
                pos += 1
                if pos >= nbuf:
                    pos = 0
            for i in range(width):
                lane_plant(W, i, t, dt, method, law, stop_cross, cap_metric)
            if n_rec > 0 and step % rec_every == 0 and k_rec < n_rec:
                for i in range(nl):
                    lane_record(W, i, t + dt, rec, k_rec)
                k_rec += 1
            if step % 256 == 255:
                alive = 0.0
                for i in range(width):
                    alive += W[S_ACTIVE, i]
                if alive == 0.0:
                    break
        for k in range(k_rec, n_rec):
            for i in range(nl):
                for s in range(N_SIGNALS):
                    rec[i, k, s] = math.nan
        for i in range(nl):
            lane_finish(W, i, out)

    run_block.__name__ = run_block.__qualname__ = f"run_block_{width}"
    return physics(run_block)


run_block_8 = make_run_block(8)
run_block_64 = make_run_block(BLOCK)
#: Block functions by width (lanes): full blocks, and narrow ones for small batches.
RUN_BLOCK = {8: run_block_8, BLOCK: run_block_64}
