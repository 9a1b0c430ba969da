"""Rig valve exhaust (own law, dead time, back pressure) against solve_ivp, and the settle-detector
readings of pamtune.models.regulator.settling_time_reading against closed forms (issue 13)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pamtune.models.regulator import settling_time_reading
from pamtune.rigs.recording import read_recording
from pamtune.rigs.rig import rig_from_dict
from pamtune.rigs.simulate import replay

R, T, P_ATM = 287.058, 293.15, 101325.0
L0, DIAM, ANGLE = 0.155, 0.010, 20.0


def _rig(exhaust: dict, csv: str) -> tuple:
    """A valve rig whose muscle is held at its rest length by a very stiff spring (constant volume)."""
    raw = {"recording": {"kind": "transient", "separator": ",", "header_rows": 1,
                         "columns": {"time": {"column": "t", "unit": "s"}, "valve_fill": {"column": "f", "unit": "-"},
                                     "valve_exhaust": {"column": "e", "unit": "-"},
                                     "pressure": {"column": "p", "unit": "Pa", "reference": "gauge"}}},
           "plant": {"drive": "valves", "outputs": ["pressure"]},
           "muscle": {"model": "gaylord", "rest_length_m": L0, "rest_diameter_m": DIAM, "braid_angle_deg": ANGLE,
                      "braid_stiffness_n_per_m": 1e9},
           "load": {"force_n": 0.0, "stiffness_n_per_m": 1e10},
           "valves": {"supply_pressure_pa": 4e5, "fill_conductance_m3_per_s_pa": 2e-10, "critical_pressure_ratio": 0.3,
                      "dead_time_s": 0.0, **exhaust},
           "sim": {"step_s": 2e-4}}
    rig = rig_from_dict(raw)
    return rig, read_recording(csv, rig.recording)


def _vent_csv(path, p0: float, t_open: float, n: int = 121, dt: float = 0.01) -> str:
    t = np.arange(n) * dt
    rows = ["t,f,e,p"] + [f"{tt:.4f},0,{1 if tt >= t_open - 1e-9 else 0},{p0 if k == 0 else 0.0}"
                          for k, tt in enumerate(t)]
    path.write_text("\n".join(rows) + "\n")
    return str(path)


def _volume() -> float:
    # Gaylord geometry written out (not pamtune's function): L = l0 / cos(angle), n = L sin(angle) / (pi D0)
    L = L0 / math.cos(math.radians(ANGLE))
    n = L * math.sin(math.radians(ANGLE)) / (math.pi * DIAM)
    return L0 * (L * L - L0 * L0) / (4.0 * math.pi * n * n)


def _reference(t_eval, p0, t_open, mdot):
    """solve_ivp of dp/dt = -(R T / V) mdot(p) after the exhaust opens (constant volume, isothermal)."""
    V = _volume()

    def f(t, y):
        return [-(R * T / V) * mdot(y[0]) if t >= t_open else 0.0]

    out = solve_ivp(f, (0.0, t_eval[-1]), [p0 + P_ATM], t_eval=t_eval, rtol=1e-9, atol=1e-3, max_step=1e-3)
    return out.y[0] - P_ATM


@pytest.mark.parametrize("law", ["empirical", "iso6358"])
def test_exhaust_against_back_pressure_matches_solve_ivp(tmp_path, law):
    p0, pb, t_cmd, d = 3.0e5, 1.2e5, 0.1, 0.05
    if law == "empirical":
        m_max, s, dp_ref = 2.5e-4, 1.0, 2.5e5      # its own reference, not the 4 bar supply

        def mdot(p):     # thesis eq. 6.6 as pamtune reads it, against the back pressure, never back
            x = (p - P_ATM - pb) / dp_ref
            return m_max * (1.0 - math.exp(-abs(x) ** s)) if x > 0 else 0.0
        ex = {"exhaust_law": "empirical", "exhaust_max_flow_kg_per_s": m_max, "exhaust_flow_exponent": s,
              "exhaust_reference_pa": dp_ref}
    else:
        C, b = 3e-10, 0.2

        def mdot(p):     # ISO 6358 from REFERENCE.md
            p2 = P_ATM + pb
            if p <= p2:
                return 0.0
            r = p2 / p
            phi = 1.0 if r <= b else math.sqrt(max(1.0 - ((r - b) / (1.0 - b)) ** 2, 0.0))
            return C * 1.185 * p * math.sqrt(293.15 / T) * phi
        ex = {"exhaust_conductance_ratio": C / 2e-10, "exhaust_critical_pressure_ratio": b}
    rig, rec = _rig({**ex, "exhaust_dead_time_s": d, "exhaust_back_pressure_pa": pb},
                    _vent_csv(tmp_path / "v.csv", p0, t_cmd))
    got = replay(rig, rec).signals["pressure"]
    ref = _reference(rec.signals["time"], p0, t_cmd + d, mdot)
    assert np.max(np.abs(got - ref)) < 2e-3 * (p0 - pb)
    # it levels off at the back pressure, not at 0, and never flows back
    assert np.min(got) > pb - 1e-3 * (p0 - pb) and ref[-1] - pb < 0.2 * (p0 - pb)
    # the exhaust's own dead time acts (not the fill valve's 0 s): nothing moves before t_cmd + d
    k = np.searchsorted(rec.signals["time"], t_cmd + d - 1e-9)
    assert np.all(got[:k] == pytest.approx(p0, rel=1e-9))
    assert got[k + 2] < p0 - 1e3


def test_settling_readings_against_closed_forms():
    dt, tau, A, band, N = 0.01, 0.2, 5.0, 0.005, 10
    t = np.arange(0.0, 5.0, dt)
    y = A * (1.0 - np.exp(-t / tau))
    # rate: ma[k] - ma[k-1] = (y[k] - y[k-N]) / N = A e^{-k dt/tau} (e^{N dt/tau} - 1) / N for k >= N
    k = math.ceil(tau / dt * math.log(A * (math.exp(N * dt / tau) - 1.0) / (N * band)))
    assert settling_time_reading(t, y, "rate", N, band) == pytest.approx(k * dt)
    # final, window 1: |y - A| = A e^{-t/tau} <= band from t = tau ln(A / band), to the next sample
    tf = tau * math.log(A / band)
    assert settling_time_reading(t, y, "final", 1, band) == pytest.approx(math.ceil(tf / dt - 1e-9) * dt)
    # deviation: y[k] - ma[k] = A e^{-k dt/tau} (sum_{j<N} e^{j dt/tau} / N - 1)
    g = np.mean(np.exp(np.arange(N) * dt / tau)) - 1.0
    kd = max(N, math.ceil(tau / dt * math.log(A * g / band)))
    assert settling_time_reading(t, y, "deviation", N, band) == pytest.approx(kd * dt)
    # a dead time is not "settled": the rate rule arms only once the reading has moved
    theta = 0.3
    yd = np.where(t >= theta, A * (1.0 - np.exp(-np.maximum(t - theta, 0.0) / tau)), 0.0)
    assert settling_time_reading(t, yd, "rate", N, band) == pytest.approx(k * dt + theta, abs=dt * 1.01)
    assert math.isnan(settling_time_reading(t, np.zeros_like(t), "rate", N, band))
    with pytest.raises(ValueError, match="rule"):
        settling_time_reading(t, y, "two-percent")


def test_second_stage_fit_keeps_what_the_first_said(tmp_path):
    """A fit started from a fitted rig (rig B: exhaust on the vent after the fill valve on the fill)
    recovers its own parameter and keeps the earlier fit's uncertainty, verdicts and problems for
    the parameters it did not re-estimate (so that `tune` and `validate` do not forget them)."""
    from pamtune.rigs.fit import fit_rig

    ex = {"exhaust_law": "empirical", "exhaust_max_flow_kg_per_s": 2.5e-4, "exhaust_flow_exponent": 1.0,
          "exhaust_reference_pa": 3e5, "exhaust_back_pressure_pa": 1e5}
    rig, rec = _rig(ex, _vent_csv(tmp_path / "v.csv", 3.0e5, 0.1, n=61))
    rec.signals["pressure"] = replay(rig, rec).signals["pressure"]          # the truth: m_max 2.5e-4
    start = rig.with_values({"valves.exhaust_max_flow_kg_per_s": 4e-4})
    start.unknowns = {"valves.exhaust_max_flow_kg_per_s": (1e-6, 1e-2), "valves.supply_pressure_pa": (1e5, 8e5),
                      "valves.fill_conductance_m3_per_s_pa": (1e-11, 1e-7)}
    start.fitted = {"recording": "r", "part": "phase:fill",
                    "estimates": {"valves.supply_pressure_pa": 4e5, "valves.exhaust_max_flow_kg_per_s": 4e-4,
                                  "valves.fill_conductance_m3_per_s_pa": 2e-10},
                    "stderr": {"valves.supply_pressure_pa": 2e3, "valves.exhaust_max_flow_kg_per_s": math.inf,
                               "valves.fill_conductance_m3_per_s_pa": 3e-10},
                    "verdicts": {"valves.supply_pressure_pa": "identified",
                                 "valves.exhaust_max_flow_kg_per_s": "not identifiable from this recording (no effect)",
                                 "valves.fill_conductance_m3_per_s_pa": "not identifiable from this recording"},
                    "correlations": {}, "trusted": False,
                    "problems": ["valves.exhaust_max_flow_kg_per_s is not identifiable from this recording: 0.0004 +- inf",
                                 "valves.fill_conductance_m3_per_s_pa is not identifiable from this recording: 2e-10 +- 3e-10"]}
    f = fit_rig(start, rec, part="phase:vent", names=["valves.exhaust_max_flow_kg_per_s"], n_starts=1)
    assert f.estimates["valves.exhaust_max_flow_kg_per_s"] == pytest.approx(2.5e-4, rel=1e-3)
    t = f.rig.fitted
    assert t["stderr"]["valves.supply_pressure_pa"] == 2e3                     # kept from the first stage
    assert math.isfinite(t["stderr"]["valves.exhaust_max_flow_kg_per_s"])     # re-estimated: its own
    assert t["problems"] == ["earlier fit (phase:fill): valves.fill_conductance_m3_per_s_pa is not identifiable "
                             "from this recording: 2e-10 +- 3e-10"]
    assert t["trusted"] is False and f.to_dict()["trusted"] is False
    assert [s["part"] for s in t["stages"]] == ["phase:fill", "phase:vent"]
