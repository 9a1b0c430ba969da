"""``python -m pamtune.plants.precompile`` (run by ``make demo`` / ``make test``): what it compiles.

Compiling itself is exercised by ``make`` on every CI run (a fresh clone compiles every shipped
configuration there); these checks are the cheap part: which sets share a configuration, the
compile-time key against what :func:`pamtune.plants.simulate_batch` compiles, and bad arguments.
"""
from __future__ import annotations

import pamtune.plants as pl
from pamtune.plants import precompile as PC


def test_shared_configurations_compile_once_and_distinct_ones_each():
    keys = {s: PC.config_key(s, None) for s in pl.available_sets()}
    # the thesis's two sets are one plant with the same switches and controller options
    assert keys["thesis-arm"] == keys["thesis-table1"]
    # the two prescribed-pressure sets differ in a compile-time switch (muscle.force_model)
    assert keys["prescribed-dmsp10"][0] == keys["prescribed-tondu"][0] == "prescribed-pressure"
    assert keys["prescribed-dmsp10"] != keys["prescribed-tondu"]
    others = {k for s, k in keys.items() if s != "thesis-arm"}
    assert len(others) == len(keys) - 1
    # an explicit method is part of the key
    assert PC.config_key("thesis-table1", "rk4") != keys["thesis-table1"]
    assert PC.config_key("thesis-table1", "rk4")[1] == "rk4"


def test_key_follows_the_switches_simulate_batch_compiles():
    p = pl.load("thesis-table1")
    plant = pl.plant_of(p)
    key = PC.config_key("thesis-table1", None)
    assert key[0] == plant.name == "pam-valves"
    assert dict(key[2]) == {k: str(p[k]) for k in plant.switches}
    assert key[1] == p["simulation.method"]


def test_unknown_set_is_refused_with_the_shipped_list(capsys):
    assert PC.main(["no-such-set"]) == 2
    err = capsys.readouterr().err
    assert "no-such-set" in err and "thesis-table1" in err
