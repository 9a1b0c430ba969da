"""The compiled harness on an NVIDIA GPU (``backend="cuda"``, ``PAMTUNE_BACKEND=cuda``).

The same generated simulator as :mod:`pamtune.sim.harness`, one GPU thread per instance: the
harness's own code generator (:class:`pamtune.sim.harness._Gen`) writes the block function for a
block of one lane, and this module turns it into a ``numba.cuda`` kernel by replacing the few lines
that allocate the block's work arrays (a per-thread local work matrix instead of ``np.zeros``, the
sensor and command delay lines in global memory, the block loop by the thread's index). Every other
line is the harness's: the plant's ``rhs``/``actuate``/``measure``/``valid`` bound by argument name,
the integrator, the PID (:func:`pamtune.control.pid.pid_update_r`), the sensor (dead time, noise
stream, quantisation), the health checks, the metrics of :data:`pamtune.sim.harness.OUT_FIELDS`
and the recording. The physics functions are compiled for the GPU by numba from the same source
(:mod:`pamtune.models` registers them with ``register_jitable``, which serves every numba target).

Requirements: an NVIDIA GPU with its driver, and numba's CUDA target with a CUDA toolkit
(``pip install 'pamtune[gpu]'`` installs ``numba-cuda`` with the CUDA 12 toolkit wheels). Without
a GPU, numba's CUDA simulator (``NUMBA_ENABLE_CUDASIM=1`` set before numba is imported) runs the
same kernel in the Python interpreter: slow, for tests. Anything else raises
:class:`pamtune.errors.ConfigError` naming what is missing.

Only the PID law is generated for the GPU (an MLP policy's hidden-layer buffer is a CPU array).
"""
from __future__ import annotations

import os
import sys
import threading
import warnings
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import ConfigError
from . import harness as H

#: Threads per block on a real GPU (the kernel is register-heavy; 64 keeps occupancy reasonable).
THREADS_PER_BLOCK = 64

_COMPILED: dict[tuple, H.Compiled] = {}
_LOCK = threading.Lock()


def simulator_enabled() -> bool:
    """Whether numba's CUDA simulator is on (``NUMBA_ENABLE_CUDASIM``, read when numba starts)."""
    from numba.core import config

    return bool(config.ENABLE_CUDASIM)


def check_available() -> None:
    """Raise :class:`ConfigError` unless a CUDA GPU (or numba's CUDA simulator) can run kernels."""
    try:
        from numba import cuda
    except Exception as exc:  # pragma: no cover - numba without a CUDA target
        raise ConfigError("backend", "cuda", "numba's CUDA target: pip install 'pamtune[gpu]' "
                          f"(numba.cuda does not import: {exc})") from None
    if simulator_enabled():
        return
    ok = False
    try:
        ok = bool(cuda.is_available())
    except Exception:  # pragma: no cover - driver errors are reported below
        ok = False
    if ok and getattr(cuda, "implementation", "") == "Built-in":
        # numba's deprecated built-in CUDA target cannot compile min/max (checked with numba 0.68)
        raise ConfigError("backend", "cuda", "NVIDIA's numba-cuda package (numba's built-in CUDA target is deprecated "
                          "and does not compile the harness): pip install 'pamtune[gpu]'")
    if not ok:
        raise ConfigError("backend", "cuda",
                          "an NVIDIA GPU with its driver and numba's CUDA target (pip install 'pamtune[gpu]'); "
                          "none found here. Without a GPU use backend='harness' (the default), or set "
                          "NUMBA_ENABLE_CUDASIM=1 before starting Python to run the GPU kernel on numba's slow "
                          "CUDA simulator")


def wants_cuda(backend: str | None) -> bool:
    """Whether a plant batch runs on the GPU: ``backend="cuda"``, or no backend given and
    ``PAMTUNE_BACKEND=cuda``. Other names of the classic API (``harness``, ``numba``,
    ``reference``) run the plant on the CPU harness."""
    name = backend if backend is not None else os.environ.get("PAMTUNE_BACKEND", "harness")
    allowed = ("harness", "cuda", "numba", "reference")
    if name not in allowed:
        raise ConfigError("backend", name, "one of " + ", ".join(allowed))
    return name == "cuda"


_UFUNCS_DONE = False


