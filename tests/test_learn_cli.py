"""``pamtune learn``: JSON with both controllers on the same scenario set, a policy file whose
scores a fresh simulation reproduces, resume without re-evaluation, pamtune.optim optimisers."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

import pamtune.plants as pl
from pamtune.control.policy import load
from pamtune.study.learn import ScenarioEvaluator, learn, scenario_draws

CFG = """base = "regulator-dmsp10"
[scenario]
duration_s = 0.3
[robust]
samples = 3
seed = 5
[robust.uncertainty]
"scenario.setpoint" = ["uniform", 0.01, 0.03]
"load.mass_kg" = ["uniform", 24.0, 36.0]
"""


def _run(capsys, *args):
    """``pamtune learn ARGS`` in this process (the first call of the test runs in a subprocess)."""
    from types import SimpleNamespace

    from pamtune.cli import main

    capsys.readouterr()
    rc = main(["learn", *args])
    o = capsys.readouterr()
    return SimpleNamespace(returncode=rc, stdout=o.out, stderr=o.err)


def test_learn_cli_json_policy_file_and_resume(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text(CFG)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "pamtune", "learn", str(cfg), "--budget", "12", "--out", str(out),
                        "--json"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    for k in ("policy", "pid"):
        assert d[k]["iae"] > 0 and d[k]["ci95"][0] <= d[k]["iae"] <= d[k]["ci95"][1]
        assert len(d[k]["per_scenario"]) == 3 and "switches_per_s" in d[k]
    assert d["budget"]["simulations_each"] == 36
    pc = d["paired"]["set"]
    r = np.array(d["policy"]["per_scenario"]) / np.array(d["pid"]["per_scenario"]) - 1
    assert abs(pc["relative_iae_change"] - r.mean()) < 1e-12 and pc["wins"] == int((r < 0).sum())
    assert d["scenarios"]["uncertainty"]["load.mass_kg"] == ["uniform", 24.0, 36.0]
    # the saved policy, simulated afresh on the config's scenarios, gives the reported IAEs
    pol = load(out / "policy.npz")
    p = pl.load(str(cfg))
    S = scenario_draws(p)
    b = pl.simulate_batch(p, inputs=S["inputs"], n=3, policy=pol, objective="iae", seed=S["seed"], count_switches=True)
    np.testing.assert_allclose(b.cost, d["policy"]["per_scenario"], rtol=1e-12)
    g = d["pid"]["gains"]
    b = pl.simulate_batch(p, inputs={**S["inputs"], **{k: np.full(3, v) for k, v in g.items()}}, n=3,
                          objective="iae", seed=S["seed"], count_switches=True)
    np.testing.assert_allclose(b.cost, d["pid"]["per_scenario"], rtol=1e-12)
    assert (out / "report.md").exists() and (out / "responses.png").stat().st_size > 1000
    # a second run without --resume refuses; with --resume and a larger budget it extends the studies
    r = _run(capsys, str(cfg), "--budget", "12", "--out", str(out), "--json")
    assert r.returncode == 2 and "--resume" in r.stdout
    r = _run(capsys, str(cfg), "--budget", "18", "--out", str(out), "--json", "--resume")
    assert r.returncode == 0, r.stderr
    import optuna
    n = {s.study_name: s.n_trials for s in optuna.get_all_study_summaries(f"sqlite:///{out / 'study.db'}")}
    assert sorted(n.values()) == [18, 18]
    assert json.loads(r.stdout)["policy"]["iae"] <= d["policy"]["iae"]


def test_learn_with_a_pamtune_optimizer_improves_on_its_start():
    p = pl.load("regulator-dmsp10", {"scenario.duration_s": 0.3})
    S = scenario_draws(p, {"samples": 2, "seed": 1, "uncertainty": {"load.mass_kg": ["uniform", 25.0, 35.0]}})
    res = learn(p, S, optimizer="ncma", budget=24, pid=False)
    assert res.scores["policy"]["iae"] <= res.scores["policy_start"]["iae"]
    assert "pid" not in res.scores
    ev = ScenarioEvaluator(p, S, "mlp", res.policy.spec, res.policy.weights)
    # the evaluator's cost at delta = 0 is the policy's mean IAE over the set
    assert abs(ev.evaluate(np.zeros((1, res.policy.spec.n_weights)), ["t"]).costs[0]
               - res.scores["policy"]["iae"]) < 1e-15


def test_switch_penalty_acts_and_json_reports_both_rates(tmp_path, capsys):
    """The penalised cost is IAE x (1 + w max(0, s/s_ref - 1)) of an independent simulation; the
    CLI's JSON gives IAE and switches/s of both controllers, their paired changes and the verdict,
    and the saved policy's switching agrees with a fresh simulation."""
    from pamtune.study.learn import switch_penalised

    cfg = tmp_path / "c.toml"
    cfg.write_text(CFG)
    p = pl.load(str(cfg))
    S = scenario_draws(p)
    n = int(S["samples"])
    X = np.array([[16.0, 400.0, 1.8], [60.0, 2000.0, 6.0]])   # a mild and an aggressive gain set
    iae, sw = [], []
    for x in X:
        b = pl.simulate_batch(p, inputs={**S["inputs"], **{k: np.full(n, v) for k, v in zip(("kp", "ki", "kd"), x)}},
                              n=n, objective="iae", seed=S["seed"], count_switches=True)
        iae.append(float(np.mean(b.cost)))
        sw.append(float(np.mean(b.metrics["switches_per_s"])))
    lo, hi = int(np.argmin(sw)), int(np.argmax(sw))
    assert sw[hi] > sw[lo]   # the two gain sets switch differently: the penalty has something to act on
    ev = ScenarioEvaluator(p, S, "pid", switch_penalty=2.0, switch_ref_per_s=sw[lo])
    c = ev.evaluate(X, ["a", "b"]).costs
    np.testing.assert_allclose(c[lo], iae[lo], rtol=1e-12)           # at the reference: the IAE alone
    np.testing.assert_allclose(c[hi], iae[hi] * (1 + 2.0 * (sw[hi] / sw[lo] - 1)), rtol=1e-12)
    assert c[hi] > iae[hi]
    # same IAE, more switches: worse; IAE alone with w = 0
    assert np.all(np.diff(switch_penalised(1.0, [50.0, 100.0, 150.0], 2.0, 100.0)) >= [0, 0.99])
    assert switch_penalised(3.0, 1e3, 0.0, 1.0) == 3.0

    out = tmp_path / "out"
    r = _run(capsys, str(cfg), "--budget", "6", "--switch-penalty", "5", "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    ob = d["objective"]
    assert ob["switch_penalty"] == 5 and ob["switch_ref"] == "pid"
    assert ob["switch_ref_per_s"] == d["pid"]["switches_per_s"]
    pol, pid = d["policy"], d["pid"]
    assert abs(pol["cost"] - pol["iae"] * (1 + 5 * max(0.0, pol["switches_per_s"] / ob["switch_ref_per_s"] - 1))) \
        < 1e-12 * pol["cost"]
    for where, a, b in (("set", pol, pid), ("heldout", d["policy_heldout"], d["pid_heldout"])):
        pc = d["paired"][where]
        ds = np.array(a["switches_per_scenario"]) - np.array(b["switches_per_scenario"])
        assert abs(pc["switches_change_per_s"] - ds.mean()) < 1e-9
        assert pc["switches_change_ci95"][0] <= pc["switches_change_per_s"] <= pc["switches_change_ci95"][1]
        assert pc["meets"]["both"] == (pc["ci95"][1] < 0 and ds.mean() <= 0)
    polf = load(out / "policy.npz")
    b = pl.simulate_batch(p, inputs=S["inputs"], n=n, policy=polf, objective="iae", seed=S["seed"],
                          count_switches=True)
    np.testing.assert_allclose(b.metrics["switches_per_s"], pol["switches_per_scenario"], rtol=1e-12)
    np.testing.assert_allclose(b.cost, pol["per_scenario"], rtol=1e-12)
    # the reference needs a tuned PID
    r = _run(capsys, str(cfg), "--budget", "6", "--switch-penalty", "5", "--no-pid", "--out", str(tmp_path / "o2"))
    assert r.returncode == 2 and "--switch-ref" in r.stderr
