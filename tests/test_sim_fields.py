"""Every per-instance field counts: a batch with one field varied equals one-by-one runs of
``ParameterSet.replace`` (issue 10 item 1), for every kernel field of every shipped set; inputs
that the kernel could not honour are rejected with a clear error."""
import math

import numpy as np
import pytest

import pamtune
from pamtune.errors import ConfigError
from pamtune.params.spec import KERNEL_FIELDS
from pamtune.sim import simulate_batch
from pamtune.sim.pack import LOAD_FIELDS

SETS = {"thesis-table1": 0.12, "thesis-arm": 0.3}   # duration [s] of each run (the arm's PID runs at 30 Hz)


def _values(p, f):
    """Two valid values of field ``f`` near the set's own, inside its bounds and the cross-checks."""
    v = float(p[f.key])
    if f.key == "scenario.step_time_s":
        return [0.01, 0.03]
    if f.key == "sensor.noise_std":
        return [0.5e-3 * p.unit_scale, 2e-3 * p.unit_scale]
    if f.key == "sensor.quantisation":
        return [0.2e-3 * p.unit_scale, 1e-3 * p.unit_scale]
    if f.key in ("load.initial_position_m",):
        return [v - 2e-3, v + 3e-3]
    if f.key.endswith("_deg"):
        return [v - 3.0, v + 4.0]
    if f.key == "muscle.initial_length_m":
        return [v * 0.99, v * 1.01]
    if f.key == "muscle.rest_length_m":
        return [v * 0.98, v * 1.02]
    if f.key == "muscle.thread_length_m":
        return [v * 1.02, v * 1.05]
    if f.key == "controller.output_limit":
        return [0.5, 0.8]
    if f.key == "valve.critical_pressure_ratio":
        return [0.3, 0.5]
    if f.key == "controller.setpoint_weight":
        return [0.5, 0.8]
    if v == 0.0:
        hi = f.hi if f.hi is not None else 1.0
        base = {"controller.derivative_filter_s": 2e-3}.get(f.key, min(hi, 0.1))
        return [base, base * 0.5]
    out = [v * 0.8, v * 1.25]
    return [min(max(x, f.lo if f.lo is not None else -math.inf), f.hi if f.hi is not None else math.inf) for x in out]


def _cases():
    for name in SETS:
        load = pamtune.load_params(name)["load.type"]
        other = {k for loads, keys in LOAD_FIELDS.items() if loads != load for k in keys}
        for f in KERNEL_FIELDS:
            if f.key not in other:
                yield name, f


@pytest.mark.parametrize("name,field", list(_cases()), ids=lambda x: getattr(x, "key", x))
def test_batch_equals_one_by_one_for_every_per_instance_field(name, field):
    p = pamtune.load_params(name)
    vals = _values(p, field)
    dur = SETS[name]
    seeds = np.array([7, 8], dtype=np.uint64)   # noise streams by instance, not by batch position
    batch = simulate_batch(p, duration_s=dur, record=5, inputs={field.key: np.array(vals)}, seeds=seeds)
    for i, v in enumerate(vals):
        one = simulate_batch(p.replace({field.key: v}), duration_s=dur, record=5, n=1, seeds=seeds[i:i + 1])
        np.testing.assert_array_equal(batch.data[i], one.data[0], err_msg=f"{field.key} = {v}")
        np.testing.assert_array_equal(batch.trajectories[i], one.trajectories[0], err_msg=f"{field.key} = {v}")


def test_issue_repro_per_instance_mass_is_not_flat():
    b = simulate_batch("thesis-table1", kp=778.2, ki=33.0, kd=16.2, inputs={"load.mass_kg": [0.1, 0.5, 2.0]},
                       objective="iae", duration_s=1.0)
    assert len(set(b.cost.tolist())) == 3
    for i, m in enumerate([0.1, 0.5, 2.0]):
        one = pamtune.simulate(pamtune.load_params("thesis-table1").replace({"load.mass_kg": m}),
                               kp=778.2, ki=33.0, kd=16.2, duration_s=1.0)
        assert one.metrics["iae"] == b.cost[i]


def test_fields_of_the_other_load_are_rejected():
    with pytest.raises(ConfigError, match="load.inertia_kg_m2.*mass_spring"):
        simulate_batch("thesis-table1", duration_s=0.01, inputs={"load.inertia_kg_m2": [0.1, 0.2]})
    with pytest.raises(ConfigError, match="load.mass_kg.*arm"):
        simulate_batch("thesis-arm", duration_s=0.01, inputs={"load.mass_kg": [0.1, 0.2]})


def test_per_instance_cross_field_constraints_are_checked_like_replace():
    p = pamtune.load_params("thesis-table1")
    with pytest.raises(ConfigError, match="muscle.initial_length_m"):
        p.replace({"muscle.initial_length_m": 0.15})
    with pytest.raises(ConfigError, match="muscle.initial_length_m.*instance 1"):
        simulate_batch(p, duration_s=0.01, inputs={"muscle.initial_length_m": [0.127, 0.15]})
    with pytest.raises(ConfigError, match="muscle.initial_length_m.*zero-force"):
        simulate_batch(p, duration_s=0.01, inputs={"muscle.thread_length_m": [0.145, 0.3]})