def _register_scalar_ufuncs() -> None:
    """Scalar versions of the NumPy functions :mod:`pamtune.models` uses (``np.abs``, ``np.exp``,
    ``np.sqrt``, ``np.sign``, ``np.power``: the physics is written so that it also runs on arrays in
    Python) for numba's CUDA target, whose ufunc table lacks them. Each is the ``math`` function or
    the operator of the same IEEE result; ``np.sign`` keeps 0 and NaN as they are."""
    global _UFUNCS_DONE
    if _UFUNCS_DONE:
        return
    import math

    from numba import types
    from numba.core.extending import overload

    num = (types.Float, types.Integer)

    def unary(ufunc, impl):
        def typer(x):
            if isinstance(x, num):
                return impl
        overload(ufunc, target="cuda")(typer)

    def _abs(x):
        return abs(x)

    def _exp(x):
        return math.exp(x)

    def _sqrt(x):
        return math.sqrt(x)

    def _sign(x):
        return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else x)

    def _power(x, y):
        return x ** y

    for uf, impl in ((np.abs, _abs), (np.exp, _exp), (np.sqrt, _sqrt), (np.sign, _sign)):
        unary(uf, impl)

    def power_typer(x, y):
        if isinstance(x, num) and isinstance(y, num):
            return _power
    overload(np.power, target="cuda")(power_typer)
    _UFUNCS_DONE = True


# ---------------------------------------------------------------------------------------------------
# the kernel's source: the harness's block function for a block of one lane, with its allocations
# replaced (each replacement must match exactly once: a changed harness fails loudly here)
def _replacements() -> list[tuple[str, list[str]]]:
    sig = "def run(P, opts, dt, seeds, out, rec"
    return [
        (sig, [sig + ", bufg, cbufg"]),
        ("for s0 in range(0, n, WIDTH):", ["for s0 in range(cuda.grid(1), min(n, cuda.grid(1) + 1)):"]),
        ("W = np.zeros((NROWS, WIDTH))", ["W = cuda.local.array((NROWS, WIDTH), float64)",
                                          "for r_ in range(NROWS):", "    W[r_, 0] = 0.0"]),
        ("Rng = np.empty(WIDTH, dtype=np.uint64)", ["Rng = cuda.local.array(WIDTH, uint64)"]),
        ("noise = np.zeros(WIDTH)", ["noise = cuda.local.array(WIDTH, float64)", "noise[0] = 0.0"]),
        ("buf = np.empty((nbuf, WIDTH))", ["buf = bufg[:, s0:s0 + WIDTH]"]),
        ("cbuf = np.zeros((ncbuf, WIDTH))", ["cbuf = cbufg[:, s0:s0 + WIDTH]",
                                             "for r_ in range(ncbuf):", "    cbuf[r_, 0] = 0.0"]),
    ]


def kernel_source(block_source: str) -> str:
    """The CUDA kernel's body from the harness's block function generated at width 1."""
    lines = block_source.split("\n")
    for old, new in _replacements():
        hits = [k for k, ln in enumerate(lines) if ln.strip().startswith(old)]
        if len(hits) != 1:
            raise RuntimeError(f"pamtune.sim.gpu: the harness's generated line {old!r} was found {len(hits)} "
                               "times (expected once): pamtune.sim.gpu needs updating for this harness")
        k = hits[0]
        ln = lines[k]
        ind = ln[: len(ln) - len(ln.lstrip())]
        rest = ln.strip()[len(old):]
        lines[k: k + 1] = [ind + new[0] + rest] + [ind + x for x in new[1:]]
    bad = [ln for ln in lines if "np." in ln]
    if bad:
        raise RuntimeError(f"pamtune.sim.gpu: the harness's block function allocates on the CPU ({bad[0].strip()!r}): "
                           "not supported on the GPU")
    return "\n".join(lines)


