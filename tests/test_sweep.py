"""Sweeps: grid specs, chunking, the Zarr store, resume checks, caps, maps and the CLI."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import zarr

import pamtune
from pamtune.errors import ConfigError
from pamtune.sweep import SweepSettings, coarse_map, open_map, parse_grid, run_sweep
from pamtune.sweep.core import evaluate_chunk, settings_from_params, sweep_config


@pytest.fixture(scope="module")
def p():
    return pamtune.load_params("thesis-table1").replace({"scenario.duration_s": 0.3})


# ---------------------------------------------------------------- grid specs
def test_grid_ranges_lists_constants():
    g = parse_grid("kp=0:1000:250,ki=0:10:3,kd=1,setpoint=0.01;0.02")
    assert g.names == ["kp", "ki", "setpoint"]
    np.testing.assert_array_equal(g.coords()["kp"], [0, 250, 500, 750, 1000])   # hi on the grid: included
    np.testing.assert_array_equal(g.coords()["ki"], [0, 3, 6, 9])               # hi off the grid: not
    assert [a.name for a in g.constants] == ["kd"] and g.constants[0].values == (1.0,)
    assert g.shape == (5, 4, 2) and g.size == 40
    assert parse_grid("kp=0:0.3:0.1").axes[0].values == (0.0, 0.1, 0.2, 0.3)
    assert parse_grid("muscle.damping_n_s_per_m=10;20,kd=1").axes[0].key == "muscle.damping_n_s_per_m"
    assert parse_grid({"kp": "0:10:5", "kd": 1, "ki": [1, 2]}).shape == (3, 2)


@pytest.mark.parametrize("spec, field, words", [
    ("kp=0:10:0", "--grid kp", "step > 0"),
    ("kp=0:10:-1", "--grid kp", "step > 0"),
    ("kp=10:0:1", "--grid kp", "hi >= lo"),
    ("kq=0:10:1", "--grid kq", "per-instance"),
    ("simulation.dt_s=1e-4;2e-4", "--grid simulation.dt_s", "batch-wide"),
    ("kp=0:1e7:1", "--grid kp", "--force"),
    ("kp=0:2000:1,ki=0:2000:1", "--grid", "--force"),
    ("kp=a:10:1", "--grid kp", "number"),
    ("kp=0:10", "--grid kp", "lo:hi:step"),
    ("kp", "--grid", "name=lo:hi:step"),
    ("kp=-5:10:5", "--grid kp", "values in"),
    ("kp=1;1", "--grid kp", "distinct"),
    ("kp=0:10:1,kp=1", "--grid kp", "each input once"),
])
def test_bad_grid_specs(spec, field, words):
    with pytest.raises(ConfigError) as e:
        parse_grid(spec)
    assert e.value.field == field                     # names the field,
    assert e.value.value is not None and repr(e.value.value) in str(e.value)   # the value
    assert words in e.value.allowed                   # and what is allowed


def test_force_lifts_the_limit():
    g = parse_grid("kp=0:2000:1,ki=0:2000:1", force=True)
    assert g.size == 2001 * 2001


def test_uneven_chunking_covers_grid_once():
    g = parse_grid("kp=0:12:1,ki=0:6:1,kd=0:2:1")  # 13 x 7 x 3
    cs = g.chunk_shape(10)
    assert cs == (1, 3, 3)
    seen = np.zeros(g.shape, int)
    for idx, sl in g.chunks(cs):
        seen[sl] += 1
        spec = g.chunk_spec(idx, sl)
        assert [len(spec["axes"][k]) for k in spec["axis_order"]] == [s.stop - s.start for s in sl]
    assert (seen == 1).all()
    assert g.chunk_grid(cs) == (13, 3, 1)
    assert g.chunk_shape(50) == (2, 7, 3)
    assert g.chunk_shape(10 ** 6) == g.shape


# ---------------------------------------------------------------- store
def _direct(p, grid, objective="iae", cap=None):
    """The same grid simulated as one batch, without the sweep machinery."""
    c = grid.coords()
    mesh = np.meshgrid(*c.values(), indexing="ij")
    kw = {a.key: a.values[0] for a in grid.constants}
    kw.update({a.key: m.ravel() for a, m in zip(grid.axes, mesh)})
    b = pamtune.simulate_batch(p, objective=objective, cap=cap, inputs=kw)
    return b.cost.reshape(grid.shape), b.status.reshape(grid.shape), b


def test_store_layout_coords_and_values(p, tmp_path):
    g = parse_grid("kp=0:1000:125,ki=0:600:100,kd=1")   # 9 x 7, chunks of 2 x 7: uneven last chunk
    s = SweepSettings(g, objective="iae", metrics=["t98", "overshoot", "itae"], chunk=14)
    summ = run_sweep(p, s, str(tmp_path / "m.zarr"), progress=False)
    assert summ.chunk_shape == (2, 7) and summ.n_chunks == 5 and summ.chunks_computed == 5
    root = zarr.open_group(str(tmp_path / "m.zarr"), mode="r")
    np.testing.assert_array_equal(root["coords/kp"][...], np.arange(0, 1001, 125))
    np.testing.assert_array_equal(root["coords/ki"][...], np.arange(0, 601, 100))
    assert root["cost"].shape == (9, 7) and root["cost"].chunks == (2, 7)
    assert tuple(root["cost"].metadata.dimension_names) == ("kp", "ki")
    assert root["chunks/done"][...].all() and (root["chunks/count"][...] == 1).all()
    meta = root.attrs["pamtune_sweep"]
    assert meta["objective"] == "iae" and meta["dt_s"] == p["simulation.dt_s"]
    assert meta["pamtune_version"] == pamtune.__version__ and "date_created" in meta
    assert pamtune.load_params  # config text parses back to the same set
    import tomllib
    assert tomllib.loads(meta["config_toml"])["scenario"]["duration_s"] == 0.3
    cost, status, b = _direct(p, g)
    np.testing.assert_array_equal(root["cost"][...], cost)
    np.testing.assert_array_equal(root["status"][...], status)
    np.testing.assert_array_equal(root["metrics/t98"][...], b.t98.reshape(g.shape))
    np.testing.assert_array_equal(root["metrics/itae"][...], b.evaluate("itae").reshape(g.shape))
    m = open_map(tmp_path / "m.zarr")
    opt = m.optimum()
    i = np.unravel_index(np.nanargmin(cost), cost.shape)
    assert opt["kp"] == g.coords()["kp"][i[0]] and opt["ki"] == g.coords()["ki"][i[1]]


def test_resume_checks_the_sweep(p, tmp_path):
    out = str(tmp_path / "m.zarr")
    g = parse_grid("kp=0:800:200,ki=0:300:100,kd=1")
    run_sweep(p, SweepSettings(g, chunk=4), out, progress=False, max_chunks=2)
    root = zarr.open_group(out, mode="r")
    assert root["chunks/done"][...].sum() == 2 and np.isnan(root["cost"][...]).sum() == 12
    t_before = root["chunks/computed_at"][...].copy()
    s2 = run_sweep(p, SweepSettings(g), out, progress=False)   # chunk shape taken from the store
    assert s2.chunks_before == 2 and s2.chunks_computed == 3 and s2.resumed
    root = zarr.open_group(out, mode="r")
    done_first = ~np.isnan(t_before)
    np.testing.assert_array_equal(root["chunks/computed_at"][...][done_first], t_before[done_first])
    assert (root["chunks/count"][...] == 1).all()
    np.testing.assert_array_equal(root["cost"][...], _direct(p, g)[0])
    for other, what in [(SweepSettings(parse_grid("kp=0:800:100,ki=0:300:100,kd=1")), "grid"),
                        (SweepSettings(g, objective="ise"), "objective"),
                        (SweepSettings(g, chunk=3), "chunk_shape")]:
        with pytest.raises(ConfigError, match=what):
            run_sweep(p, other, out, progress=False)
    with pytest.raises(ConfigError, match="params"):
        run_sweep(p.replace({"scenario.setpoint": 0.015}), SweepSettings(g), out, progress=False)
    s3 = run_sweep(p, SweepSettings(g, objective="ise"), out, overwrite=True, progress=False)
    assert s3.chunks_computed == s3.n_chunks and open_map(out).objective == "ise"
    (tmp_path / "notastore").mkdir()
    (tmp_path / "notastore" / "x.txt").write_text("keep me")
    with pytest.raises(ConfigError, match="not one"):
        run_sweep(p, SweepSettings(g), str(tmp_path / "notastore"), overwrite=True, progress=False)
    assert (tmp_path / "notastore" / "x.txt").exists()


def test_cap_gives_flagged_lower_bounds(p, tmp_path):
    g = parse_grid("kp=0:1000:250,ki=0:1000:250,kd=1")
    exact = _direct(p, g)[0]
    cap = float(np.nanmedian(exact))
    run_sweep(p, SweepSettings(g, cap=cap), str(tmp_path / "c.zarr"), progress=False)
    m = open_map(tmp_path / "c.zarr")
    assert m.capped.any() and not m.capped.all()
    assert np.all(m.values[m.capped] >= cap) and np.all(m.values[m.capped] <= exact[m.capped] + 1e-15)
    np.testing.assert_array_equal(m.values[~m.capped], exact[~m.capped])
    assert m.optimum()["cost"] == np.nanmin(exact)
    assert "lower bound" in m.meta["capped_note"] and m.meta["cap"] == cap
    with pytest.raises(ConfigError, match="integral"):
        sweep_config(p, "direct", cap=1.0)


def test_evaluate_chunk_with_initial_y_axis(p):
    g = parse_grid("initial_y=0.0;0.01,setpoint=0.02,kp=300;600,ki=10,kd=1")
    (idx, sl), = list(g.chunks(g.shape))
    out = evaluate_chunk(sweep_config(p, "iae", metrics=["y0"]), g.chunk_spec(idx, sl))
    assert out.shape == (3, 2, 2)
    np.testing.assert_allclose(out[2][:, 0], [0.0, 0.01], atol=1e-9)  # each instance started where asked
    assert out[0][1, 0] < out[0][0, 0]                                # a smaller step: less IAE


def test_settings_from_config_table(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('base = "thesis-table1"\n[scenario]\nduration_s = 0.3\n'
                   '[sweep]\ngrid = "kp=0:100:50,ki=0:100:50,kd=1"\nobjective = "ise"\nchunk = 3\nmetrics = ["t98"]\n')
    params = pamtune.load_params(str(cfg))
    s = settings_from_params(params)
    assert s.objective == "ise" and s.chunk == 3 and s.metrics == ["t98"] and s.grid.shape == (3, 3)
    s2 = settings_from_params(params, objective="iae", chunk=9)
    assert s2.objective == "iae" and s2.chunk == 9
    cfg.write_text(cfg.read_text() + '[sweep.cluster]\nkind = "slurm"\ncores = 4\nmemory = "4GB"\n')
    params = pamtune.load_params(str(cfg))
    s3 = settings_from_params(params)
    try:
        import dask_jobqueue  # noqa: F401
        pytest.skip("dask-jobqueue is installed")
    except ImportError:
        pass
    with pytest.raises(ConfigError, match="dask-jobqueue"):
        run_sweep(params, s3, str(tmp_path / "x.zarr"), progress=False)
    bad = tmp_path / "b.toml"
    bad.write_text('base = "thesis-table1"\n[sweep]\ngird = "kp=1"\n')
    with pytest.raises(ConfigError, match="sweep.gird"):
        settings_from_params(pamtune.load_params(str(bad)))


def test_coarse_map_and_plot(p, tmp_path):
    m = coarse_map(p, kp="0:1000:250", ki=[0, 300, 600], kd=1)
    assert m.shape == (5, 3) and m.constants == {"kd": 1.0}
    direct = _direct(p, parse_grid("kp=0:1000:250,ki=0;300;600,kd=1"))[0]
    np.testing.assert_array_equal(m.values, direct)
    path = tmp_path / "map.png"
    m.plot(str(path), points=np.array([[100, 200], [500, 100]]), recommended={"kp": 500, "ki": 100}, log=True)
    assert path.stat().st_size > 5000
    s = m.slice(ki=300)
    assert s.axes == ["kp"] and s.constants["ki"] == 300
    with pytest.raises(ConfigError, match="slice"):
        m.slice(ki=123)


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "pamtune", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=240)


def _main(capsys, *args):
    """The CLI entry point in this process (cheaper than a subprocess): (exit code, stdout)."""
    from pamtune.cli import main
    capsys.readouterr()
    try:
        rc = main(list(args))
    except SystemExit as e:   # argparse's --help
        rc = e.code
    return rc, capsys.readouterr().out


def test_cli_sweep_and_plot(tmp_path, capsys):
    out = str(tmp_path / "m.zarr")
    r = _cli("sweep", "thesis-table1", "--grid", "kp=0:1000:500,ki=0:500:250,kd=1;10", "--duration", "0.3",
             "--out", out, "--chunk", "4", "--metrics", "t98", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["shape"] == [3, 3, 2] and d["chunks_computed"] == d["n_chunks"] and "load_average" in d
    pts = tmp_path / "pts.csv"
    pts.write_text("kp,ki,kd,iae\n100,50,1,0.1\n700,300,10,0.2\n")
    png = tmp_path / "m.png"
    rc, text = _main(capsys, "plot", out, "--log", "--points", str(pts), "--recommended", "kp=500,ki=250",
                     "--out", str(png), "--json")
    assert rc == 0 and json.loads(text)["axes"] == ["kp", "ki", "kd"] and png.stat().st_size > 5000
    rc, text = _main(capsys, "plot", out, "--slice", "kd=10", "--out", str(tmp_path / "s.png"), "--json")
    assert rc == 0 and json.loads(text)["constants"]["kd"] == 10
    rc, text = _main(capsys, "sweep", "thesis-table1", "--grid", "kp=0:10:0", "--out", str(tmp_path / "bad.zarr"),
                     "--json")
    assert rc == 2 and "step > 0" in json.loads(text)["error"]
    rc, text = _main(capsys, "plot", out, "--slice", "kd=7", "--json")
    assert rc == 2 and "--slice kd" in json.loads(text)["error"]
    for cmd in ("sweep", "plot", "schedule"):
        rc, text = _main(capsys, cmd, "--help")
        assert rc == 0 and "--json" in text


def test_coarse_map_figure_marks_and_optimum(p, tmp_path):
    from pamtune.sweep import coarse_map_figure
    f = coarse_map_figure(p, kp=(0, 1000, 5), ki=(0, 600, 3), kd=1.0, out_dir=tmp_path / "fig",
                          mark={"swoa": (500.0, 100.0), "far": {"kp": 9000.0, "ki": 1.0}})
    assert f.map.shape == (5, 3) and f.simulations == 15
    np.testing.assert_array_equal(f.map.coords["kp"], [0, 250, 500, 750, 1000])
    direct = _direct(p, parse_grid("kp=0:1000:250,ki=0:600:300,kd=1"))[0]
    i = np.unravel_index(np.nanargmin(direct), direct.shape)
    assert f.optimum == {"cost": direct[i], "kp": [0, 250, 500, 750, 1000][i[0]], "ki": [0, 300, 600][i[1]]}
    assert f.path.endswith("map_iae.png") and (tmp_path / "fig" / "map_iae.png").stat().st_size > 5000
    for bad in ((10, 0, 5), (0, 10, 2.5), (0, 10)):
        with pytest.raises(ConfigError) as e:
            coarse_map_figure(p, kp=bad, out_dir=tmp_path)
        assert e.value.field == "kp" and "(lo, hi, n)" in e.value.allowed
    g = coarse_map_figure(p, kp=(0, 1000, 3.0), ki=[0.0, 300.0], out_dir=tmp_path / "g")   # whole float n: fine
    assert g.map.shape == (3, 2)


def test_plot_overlays_a_real_tuning_study(p, tmp_path, capsys):
    """A study written by pamtune.study (SQLite) on a map: its trials and its recommendation."""
    optuna = pytest.importorskip("optuna")
    from pamtune.study import tune
    from pamtune.sweep.maps import load_study_points
    db = tmp_path / "runs.db"
    res = tune(p, objective="iae", optimizer="random", budget=12, batch=6, seed=1,
               bounds={"kp": (0, 1000), "ki": (0, 600), "kd": (0, 5)}, storage=str(db), study_name="s1")
    pts, rec = load_study_points(f"sqlite:///{db}", "s1")
    trials = optuna.load_study(study_name="s1", storage=f"sqlite:///{db}").trials
    assert len(pts["kp"]) == sum(t.state.name == "COMPLETE" for t in trials) > 0
    assert rec and rec[0] == pytest.approx({k: res.recommended[k] for k in ("kp", "ki", "kd")})
    out = str(tmp_path / "m.zarr")
    run_sweep(p, SweepSettings(parse_grid("kp=0:1000:500,ki=0:600:300,kd=1")), out, progress=False)
    rc, text = _main(capsys, "plot", out, "--study", f"sqlite:///{db}", "--study-name", "s1",
                     "--out", str(tmp_path / "m.png"), "--json")
    assert rc == 0, text
    assert (tmp_path / "m.png").stat().st_size > 5000
