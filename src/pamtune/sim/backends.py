"""Simulator backends. Each runs the block functions of :mod:`pamtune.sim.kernel` over a batch.

``numba``
    The kernel compiled by numba (``cache=True``: compiled once per machine and configuration,
    reused across runs), specialised on the block width and the batch-wide switches, run without
    the GIL on one thread per core over contiguous slices of the batch.
``reference``
    The same kernel source executed by the Python interpreter, one instance and one step at a
    time, with no compilation: slow and obviously the same equations. Tests compare the compiled
    backend against it.
``harness``
    The same model as the ``pam-valves`` plant on the generated plant harness
    (:mod:`pamtune.sim.harness`, docs/plants.md): the default (``PAMTUNE_BACKEND`` overrides it),
    equal to ``reference`` to 1e-9 on every switch (tested), 1.7x the ``numba`` kernel per core on AVX2.

``cuda``
    The harness's generated code as a ``numba.cuda`` kernel, one GPU thread per instance
    (:mod:`pamtune.sim.gpu`): the same plant functions, PID, sensor and metrics; needs an NVIDIA
    GPU and ``pamtune[gpu]`` (or numba's CUDA simulator, for tests).
"""
from __future__ import annotations

import os
import threading
from typing import Any, Callable

import numpy as np

from ..errors import ConfigError
from . import cache as _cache
from . import kernel as K

_numba_batch: Callable | None = None

BLOCK = K.BLOCK

_CACHE = os.environ.get("PAMTUNE_NO_CACHE", "") == ""
# Fast-math flags that keep NaN/inf semantics (the divergence checks need them).
_FASTMATH = {"contract", "arcp", "nsz", "afn", "reassoc"}


def _compile_numba() -> Callable:
    global _numba_batch
    if _numba_batch is None:
        import numba

        block_8 = K.run_block_8
        block_64 = K.run_block_64
        layout_id = _cache.LAYOUT_ID

        @numba.njit(nogil=True, cache=_CACHE, fastmath=_FASTMATH, error_model="numpy")
        def batch(P, opts, dt, seeds, out, rec, width, method, law, corr):  # pragma: no cover - compiled
            # specialised on the block width and the batch-wide switches (literals): the switches'
            # branches fold away and the inlined lane loops vectorise (2.4x faster than with
            # run-time switches). Serial and without the GIL: run_numba spreads a batch over
            # threads in contiguous slices. Returns the layout it was compiled for (the start-up
            # check of pamtune.sim.cache).
            numba.literally(width)
            numba.literally(method)
            numba.literally(law)
            numba.literally(corr)
            n = P.shape[0]
            for s in range(0, n, width):
                e = min(s + width, n)
                if width == 8:
                    block_8(P[s:e], opts, dt, seeds[s:e], out[s:e], rec[s:e], method, law, corr)
                else:
                    block_64(P[s:e], opts, dt, seeds[s:e], out[s:e], rec[s:e], method, law, corr)
            return layout_id

        if _CACHE:
            _cache.drop_stale_cache(batch)
        _numba_batch = batch
    return _numba_batch


#: Compiled entry points by (width, method, law, correction): calling them directly skips numba's
#: dispatcher, which with ``literally`` re-runs its type inference on every call (about 50 ms).
_ENTRY: dict[tuple[int, int, int, int], Callable] = {}
_ENTRY_LOCK = threading.Lock()

_METHOD_NAMES = {K.METHOD_EULER: "euler", K.METHOD_RK4: "rk4"}


def describe(key: tuple[int, int, int, int]) -> str:
    """A compiled configuration in words, e.g. ``"rk4, iso6358 valves, no correction, 64 lanes"``."""
    from ..control.pid import CORRECTIONS
    from ..models.valves import LAWS

    width, method, law, corr = key
    law_name = {v: k for k, v in LAWS.items()}.get(law, str(law))
    corr_name = {v: k for k, v in CORRECTIONS.items()}.get(corr, str(corr))
    return (f"{_METHOD_NAMES.get(method, method)}, {law_name} valves, "
            f"{'no' if corr_name == 'none' else corr_name} output correction, {width} lanes")


def _entry(width: int, method: int, law: int, corr: int, args: tuple) -> Callable:
    """The compiled kernel for these switches, compiled or loaded from the cache at its first use
    (``args``: the batch's arrays, whose types the entry point is compiled for) and checked
    against the imported layout (:func:`pamtune.sim.cache.check_layout`). A stale kernel is
    deleted from the cache and compiled again."""
    key = (width, method, law, corr)
    fn = _ENTRY.get(key)
    if fn is not None:
        return fn
    global _numba_batch
    import numba

    with _ENTRY_LOCK:
        if key in _ENTRY:
            return _ENTRY[key]
        empty = tuple(a[:0] if isinstance(a, np.ndarray) and a.ndim and a is not args[1] else a for a in args)
        for attempt in (0, 1):
            disp = _compile_numba()
            with _cache.CompileNotice(disp, "the simulator kernel for " + describe(key), n_literal=4):
                reported = disp(*empty, *key)  # compiles or loads; runs no instance
            try:
                _cache.check_layout(reported, "simulator kernel")
            except _cache.StaleKernelError:
                if attempt:
                    raise
                _cache.drop_cache(disp)
                _numba_batch = None
                continue
            break
        for sig, cres in disp.overloads.items():
            tail = sig[-4:]
            if all(isinstance(t, numba.types.IntegerLiteral) for t in tail) and \
                    tuple(t.literal_value for t in tail) == key:
                _ENTRY[key] = cres.entry_point
                break
        else:  # pragma: no cover - numba internals changed: keep using the dispatcher
            _ENTRY[key] = lambda *a: disp(*a)
        return _ENTRY[key]


