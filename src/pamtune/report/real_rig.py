"""Demo section "from a real recording to tuned gains" (issue 13): rig A end to end.

Fit the shipped rig description ``examples/real/dmsp10-regulator/rig.toml`` on cycle 1 of the real
staircase (one least-squares start), validate it on cycle 2 (not fitted), map the fitted rig onto
its closed-loop plant (:mod:`pamtune.rigs.to_plant`) and tune a PID on it with a small budget,
next to the set's own gains. When the shared recordings (``../shared/data/real/`` or
``$PAMTUNE_REAL_DATA``) or the example rig are absent the section says so and is skipped.
"""
from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

STAIR_NAME = "static_threshold_hysteresis_step_0p10v_settle_time_600ms_p_voltage_bar.csv"
_SRC_ROOT = Path(__file__).resolve().parents[3]     # the repository (src/pamtune/report/ -> root)


def _find(*candidates: Path) -> Path | None:
    for c in candidates:
        if c.exists():
            return c
    return None


def data_paths() -> tuple[Path | None, Path | None]:
    """The staircase recording (``$PAMTUNE_REAL_DATA`` when set, else ``../shared/data/real/`` from
    the working folder or the source tree) and rig A's description, or None where absent."""
    env = os.environ.get("PAMTUNE_REAL_DATA")
    dirs = [Path(env)] if env else [Path.cwd().parent / "shared" / "data" / "real",
                                    _SRC_ROOT.parent / "shared" / "data" / "real"]
    stair = _find(*(d / STAIR_NAME for d in dirs))
    rig = _find(Path.cwd() / "examples" / "real" / "dmsp10-regulator" / "rig.toml",
                _SRC_ROOT / "examples" / "real" / "dmsp10-regulator" / "rig.toml")
    return stair, rig


