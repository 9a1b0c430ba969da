"""`pamtune plot` of a sweep (issue 10 item 19): an IAE map on a log colour scale by default with a
colour bar that names the unit, and `--study runs.db` spelled as `pamtune tune --study` takes it."""
from __future__ import annotations

import json

import numpy as np
import pytest

import pamtune
from pamtune.sweep import SweepSettings, coarse_map, open_map, parse_grid, run_sweep


@pytest.fixture(scope="module")
def p():
    return pamtune.load_params("thesis-table1").replace({"scenario.duration_s": 0.3})


@pytest.fixture(scope="module")
def store(p, tmp_path_factory):
    out = tmp_path_factory.mktemp("plot") / "m.zarr"
    run_sweep(p, SweepSettings(parse_grid("kp=0:1000:250,ki=0:600:300,kd=1")), str(out), progress=False)
    return out


def _main(capsys, *args):
    from pamtune.cli import main
    capsys.readouterr()
    rc = main(list(args))
    o = capsys.readouterr()
    return rc, o.out, o.err


def _mesh_and_bar(fig):
    from matplotlib.collections import QuadMesh
    mesh = next(c for ax in fig.axes for c in ax.collections if isinstance(c, QuadMesh))
    return mesh, fig.axes[-1].get_ylabel()


def test_iae_map_defaults_to_log_scale_with_unit(store):
    from matplotlib.colors import LogNorm
    m = open_map(store)
    assert m.default_log() and m.value_label() == "IAE [m s]" and m.axis_label("kp") == "kp [1/m]"
    fig = m.plot()
    mesh, label = _mesh_and_bar(fig)
    assert isinstance(mesh.norm, LogNorm)                       # before: Normalize (linear, uniformly dark)
    assert "IAE [m s]" in label and "log scale" in label
    assert fig.axes[0].get_xlabel() == "kp [1/m]" and fig.axes[0].get_ylabel() == "ki [1/(m s)]"
    mesh, label = _mesh_and_bar(m.plot(log=False))
    assert not isinstance(mesh.norm, LogNorm) and "log" not in label


def test_non_integral_small_range_stays_linear(p):
    m = coarse_map(p, kp=[200.0, 400.0], ki=[0.0, 100.0], kd=1.0, objective="overshoot")
    m.values = np.array([[1.0, 2.0], [3.0, 4.0]])
    assert not m.default_log() and m.value_label() == "overshoot [%]"


def test_cli_plot_takes_the_tune_study_spelling(p, store, tmp_path, capsys):
    pytest.importorskip("optuna")
    from pamtune.study import tune
    db = tmp_path / "runs.db"
    res = tune(p, objective="iae", optimizer="random", budget=6, batch=6, seed=1,
               bounds={"kp": (0, 1000), "ki": (0, 600), "kd": (0, 5)}, storage=str(db))
    png = tmp_path / "m.png"
    rc, out, err = _main(capsys, "plot", str(store), "--study", str(db), "--out", str(png), "--json")
    assert rc == 0, out + err                        # before: "Could not parse SQLAlchemy URL"
    assert png.stat().st_size > 5000 and json.loads(out)["out"] == str(png)
    rc, out, err = _main(capsys, "plot", str(store), "--study", str(db), "--study-name", "nope",
                         "--out", str(png))
    assert rc == 2 and "--study-name" in err and res.study_name in err
    missing = tmp_path / "missing.db"
    rc, out, err = _main(capsys, "plot", str(store), "--study", str(missing), "--out", str(png))
    assert rc == 2 and "--study" in err and not missing.exists()      # no empty database created


def test_cli_plot_of_an_unfinished_sweep_warns_in_one_line(p, tmp_path, capsys):
    out = tmp_path / "part.zarr"
    run_sweep(p, SweepSettings(parse_grid("kp=0:1000:250,ki=0:600:300,kd=1"), chunk=3), str(out), progress=False,
              max_chunks=1)
    rc, o, err = _main(capsys, "plot", str(out), "--out", str(tmp_path / "part.png"))
    assert rc == 0 and "4 of 5 chunks not computed yet" in err and "Warning" not in err
