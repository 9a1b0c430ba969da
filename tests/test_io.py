"""pamtune.io: the one TOML/JSON writer and its NaN/inf convention round-trip through the standard
library's readers (tomllib, json)."""
from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest

from pamtune.io import dumps_json, dumps_toml, loads_json, read_json, toml_value, write_json, write_toml


def _same(a, b) -> bool:
    """Equality with NaN == NaN, recursively."""
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == b
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and a == b


DOC = {
    "title": 'a "quoted" name\\ with\nnewline\tand tab',
    "n": 3,
    "flag": True,
    "meta": {"nan": math.nan, "inf": math.inf, "minus_inf": -math.inf, "tiny": 5e-324, "third": 1 / 3,
             "np_float": np.float64(0.1), "np_int": np.int64(7), "np_bool": np.bool_(False),
             "list": [1.0, math.nan, -math.inf], "array": np.array([0.5, math.inf]),
             "inline_pairs": [[0.0, 1.0], [2.0, math.inf]],
             "sub": {"muscle.damping_n_s_per_m": 1e2, "deep": {"x": -0.0}}},
    "entry": [{"y_from": 0.0, "cost": math.inf}, {"y_from": 0.01, "cost": 2.5}],
}

EXPECTED = {
    "title": 'a "quoted" name\\ with\nnewline\tand tab',
    "n": 3,
    "flag": True,
    "meta": {"nan": math.nan, "inf": math.inf, "minus_inf": -math.inf, "tiny": 5e-324, "third": 1 / 3,
             "np_float": 0.1, "np_int": 7, "np_bool": False,
             "list": [1.0, math.nan, -math.inf], "array": [0.5, math.inf],
             "inline_pairs": [[0.0, 1.0], [2.0, math.inf]],
             "sub": {"muscle.damping_n_s_per_m": 100.0, "deep": {"x": -0.0}}},
    "entry": [{"y_from": 0.0, "cost": math.inf}, {"y_from": 0.01, "cost": 2.5}],
}


def test_toml_round_trips_through_tomllib(tmp_path):
    text = dumps_toml(DOC, header="pamtune test\nsecond line")
    assert text.startswith("# pamtune test\n# second line\n")
    back = tomllib.loads(text)
    assert _same(back, EXPECTED), text
    assert math.copysign(1.0, back["meta"]["sub"]["deep"]["x"]) == -1.0   # -0.0 keeps its sign
    p = write_toml(DOC, tmp_path / "x.toml")
    assert _same(tomllib.loads(p.read_text()), EXPECTED)


def test_toml_values_follow_the_convention():
    assert [toml_value(v) for v in (math.nan, math.inf, -math.inf, None)] == ["nan", "inf", "-inf", "nan"]
    assert toml_value(0.1) == "0.1" and toml_value(True) == "true" and toml_value(np.int32(4)) == "4"
    with pytest.raises(TypeError):
        toml_value(object())


def test_json_is_strict_and_round_trips(tmp_path):
    text = dumps_json(DOC)

    def no_constants(c):
        raise AssertionError(f"bare {c} token in strict JSON")

    raw = json.loads(text, parse_constant=no_constants)   # the standard reader, strict
    assert raw["meta"]["nan"] is None and raw["meta"]["inf"] == "inf" and raw["meta"]["minus_inf"] == "-inf"
    assert raw["meta"]["list"] == [1.0, None, "-inf"]
    assert _same(loads_json(text, null_as_nan=True), EXPECTED)
    assert loads_json(text)["meta"]["nan"] is None                 # null stays "no value" unless asked
    p = write_json(DOC, tmp_path / "x.json")
    assert _same(read_json(p, null_as_nan=True), EXPECTED)
    # files written before the convention (Python's NaN/Infinity tokens) still read
    assert _same(loads_json('{"a": NaN, "b": -Infinity}'), {"a": math.nan, "b": -math.inf})


def test_cli_json_and_param_files_use_the_convention(tmp_path, capsys):
    """print_json (every --json) and a parameter set's TOML go through the same writer."""
    from pamtune import load_params
    from pamtune.cli._common import print_json
    from pamtune.params.spec import FIELDS

    print_json({"cost": math.nan, "t98": math.inf, "v": np.float32(1.5)})
    assert json.loads(capsys.readouterr().out) == {"cost": None, "t98": "inf", "v": 1.5}
    p = load_params("thesis-table1")
    path = tmp_path / "set.toml"
    path.write_text(p.to_toml())
    q = load_params(str(path))
    assert all(_same(p[f.key], q[f.key]) for f in FIELDS)