def step_real_rig(p: Any, rep: Any, budget: int = 120, seed: int = 0) -> None:
    """From a real recording to tuned gains (rig A: fit, validate on another cycle, tune)."""
    title = "## 5. From a real recording to tuned gains (rig A)\n\n"
    stair, rig_path = data_paths()
    if stair is None or rig_path is None:
        missing = "the shared recordings (../shared/data/real/ or $PAMTUNE_REAL_DATA)" if stair is None else \
            "examples/real/dmsp10-regulator/rig.toml"
        rep.sections.append(title + f"Skipped: {missing} not found. With them this section fits rig A (a Festo "
                            "DMSP-10-250 on a proportional regulator) on a real staircase, validates it on a cycle "
                            "it was not fitted on and tunes a PID on the fitted rig (docs/real_rigs.md).\n")
        rep.facts["real_rig"] = {"skipped": missing}
        return
    import numpy as np

    from .. import plants as pl
    from ..rigs.fit import fit_rig, validate_rig
    from ..rigs.recording import read_recording
    from ..rigs.rig import load_rig
    from ..rigs.simulate import replay
    from ..rigs.to_plant import rig_plant_mapping

    t0 = time.perf_counter()
    rig = load_rig(rig_path)
    rec = read_recording(stair, rig.recording)
    fit = fit_rig(rig, rec, part="cycle:1", n_starts=1)
    t_fit = time.perf_counter() - t0
    fitted_path = rep.out_dir / "real_rig_fitted.toml"
    fit.write_toml(str(fitted_path))
    val = validate_rig(fit.rig, rec, part="cycle:2")
    m = rig_plant_mapping(fitted_path)
    params = m.params
    from ..optim import DEFAULT

    t1 = time.perf_counter()
    res = pl.tune(params, objective="iae", optimizer=DEFAULT, budget=budget, seed=seed)
    t_tune = time.perf_counter() - t1
    # how far a small budget is from what the box holds: 2048 log-uniform random gains, one batch
    rng = np.random.default_rng(seed)
    bx = res.to_dict()["bounds"]
    lo = {k: max(v[0], 1e-3 * v[1]) for k, v in bx.items()}
    rnd = {k: 10 ** rng.uniform(np.log10(lo[k]), np.log10(bx[k][1]), 2048) for k in bx}
    t2 = time.perf_counter()
    sweep = pl.simulate_batch(params, objective="iae", **rnd)
    t_sweep = time.perf_counter() - t2
    jbest = int(np.nanargmin(np.where(np.isfinite(sweep.cost), sweep.cost, np.inf)))
    best_rnd = {k: float(v[jbest]) for k, v in rnd.items()}
    own = {k: float(params[f"controller.{k}"]) for k in ("kp", "ki", "kd")}
    tuned = {k: float(v) for k, v in res.recommended.items()}
    runs = {lab: pl.simulate(params, **g) for lab, g in (("the set's gains", own), ("tuned", tuned))}
    # plot: validation loop (stroke against measured pressure, cycle 2) and the two step responses
    import matplotlib.figure

    fig = matplotlib.figure.Figure(figsize=(11, 4.2))
    a1, a2 = fig.subplots(1, 2)
    mask = rec.select("cycle:2")
    pred = replay(fit.rig, rec, mask).signals["position"]
    pm = rec.signals["pressure"][mask] / 1e5
    a1.plot(pm, 1e3 * rec.signals["position"][mask], ".", ms=3, label="measured (cycle 2, not fitted)")
    a1.plot(pm, 1e3 * pred, "-", lw=1.2, label="fitted rig's prediction")
    a1.set_xlabel("measured pressure [bar]")
    a1.set_ylabel("stroke [mm]")
    a1.set_title("validation")
    a1.legend(fontsize=8)
    for j, (lab, r) in enumerate(runs.items()):
        a2.plot(r.signals["t"], 1e3 * r.signals["y"], color=f"C{j}",
                label=f"{lab}: IAE {1e3 * r.metrics['iae']:.3g} mm s")
    r0 = next(iter(runs.values()))
    a2.plot(r0.signals["t"], 1e3 * r0.signals["setpoint"], "k--", lw=0.8, label="set-point")
    a2.set_xlabel("t [s]")
    a2.set_ylabel("stroke [mm]")
    a2.set_title(f"closed loop on the fitted rig ({m.plant})")
    a2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(rep.out_dir / "real_rig.png", dpi=110)
    rep.files["real_rig"] = "real_rig.png"
    rep.files["real_rig_fitted"] = fitted_path.name
    pos = val["signals"]["position"]
    loops = val["loops"]["cycle 2"]["3bar"]
    pr = m.projection
    est_rows = "\n".join(f"| `{k}` | {v:.5g} | {fit.stderr[k]:.2g} | {fit.verdicts[k]} |" for k, v in fit.estimates.items())
    facts = {"fit_s": t_fit, "tune_s": t_tune, "fit_nrmse": {k: v["nrmse"] for k, v in fit.signals.items()},
             "validation_position_nrmse": pos["nrmse"], "validation_pressure_nrmse": val["signals"]["pressure"]["nrmse"],
             "loop_3bar_m": loops, "trusted": not fit.problems(), "projection_rms_m": pr.get("rms_m"),
             "projection_max_m": pr.get("max_m"), "own_gains": own, "tuned_gains": tuned,
             "iae_own": runs["the set's gains"].metrics["iae"], "iae_tuned": runs["tuned"].metrics["iae"],
             "overshoot_tuned_pct": runs["tuned"].metrics["overshoot_pct"], "budget": budget, "plant": m.plant,
             "optimizer": DEFAULT, "random_2048_best": {"gains": best_rnd, "iae": float(sweep.cost[jbest]),
                                                          "wall_s": t_sweep}}
    rep.facts["real_rig"] = facts
    rep.timings_s["real_rig"] = time.perf_counter() - t0
    g = ", ".join(f"{k} = {v:.4g}" for k, v in tuned.items())
    text = (
        title
        + f"A Festo DMSP-10-250 on a proportional pressure regulator, measured by its own lab (`{stair.name}`; "
        "`examples/real/dmsp10-regulator/`). The recordings, not pamtune's simulator, are the truth here.\n\n"
        f"1. **Fit** (`pamtune fit dynamic REC --config examples/real/dmsp10-regulator/rig.toml --part cycle:1 "
        f"--starts 1 --out {fitted_path.name}`): {fit.n_simulations} replays, {t_fit:.1f} s; stroke nrmse "
        f"{100 * fit.signals['position']['nrmse']:.2f} %, pressure {100 * fit.signals['pressure']['nrmse']:.2f} %; "
        f"{'trusted' if not fit.problems() else 'NOT trusted: ' + '; '.join(fit.problems())}.\n\n"
        "| unknown | estimate | std err | verdict |\n|---|---|---|---|\n" + est_rows + "\n\n"
        f"2. **Validate** on cycle 2, which the fit did not see (`pamtune validate {fitted_path.name} REC --part "
        f"cycle:2`): stroke nrmse **{100 * pos['nrmse']:.2f} %** (max error {1e3 * pos['max_abs']:.2f} mm), pressure "
        f"from the command {100 * val['signals']['pressure']['nrmse']:.2f} %; hysteresis loop at 3 bar "
        f"{1e3 * loops['predicted_m']:.2f} mm predicted vs {1e3 * loops['measured_m']:.2f} mm measured.\n\n"
        f"3. **Map** the fitted rig onto the closed-loop plant `{m.plant}` (`pamtune.rigs.to_plant`: regulator "
        "constants, load and hysteresis copied"
        + (f"; the rig's {pr['rig_model']} muscle projected on the plant's Gaylord + braid muscle, static stroke "
           f"error {1e3 * pr['rms_m']:.2f} mm rms, {1e3 * pr['max_m']:.2f} mm max" if pr else "")
        + "). Not represented: " + ("; ".join(m.not_represented) or "nothing") + ". The muscle's damping is not "
        "identified by a quasi-static recording (the set's value is kept).\n\n"
        f"4. **Tune** (`pamtune tune {fitted_path.name} --budget {budget}`: optimiser {DEFAULT}, {t_tune:.1f} s, bounds "
        f"from the set: " + ", ".join(f"{k} {v[0]:g}-{v[1]:g}" for k, v in bx.items())
        + f"): {g}: IAE {1e3 * runs['tuned'].metrics['iae']:.3g} mm s, overshoot "
        f"{runs['tuned'].metrics['overshoot_pct']:.1f} %, against {1e3 * facts['iae_own']:.3g} mm s "
        f"with the set's gains ({', '.join(f'{k} = {v:g}' for k, v in own.items())}), on a "
        f"{1e3 * float(params['scenario.setpoint']):.0f} mm step. For scale: the best of 2048 log-uniform random "
        f"gain sets in the same box (one batch, {t_sweep:.1f} s) has IAE {1e3 * float(sweep.cost[jbest]):.3g} mm s ("
        + ", ".join(f"{k} = {v:.3g}" for k, v in best_rnd.items()) + "). These gains are tuned for the *fitted* rig; "
        "the rig's creep and the projection error above are what they do not know.\n\n"
        f"![real rig]({rep.files['real_rig']})\n")
    rep.sections.append(text)
