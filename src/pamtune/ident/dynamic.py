"""Dynamic identification: fit valve, damping and load parameters to recorded step responses
with the batched simulator in the loop.

Workflow::

    rec = load_recording("steps.csv")                      # one or several step responses
    fit = fit_dynamic(rec, params, fit=["valve.sonic_conductance_m3_per_s_pa",
                                        "valve.critical_pressure_ratio",
                                        "muscle.damping_n_s_per_m"], seed=0)
    fit.estimates, fit.stderr, fit.rms_pct; fit.plot("fit.png"); fit.params.to_toml()

The pieces live in modules of :mod:`pamtune.ident` by concept; their public names are importable
from here as before:

=====================  ======================================================================
``recording``          the CSV format, :func:`parse_recording`, :func:`load_recording`,
                       :class:`Experiment`, :class:`Recording`
``simulation``         :func:`simulate_experiments` (batched closed-loop re-simulation) and
                       :func:`simulate_recording` (synthetic recordings)
``problem``            :data:`FITTABLE`, :func:`default_bounds`, the residual problem
``lm``                 the batched Levenberg-Marquardt and its Jacobian
``statistics``         HAC covariance, the roughness bound, the noise estimate
``result``             :class:`DynamicFit` (estimates, errors, TOML)
``plots``              :func:`~pamtune.ident.plots.plot_dynamic_fit`
this module            :func:`fit_dynamic`, which runs the stages below
=====================  ======================================================================

How a recording is reproduced: every experiment (one step response) is re-simulated in closed
loop with the recording's PID gains and set-point; the candidate plant parameters are
per-instance inputs of the simulator, so one simulator call evaluates many candidates times all
experiments. (Open-loop replay of a recorded valve command ``u`` would need a "replay u(t)" mode
in the kernel; the column is read but not used.)

Stages (every stage is *batched*: one simulator call per population / Jacobian / trial set):

1. **global**: a Latin hypercube of ``n_global`` candidates over the bounds (log scale for the
   positive parameters), all experiments, one call;
2. **local**: a batched Levenberg-Marquardt started from the ``n_starts`` best candidates, all
   starts advanced together: per iteration one call computes every start's central-difference
   Jacobian (``2 p`` perturbed candidates each) and one call tries several damping factors;
3. **uncertainty** (two more calls): ``stderr`` combines two parts in quadrature:

   * ``stderr_hac``: the Jacobian sandwich ``(J^T J)^-1 S (J^T J)^-1`` with ``S`` the
     Newey-West (Bartlett, lag ``hac_lag_s``, default three PWM periods) estimate of
     ``cov(J^T r)``: the residuals of a closed-loop PWM re-simulation are correlated in time,
     so the textbook ``s^2 (J^T J)^-1`` (kept as ``stderr_iid``) is too small;
   * ``stderr_roughness``: PWM switching instants are quantised to the simulation step, so the
     cost is a smooth trend plus a jitter that moves with every parameter and holds spurious
     local minima. The jitter ``delta`` is the RMS deviation of the cost from a quadratic fitted
     to a Latin-hypercube cloud around the optimum; the optimum can lie anywhere the trend is
     within ``delta`` of its minimum, ``sqrt(2 delta (J^T J)^-1_jj)`` along parameter ``j``.
     This is a conservative bound, not a Gaussian 1-sigma.

   Measured (benchmarks/bench_fit_dynamic.py): the critical pressure ratio ``b`` is the weakly
   identifiable parameter (it only acts in subsonic flow); recordings with down-steps
   (exhausting towards atmosphere, deep in subsonic flow) as well as up-steps identify it
   several times better than up-steps alone.

Residuals are the simulated sensor reading (``y_measured`` of the noise-free re-simulation:
sampled at the controller rate, delayed as the sensor) minus the recorded position on the
recording's time grid, divided by the position noise, plus (when the recording has
``pressure_gauge_pa``) the pressure residuals divided by the pressure noise. Noise levels come
from the call, the CSV metadata (``# position_noise_std = ...``) or are estimated from the
recording's second differences.

CSV format (``load_recording``)::

    # kp = 800            <- optional metadata lines '# key = value' (gains, noise, unit)
    # ki = 100
    # kd = 16
    experiment,time_s,setpoint,position,pressure_gauge_pa,u
    0,0.001,0.0,0.0,0.0,0.0
    ...

``time_s`` (or ``time_ms``), ``setpoint`` and ``position`` in the load's unit (m for the
mass-spring, deg for the arm; explicit suffixes ``_m``, ``_mm``, ``_um``, ``_deg``, ``_rad``),
optional ``pressure_gauge_pa`` (``_kpa``, ``_bar``, ``_mbar``, ``_psi``), optional ``u`` and
``experiment``. Time restarts at each experiment; before the step the set-point column holds the
output the system rests at (the simulator's convention), the step time is where it changes.
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from ..errors import ConfigError, DataError
from ..params import ParameterSet, load_params
from ..params.spec import FIELD_BY_KEY
from .lm import _jacobian, _lm_batched
from .problem import _LAW_FIELDS, FITTABLE, _Problem, default_bounds
from .recording import Experiment, Recording, load_recording, parse_recording
from .result import DynamicFit
from .simulation import _default_y0, _gains_for, simulate_experiments, simulate_recording
from .statistics import ROUGH_BOX, _hac_meat, _noise_estimate, _roughness_stderr

__all__ = ["Experiment", "Recording", "load_recording", "parse_recording", "simulate_recording",
           "fit_dynamic", "DynamicFit", "default_bounds", "FITTABLE", "simulate_experiments"]


def fit_dynamic(recordings: Recording | Sequence[Recording] | str | Path, params: ParameterSet | str,
                fit: Sequence[str] = ("valve.sonic_conductance_m3_per_s_pa", "valve.critical_pressure_ratio",
                                      "muscle.damping_n_s_per_m"), *,
                law: str | None = None, seed: int = 0, gains: Mapping[str, float] | None = None,
                bounds: Mapping[str, tuple[float, float]] | None = None, noise_std: float | None = None,
                pressure_noise_std: float | None = None, use_pressure: bool = True,
                window_s: float | None = None, loop_noise_samples: int = 0, hac_lag_s: float | None = None,
                n_rough: int | None = None, n_global: int | None = None, n_starts: int = 3, max_iter: int = 25,
                fd_step: float = 0.02,
                threads: int | None = None, backend: str | None = None,
                progress: Callable[[str], None] | None = None) -> DynamicFit:
    """Fit plant parameters to recorded closed-loop step responses.

    Parameters
    ----------
    recordings : Recording, list of Recording, or path
        The measured step responses (see :func:`load_recording`).
    params : ParameterSet or str
        The system as configured: every field not fitted is held at its value; the fitted ones
        start there and are searched within :func:`default_bounds` (or ``bounds``).
    fit : sequence of str
        Fields to identify (keys of :data:`FITTABLE`). With ``law="empirical"`` fit
        ``valve.empirical_m_max_kg_per_s`` and ``valve.empirical_s`` (only ``s + f`` is
        identifiable: ``valve.empirical_f`` stays fixed).
    law : {"iso6358", "empirical"}, optional
        Valve flow law (default: the parameter set's ``valve.law``).
    seed : int
        Seed of the global Latin-hypercube stage (the only random element).
    gains : mapping, optional
        ``kp``/``ki``/``kd`` overriding the recording's metadata and the config's ``[controller]``.
    bounds : mapping, optional
        ``key -> (lo, hi)`` search bounds (SI).
    noise_std, pressure_noise_std : float, optional
        Measurement noise RMS used as residual weights (default: the recording's metadata, else
        estimated from second differences of the recorded signal).
    use_pressure : bool
        Include the pressure residuals when every experiment has a pressure column.
    window_s : float, optional
        Fit only the samples up to ``window_s`` after each step (default: the whole record).
        A PWM-driven loop often ends in a small limit cycle or valve chatter whose phase depends
        chaotically on every parameter; its samples make the cost surface rough without adding
        information about the valves, so a window over the transient (rise, overshoot,
        settling) gives a smooth, better-conditioned fit.
    loop_noise_samples : int
        0: re-simulate with an ideal sensor. K > 0: the recording's controller saw the noisy
        sensor (as on a bench); re-simulate each candidate K times with sensor noise of the
        position noise RMS in the loop (common random numbers across candidates) and fit the
        average reading. Needed when the controller amplifies the noise (derivative gain at a
        fast rate): the noise-free loop then behaves differently from the recorded one. With
        K >= 2 the residuals are also weighted by the spread of the K realisations
        (``sqrt(sigma^2 + (1 + 1/K) v(t))``, computed at the best global candidate and twice more
        at the optimum, each time followed by a short LM polish), since the recorded run is one
        realisation and differs from their mean by more than the sensor noise.
    n_global : int, optional
        Latin-hypercube candidates (default ``max(32, 16 p)``).
    hac_lag_s : float, optional
        Correlation time of the residuals for the Newey-West standard errors (default three
        PWM periods; 0 gives White's heteroscedasticity-robust errors).
    n_rough : int, optional
        Points of the roughness probe (default ``max(20, 2 (p+1)(p+2))``; 0 skips it and
        ``stderr`` is the Newey-West part only).
    n_starts : int
        Local (LM) starts from the best global candidates, advanced together.
    max_iter : int
        LM iterations.
    fd_step : float
        Central-difference step in the unit-cube coordinates of the bounds (0.02 of a factor-25
        log range is 6 %). Deliberately large: PWM switching events make the residuals
        piecewise smooth at the sub-percent scale, and a step that spans many such events gives
        the derivative of the trend rather than of the jitter.
    threads, backend : optional
        Simulator options.
    progress : callable, optional
        Called with a status line after each stage / iteration.

    Returns
    -------
    DynamicFit
    """
    t_start = time.perf_counter()
    p0 = load_params(params) if isinstance(params, str) else params
    if isinstance(recordings, (str, Path)):
        recordings = [load_recording(recordings, unit=p0.measurement_unit)]
    elif isinstance(recordings, Recording):
        recordings = [recordings]
    recordings = list(recordings)
    if not recordings:
        raise ConfigError("recordings", recordings, "at least one recording")
    law = law or p0["valve.law"]
    if law not in _LAW_FIELDS:
        raise ConfigError("--law", law, "iso6358 or empirical")
    if law != p0["valve.law"]:
        p0 = p0.replace({"valve.law": law})
    keys = list(dict.fromkeys(fit))
    if not keys:
        raise ConfigError("--fit", "", "at least one parameter among " + ", ".join(FITTABLE))
    for k in keys:
        if k == "valve.empirical_f":
            raise ConfigError("--fit", k, "valve.empirical_s (only s + f is identifiable; hold f fixed)")
        if k not in FITTABLE:
            raise ConfigError("--fit", k, "fields among " + ", ".join(FITTABLE))
        if k.startswith("load.") and FIELD_BY_KEY[k].doc.split(":")[0] != p0["load.type"].replace("_", "-"):
            raise ConfigError("--fit", k, f"a field of the configured load '{p0['load.type']}'")
        other = "empirical" if law == "iso6358" else "iso6358"
        if k in _LAW_FIELDS[other]:
            raise ConfigError("--fit", k, f"a field of the '{law}' valve law (or pass --law {other})")
    for rec in recordings:
        if rec.unit != p0.measurement_unit:
            raise DataError(f"{rec.source}: position in {rec.unit} but the '{p0['load.type']}' load's output is in "
                            f"{p0.measurement_unit}")
    exps = [e for r in recordings for e in r.experiments]
    egains = [_gains_for(e, p0, gains) for e in exps]
    # noise levels (weights)
    def _sig(name: str, given: float | None, get: Callable[[Experiment], np.ndarray]) -> tuple[float, str]:
        if given is not None:
            if not (given > 0 and math.isfinite(given)):
                raise ConfigError(name, given, "a positive noise RMS")
            return float(given), "given"
        metas = [r.meta.get(name) for r in recordings]
        if all(m is not None and m > 0 for m in metas):
            return float(np.sqrt(np.mean(np.square(metas)))), "metadata"
        est = float(np.median([_noise_estimate(get(e)) for e in exps]))
        return (est if est > 0 else 0.0), "estimated"

    sy, sy_src = _sig("position_noise_std", noise_std, lambda e: e.position)
    steps = np.array([e.step_size for e in exps])
    if sy <= 0:  # noise-free (or quantised) recording: weight by a tiny fraction of the step
        sy, sy_src = 1e-6 * float(np.mean(steps)) if np.mean(steps) > 0 else 1e-9, "floor (noise-free record)"
    has_p = use_pressure and all(r.has_pressure for r in recordings)
    sp, sp_src = (None, "unused")
    if has_p:
        sp, sp_src = _sig("pressure_noise_std", pressure_noise_std, lambda e: e.pressure)
        if sp <= 0:
            sp, sp_src = 1.0, "floor (noise-free record)"
    dt = float(p0["simulation.dt_s"])
    rec_dt = min(float(np.median(np.diff(e.t))) for e in exps)
    record_every = int(max(1, min(10, round(rec_dt / dt))))
    iy = np.array([np.nan if abs(e.initial_y - _default_y0(p0)) <= 1e-12 + 1e-9 * abs(e.initial_y) else e.initial_y
                   for e in exps])
    duration = max(e.duration_s for e in exps) + 2 * dt
    theta0 = np.array([float(p0[k]) for k in keys])
    bnds = {k: tuple(map(float, (bounds or {}).get(k, default_bounds(k, float(p0[k]))))) for k in keys}
    lo = np.array([bnds[k][0] for k in keys])
    hi = np.array([bnds[k][1] for k in keys])
    scale = [FITTABLE[k] for k in keys]
    for j, k in enumerate(keys):
        if not lo[j] < hi[j]:
            raise ConfigError(f"bounds {k}", bnds[k], "LO < HI")
        if scale[j] == "log" and lo[j] <= 0:
            raise ConfigError(f"bounds {k}", bnds[k], "positive bounds (the field is searched on a log scale)")
    if window_s is not None and not (window_s > 0 and math.isfinite(window_s)):
        raise ConfigError("--window", window_s, "a positive duration in seconds")
    masks = [np.ones(e.t.size, bool) if window_s is None else (e.t <= e.step_time_s + window_s) for e in exps]
    for e, m in zip(exps, masks):
        if m.sum() < 3:
            raise ConfigError("--window", window_s, f"a window holding samples of experiment {e.name!r}")
    pr = _Problem(p0, exps, keys, scale, lo, hi, sy, sp, egains, iy, duration, record_every, has_p,
                  threads=threads, backend=backend, masks=masks,
                  loop_noise=sy if loop_noise_samples > 0 and sy_src != "floor (noise-free record)" else 0.0,
                  noise_samples=max(1, int(loop_noise_samples)), noise_seed=int(seed) + 1)
    p = len(keys)
    if hac_lag_s is None:
        hac_lag_s = 3.0 / float(p0["pwm.frequency_hz"]) if float(p0["pwm.frequency_hz"]) > 0 else 0.03
    if not (hac_lag_s >= 0 and math.isfinite(hac_lag_s)):
        raise ConfigError("hac_lag_s", hac_lag_s, "a non-negative duration in seconds")
    hac_lag = int(round(hac_lag_s / rec_dt))
    n_rough = int(max(20, 2 * (p + 1) * (p + 2)) if n_rough is None else n_rough)
    # ---- stage 1: global Latin hypercube (one call), plus the configured values
    from scipy.stats import qmc

    n_glob = int(n_global if n_global is not None else max(32, 16 * p))
    X = qmc.LatinHypercube(d=p, seed=np.random.default_rng(seed)).random(n_glob)
    x_cfg = np.clip(pr.to_x(np.clip(theta0, lo, hi)), 0.0, 1.0)
    X = np.vstack([x_cfg[None], X])
    _, cost_g = pr.evaluate(X)
    order = np.argsort(cost_g)
    n_ok = int(np.sum(np.isfinite(cost_g)))
    if n_ok == 0:
        raise ConfigError("params", p0.name, "a configuration for which the recording can be re-simulated "
                          "(every global candidate diverged)")
    if progress is not None:
        progress(f"global: {X.shape[0]} candidates, best cost {cost_g[order[0]]:.6g}")
    starts = X[order[:max(1, min(n_starts, n_ok))]]
    sims_global = pr.n_sims
    # ---- stage 2: batched LM from the best starts
    lambdas = np.array([1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0])
    reweight = pr.loop_noise > 0 and pr.noise_samples >= 2
    if reweight:   # weights from the realisation spread at the best global candidate
        pr.set_spread_weights(pr.to_theta(starts[0]))
    xs, Rs, cs, iters = _lm_batched(pr, starts, max_iter=max_iter, fd_step=fd_step, lambdas=lambdas,
                                    progress=progress)
    b = int(np.argmin(cs))
    xb, Rb, cb = xs[b], Rs[b], float(cs[b])
    for _ in range(2 if reweight else 0):   # re-weight at the optimum, polish
        pr.set_spread_weights(pr.to_theta(xb))
        xs2, Rs2, cs2, it2 = _lm_batched(pr, xb[None], max_iter=max(5, max_iter // 3), fd_step=fd_step,
                                         lambdas=lambdas, progress=progress)
        iters += it2
        xb, Rb, cb = xs2[0], Rs2[0], float(cs2[0])
    # ---- stage 3: Jacobian at the optimum (one call) and standard errors
    J = _jacobian(pr, xb, Rb, fd_step)
    theta = pr.to_theta(xb)
    N = Rb.size
    dof = max(N - p, 1)
    chi2 = float(np.sum(Rb * Rb) / dof)
    # relative sensitivities d r / d ln(theta): columns of comparable size, so the (pseudo)inverse
    # does not drop the parameters with small absolute values
    ref = np.where(theta != 0, np.abs(theta), 1.0)
    Jr = J / pr.dtheta_dx(theta)[None, :] * ref[None, :]
    finite_j = bool(np.all(np.isfinite(Jr)))
    sv = np.linalg.svd(Jr, compute_uv=False) if finite_j else np.zeros(0)
    rank_def = bool(sv.size == 0 or sv.min() <= sv.max() * 1e-8)
    if finite_j:
        bread = np.linalg.pinv(Jr.T @ Jr)
        cov_iid = chi2 * bread * np.outer(ref, ref)
        meat = _hac_meat(Jr, Rb, pr.segment_lengths(), hac_lag)
        cov = (bread @ meat @ bread) * np.outer(ref, ref)
    else:
        cov = cov_iid = np.full((p, p), np.nan)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    se_iid = np.sqrt(np.clip(np.diag(cov_iid), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    # ---- roughness of the cost surface (one call): PWM switching makes the cost piecewise
    # smooth; the minimiser can land anywhere the smooth trend is within the jitter of its minimum
    se_rough, jitter = (np.full(p, np.nan), math.nan)
    if finite_j and n_rough > 0:
        se_rough, jitter = _roughness_stderr(pr, xb, J, fd_step * ROUGH_BOX, n_rough, seed)
        se_rough = se_rough * np.abs(pr.dtheta_dx(theta))
    se_total = np.sqrt(se ** 2 + np.nan_to_num(se_rough) ** 2)
    estimates = {k: float(v) for k, v in zip(keys, theta)}
    fitted = p0.replace(estimates)
    at_bound = [k for j, k in enumerate(keys) if xb[j] <= 1e-4 or xb[j] >= 1 - 1e-4]
    # ---- fit errors
    recs, _ = pr.simulate(theta[None])
    preds = pr.predictions(recs[0])
    err_all = np.concatenate([(y - e.position)[m] for (y, _pg), e, m in zip(preds, exps, masks)])
    err_rec = np.concatenate([y - e.position for (y, _pg), e in zip(preds, exps)])
    rms = {"position": float(np.sqrt(np.mean(err_all ** 2))),
           "position_whole_record": float(np.sqrt(np.mean(err_rec ** 2)))}
    rms_pct: dict[str, float] = {}
    for (y, _pg), e, m in zip(preds, exps, masks):
        rms_pct[e.name] = (100.0 * float(np.sqrt(np.mean((y - e.position)[m] ** 2))) / e.step_size
                           if e.step_size else math.nan)
    rms_pct["all"] = 100.0 * rms["position"] / float(np.mean(steps)) if np.mean(steps) > 0 else math.nan
    if has_p:
        perr = np.concatenate([(pg - e.pressure)[m] for (_y, pg), e, m in zip(preds, exps, masks)])
        rms["pressure_pa"] = float(np.sqrt(np.mean(perr ** 2)))
    wall = time.perf_counter() - t_start
    return DynamicFit(
        params=fitted, estimates=estimates, stderr={k: float(s) for k, s in zip(keys, se_total)},
        stderr_iid={k: float(s) for k, s in zip(keys, se_iid)},
        stderr_hac={k: float(s) for k, s in zip(keys, se)},
        stderr_roughness={k: float(s) for k, s in zip(keys, se_rough)}, cost_jitter=float(jitter),
        initial={k: float(v) for k, v in zip(keys, theta0)}, bounds=bnds, at_bound=at_bound, rms=rms,
        rms_pct=rms_pct,
        sigma={"position": sy, "position_source": sy_src, "pressure_pa": sp, "pressure_source": sp_src},
        cost=cb, reduced_chi2=chi2, n_residuals=N, n_simulations=pr.n_sims, n_calls=pr.n_calls, wall_s=wall,
        sim_wall_s=pr.sim_wall_s, law=law, seed=seed, correlation=corr, rank_deficient=rank_def,
        stages={"global_candidates": int(X.shape[0]), "global_simulations": sims_global,
                "global_best_cost": float(cost_g[order[0]]), "lm_starts": int(starts.shape[0]),
                "lm_iterations": iters, "start_costs": [float(c) for c in cs],
                "experiments": len(exps), "record_every_steps": record_every, "window_s": window_s,
                "hac_lag_samples": hac_lag},
        _problem=pr, _best_x=xb)