def compile_plant(plant, *, method: str = "euler", switches: Mapping[str, str] | None = None,
                  anti_windup: bool = True, d_on_meas: bool = False, correction: int = 0,
                  width: int | None = None, progress: bool = True, scenario: Any = None, law: Any = "pid",
                  count_switches: bool = False) -> H.Compiled:
    """Generate the GPU kernel of ``plant`` (arguments of :func:`pamtune.sim.harness.compile_plant`).

    ``width`` is ignored (one thread per instance). Returns a :class:`~pamtune.sim.harness.Compiled`
    whose ``fn`` is the ``numba.cuda`` kernel; run it with :func:`run_compiled`. numba compiles the
    kernel at its first launch (cached on disk next to the generated file).
    """
    from numba import cuda
    from numba.extending import register_jitable

    from ..control.pid import derivative_filter_coefficient, pid_update, pid_update_r

    check_available()
    chosen = H.resolve_switches(plant, method, switches)
    if not (isinstance(law, str) and law == "pid"):
        raise ConfigError("controller.law", law, "'pid' on the cuda backend (policies run on the CPU harness)")
    skind = ("step", "none") if scenario is None else tuple(getattr(scenario, "kind", scenario))
    key = (id(plant), method, tuple(sorted(chosen.items())), bool(anti_windup), bool(d_on_meas), int(correction),
           skind, bool(count_switches), simulator_enabled())
    with _LOCK:
        if key in _COMPILED:
            return _COMPILED[key]
        extra_kw = {"count_switches": True} if count_switches else {}
        g = H._Gen(plant, 1, method, chosen, bool(anti_windup), bool(d_on_meas), int(correction), skind, **extra_kw)
        g.col = {name: j for j, name in enumerate(g.params)}
        init_names = [f"init_{s}" for s in (*plant.states, *plant.memory)]
        for j, nm in enumerate(init_names):
            g.col[nm] = len(g.params) + j
        columns = list(g.params) + init_names
        body = kernel_source(g.source())
        header = ["# generated by pamtune.sim.gpu from pamtune.sim.harness - do not edit", "import math",
                  "from numba import cuda, float64, uint64", "WIDTH = 1", f"NROWS = {len(g.rows)}", ""]
        src = "\n".join(header) + body
        fns = dict(rhs=plant.rhs, actuate=plant.actuate, measure=plant.measure, valid=plant.valid)
        if not simulator_enabled():
            # the plant's functions as CUDA device functions compiled from their Python source: numba-cuda
            # mistypes the IR-inlined overloads the CPU harness uses ("mul(omitted(...), ...)")
            fns = {k: None if f is None else cuda.jit(device=True)(getattr(f, "py_func", f)) for k, f in fns.items()}
        mod, path = H.import_generated(
            "cuda", plant, src, [Path(__file__).resolve()],
            dict(**fns, pid_update=pid_update, pid_update_r=pid_update_r,
                 derivative_filter_coefficient=derivative_filter_coefficient,
                 normal=register_jitable(H._normal), interp1=register_jitable(H._interp1)))
        if progress and not simulator_enabled():
            print(f"pamtune: compiling the {plant.name} GPU kernel ({method}) at its first launch ...",
                  file=sys.stderr, flush=True)
        if not simulator_enabled():
            _register_scalar_ufuncs()
        # fastmath off: CUDA's fast math flushes denormals and approximates division and square root
        fn = cuda.jit(fastmath=False, cache=not simulator_enabled())(mod.run)
        signals = H.BASE_SIGNALS + list(plant.states) + list(plant.memory) + list(plant.outputs)
        c = H.Compiled(key, 1, src, path, fn, columns, signals, skind)
        if count_switches:
            c.n_out = len(H.OUT_FIELDS) + 1
        _COMPILED[key] = c
        return c


def run_compiled(c: H.Compiled, P: np.ndarray, opts: np.ndarray, dt: float, seeds: np.ndarray, out: np.ndarray,
                 rec: np.ndarray, threads: int | None = None, extra: tuple = ()) -> None:
    """Run a packed batch on the GPU (the arguments of :func:`pamtune.sim.harness.run_compiled`;
    ``threads`` is ignored): copy in, one thread per instance, copy ``out`` and ``rec`` back."""
    from numba import cuda

    n = P.shape[0]
    if n == 0:
        return
    nbuf = int(opts[H.OPT_NAMES.index("nbuf")])
    ncbuf = int(opts[H.OPT_NAMES.index("ncbuf")])
    tpb = 8 if simulator_enabled() else THREADS_PER_BLOCK
    blocks = -(-n // tpb)
    dev = cuda.to_device
    d_out = cuda.device_array(out.shape, dtype=np.float64)
    d_rec = cuda.device_array(rec.shape, dtype=np.float64)
    bufg = cuda.device_array((max(nbuf, 1), n), dtype=np.float64)
    cbufg = cuda.device_array((max(ncbuf, 1), n), dtype=np.float64)
    args = [dev(np.ascontiguousarray(P, dtype=np.float64)), dev(np.ascontiguousarray(opts, dtype=np.int64)),
            float(dt), dev(np.ascontiguousarray(seeds, dtype=np.uint64)), d_out, d_rec, bufg, cbufg]
    args += [dev(np.ascontiguousarray(a)) for a in extra]
    with warnings.catch_warnings():   # the simulator's noise streams wrap uint64 on purpose (in its
        warnings.filterwarnings("ignore", "overflow encountered", RuntimeWarning)   # threads: not errstate)
        c.fn[blocks, tpb](*args)
    cuda.synchronize()
    out[...] = d_out.copy_to_host()
    rec[...] = d_rec.copy_to_host()


__all__ = ["compile_plant", "run_compiled", "check_available", "wants_cuda", "simulator_enabled", "kernel_source"]