def _width(n: int, threads: int) -> int:
    """Lanes per block: :data:`BLOCK`, or 8 when the batch is too small to give every thread a
    full block (a narrow block wastes less on the spare lanes that pad the last block)."""
    return BLOCK if n >= BLOCK * max(threads, 1) else 8


def default_threads() -> int:
    """``$PAMTUNE_THREADS`` or the number of CPUs this process may use."""
    env = os.environ.get("PAMTUNE_THREADS", "")
    if env.strip():
        return max(1, int(env))
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


_POOL: Any = None


def _pool(threads: int) -> Any:
    global _POOL
    from concurrent.futures import ThreadPoolExecutor

    if _POOL is None or _POOL._max_workers < threads:
        _POOL = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="pamtune-sim")
    return _POOL


def _switches(opts):
    return int(opts[K.OPT_METHOD]), int(opts[K.OPT_LAW]), int(opts[K.OPT_CORR])


def run_numba(P, opts, dt, seeds, out, rec, threads: int | None = None) -> None:
    """Run the batch with the compiled kernel on ``threads`` threads (default: all cores): the
    batch is cut into one contiguous slice of whole blocks per thread."""
    n = P.shape[0]
    if n == 0:
        return
    nt = default_threads() if threads is None else max(1, int(threads))
    width = _width(n, nt)
    forced = os.environ.get("PAMTUNE_WIDTH", "").strip()  # a benchmarking knob
    if forced:
        if forced not in {str(w) for w in K.RUN_BLOCK}:
            raise ConfigError("PAMTUNE_WIDTH", forced,
                              " or ".join(map(str, K.RUN_BLOCK)) + " (lanes per block), or unset")
        width = int(forced)
    sw = _switches(opts)
    dt = float(dt)
    nblocks = -(-n // width)
    nt = max(1, min(nt, nblocks))  # no more threads than blocks
    per = -(-nblocks // nt) * width
    slices = [(s, min(s + per, n)) for s in range(0, n, per)]
    s0, e0 = slices[0]
    fn = _entry(width, *sw, (P[s0:e0], opts, dt, seeds[s0:e0], out[s0:e0], rec[s0:e0]))

    def work(se: tuple[int, int]) -> None:
        s, e = se
        fn(P[s:e], opts, dt, seeds[s:e], out[s:e], rec[s:e], width, *sw)

    if len(slices) == 1:
        work(slices[0])
    else:
        list(_pool(len(slices)).map(work, slices))


def run_reference(P, opts, dt, seeds, out, rec, threads: int | None = None) -> None:
    """Run the batch with the same kernel in the Python interpreter, no compilation (about
    10^4 times slower; for tests and debugging)."""
    n = P.shape[0]
    with np.errstate(over="ignore"):  # the noise generator's uint64 arithmetic wraps on purpose
        _reference_blocks(P, opts, dt, seeds, out, rec, n)


def _reference_blocks(P, opts, dt, seeds, out, rec, n):
    w = 8  # narrow blocks: the interpreter pays for every lane, padded or not
    for s in range(0, n, w):
        e = min(s + w, n)
        K.RUN_BLOCK[w](P[s:e], opts, float(dt), seeds[s:e], out[s:e], rec[s:e], *_switches(opts))


def run_harness(P, opts, dt, seeds, out, rec, threads: int | None = None) -> None:
    """The same batch on the plant harness (:mod:`pamtune.sim.harness_backend`): opt-in."""
    from .harness_backend import run_harness as run
    run(P, opts, dt, seeds, out, rec, threads=threads)


def run_cuda(P, opts, dt, seeds, out, rec, threads: int | None = None) -> None:
    """The harness on an NVIDIA GPU, one thread per instance (:mod:`pamtune.sim.gpu`)."""
    from .harness_backend import run_harness as run
    run(P, opts, dt, seeds, out, rec, threads=threads, gpu=True)


BACKENDS: dict[str, Callable] = {"numba": run_numba, "reference": run_reference, "harness": run_harness,
                                 "cuda": run_cuda}


def get_backend(name: str) -> Callable:
    """Return the runner of backend ``name``."""
    if name not in BACKENDS:
        raise ConfigError("backend", name, "one of " + ", ".join(BACKENDS))
    return BACKENDS[name]


def default_backend() -> str:
    """``$PAMTUNE_BACKEND`` or ``"harness"`` (the plant harness: equal to ``reference`` to 1e-9 on
    every switch, and 1.7x the ``numba`` kernel's throughput per core on the AVX2 development
    machine; ``PAMTUNE_BACKEND=numba`` selects the classic kernel)."""
    return os.environ.get("PAMTUNE_BACKEND", "harness")
