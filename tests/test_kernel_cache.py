"""The compiled kernels' cache key covers everything compiled into them, in one place for both
kernels, and a kernel built for another layout is caught at start-up (issue 10 item 2)."""
import shutil

import numpy as np
import pytest

import pamtune
from pamtune.sim import cache, kernel as K


def test_every_compiled_source_is_hashed():
    names = {str(p.relative_to(p.parents[1])) for p in cache.source_files()}
    for must in ("params/spec.py", "control/pid.py", "sim/kernel.py", "sim/backends.py", "sim/cache.py",
                 "bench/virtual.py", "models/pwm.py", "models/valves.py", "models/muscle.py", "models/loads.py",
                 "models/gas.py", "models/geometry.py", "models/_jit.py"):
        assert must in names, must


def test_any_input_changes_the_key(tmp_path):
    files = []
    for p in cache.source_files():
        q = tmp_path / p.name
        shutil.copy(p, q)
        files.append(q)
    tools = cache.toolchain()
    for k in ("python", "numba", "llvmlite", "cpu", "cpu_features"):
        assert tools[k], k
    base = cache.kernel_digest(files, tools)
    assert cache.kernel_digest(files, tools) == base
    assert cache.kernel_digest(cache.source_files(), tools) == cache.kernel_digest(None, tools)
    for k in ("python", "numpy", "numba", "llvmlite", "cpu", "cpu_features", "NUMBA_CPU_NAME"):
        assert cache.kernel_digest(files, {**tools, k: tools[k] + "x"}) != base, k
    spec = next(f for f in files if f.name == "spec.py")
    spec.write_text(spec.read_text() + "\n# one more field\n")
    assert cache.kernel_digest(files, tools) != base
    assert cache.kernel_digest(files[:-1], tools) != cache.kernel_digest(files, tools)


def test_layout_hash_changes_with_the_layout():
    lay = cache.layout()
    assert cache.layout_id(lay) == cache.LAYOUT_ID
    more = dict(lay, kernel_fields=lay["kernel_fields"] + [("muscle.new_field", len(lay["kernel_fields"]))])
    assert cache.layout_id(more) != cache.LAYOUT_ID
    moved = dict(lay, states=lay["states"][1:] + lay["states"][:1])
    assert cache.layout_id(moved) != cache.LAYOUT_ID


def test_compiled_kernels_report_the_layout_they_were_built_for():
    from pamtune.bench import virtual
    from pamtune.sim import backends

    pamtune.simulate("thesis-table1", duration_s=0.01)
    disp = backends._compile_numba()
    P = np.empty((0, K.N_PARAMS))
    opts, dt = pamtune.sim.pack.options(pamtune.load_params("thesis-table1"))
    key = (8, K.METHOD_EULER, 0, 0)
    reported = disp(P, opts, dt, np.empty(0, np.uint64), np.empty((0, len(K.OUT_FIELDS))),
                    np.empty((0, 1, K.N_SIGNALS)), *key)
    assert reported == cache.LAYOUT_ID
    _, reported = virtual._checked()(np.zeros((K.N_ROWS, 1)), 0.0, 1e-4, 0, 0.0, 0.0, 0, 0)
    assert reported == cache.LAYOUT_ID


def test_a_kernel_of_another_layout_is_refused():
    with pytest.raises(cache.StaleKernelError, match="another parameter/state layout"):
        cache.check_layout(cache.LAYOUT_ID ^ 1, "simulator kernel")
    cache.check_layout(cache.LAYOUT_ID)
