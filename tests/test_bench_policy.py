"""A learned policy on the bench: sent as arrays over the real loopback server, run by the same
loop and safety limits as the PID (its commands replayed from the recording by the numpy policy),
and tuned by a virtual-bench study as tune tunes gains."""
from __future__ import annotations

import numpy as np

from pamtune.bench import protocol as pr
from pamtune.bench.client import BenchClient, OfflineBenchEvaluator
from pamtune.control.policy import Policy, spec_for
from pamtune.params import load_params

from test_bench_loopback import SECRET, cleanup, start, write_config  # noqa: F401


def _policy(params, seed: int = 0, boost: float = 1.0) -> Policy:
    import pamtune.plants as pl
    p = pl.load(params)
    spec = spec_for(p)
    w = spec.initial(boost * float(p["controller.kp"]), float(p["controller.ki"]), float(p["controller.kd"]),
                     seed=seed)
    a = spec.unflatten(w)
    a["w3"][:] = np.random.default_rng(seed).normal(0, 0.3, a["w3"].shape)
    return Policy(spec, w)


def test_loopback_server_runs_a_policy_within_the_duty_limit(tmp_path, cleanup):  # noqa: F811
    cfg = write_config(tmp_path, duration=0.5, duty_max=0.5)
    sec = tmp_path / "secret"
    sec.write_bytes(SECRET)
    srv = start(cleanup, cfg, tmp_path / "state", 0, secret=sec)
    pol = _policy(str(cfg), boost=20.0)   # a command far beyond the duty limit at the step
    with BenchClient(srv.url, secret=SECRET, timeout_s=20.0) as c:
        res = c.run_trial("pol-1", {"kp": 300.0, "ki": 200.0, "kd": 5.0}, [(0.0, 0.02)], 0.5, timeout_s=60.0,
                          policy=pol)
        # the same trial id with other weights is another request
        other = Policy(pol.spec, pol.weights + 0.01)
        try:
            c.submit("pol-1", {"kp": 300.0, "ki": 200.0, "kd": 5.0}, [(0.0, 0.02)], 0.5, policy=other)
            conflict = None
        except Exception as exc:   # noqa: BLE001 - the refusal's code is checked
            conflict = getattr(exc, "code", None)
    assert res["status"] == "ok", res
    tr = res["trajectory"]
    u = np.array(tr["u"])
    assert np.max(u) > 0.5 and np.max(tr["duty_fill"]) <= 0.5 + 1e-12   # clamped by the same limit
    # the numpy policy on the recorded measurements gives the recorded commands exactly
    p = load_params(str(cfg))
    ctl = pol.controller(derivative_filter_s=p["controller.derivative_filter_s"], derivative=p["controller.derivative"])
    ref = [ctl.update(sp, y, dt, pp) for sp, y, dt, pp in zip(tr["setpoint"], tr["y"], tr["dt"], tr["pressure_pa"])]
    np.testing.assert_array_equal(np.array(ref), u)
    assert conflict == "conflict"
    assert srv.stop()["counters"]["experiments"] == 1


def test_policy_request_is_validated():
    pol = _policy("thesis-table1")
    body = {"trial_id": "x", "gains": {"kp": 1.0, "ki": 0.0, "kd": 0.0}, "profile": [[0.0, 0.02]],
            "duration_s": 1.0, "policy": pol.to_message()}
    pr.validate(body, pr.BODIES["run"], "body.")
    bad = dict(body, policy={"spec": pol.spec.to_json(), "weights": [0.0] * 3})
    try:
        pr.validate(bad, pr.BODIES["run"], "body.")
        raise AssertionError("a policy of the wrong length was accepted")
    except pr.ProtocolError as exc:
        assert "weights" in exc.message
    # a PID request keeps its digest (no policy key)
    pid = {k: v for k, v in body.items() if k != "policy"}
    assert pr.request_digest(pid) != pr.request_digest(body)


def test_virtual_bench_study_tunes_a_policy(tmp_path):
    from pamtune.study.runner import Study

    p = tmp_path / "m.toml"
    p.write_text('base = "thesis-table1"\n[scenario]\nduration_s = 0.4\n[bench]\nrate_hz = 200.0\ny_min = -0.02\n'
                 'y_max = 0.06\nreset_min_s = 0.2\nrest_window_s = 0.1\n[bench.virtual]\nsensor = "capacitive"\n')
    params = load_params(str(p))
    pol = _policy(str(p))
    ev = OfflineBenchEvaluator(params, "iae", seed=1, policy=(pol.spec, pol.weights))
    st = Study(ev, {nm: (-0.2, 0.2) for nm in ev.names}, optimizer="random", budget=3, batch=1, seed=0,
               study_name="bench-policy")
    res = st.run()
    costs = res.history[1]
    assert costs.shape == (3,) and np.all(np.isfinite(costs)) and np.all(costs > 0)
    assert len(set(costs.tolist())) == 3   # three different policies ran
    assert all(r["request"]["policy"]["weights"] != pol.to_message()["weights"] for r in ev.last_results)
