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
