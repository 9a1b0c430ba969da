"""Simulator backends. Each runs :func:`pamtune.sim.kernel.run_instance` over a batch.

``numba``
    The kernel compiled by numba (``cache=True``: compiled once per machine, reused across runs),
    instances in parallel over the local cores (``prange``); the default.
``reference``
    The same kernel source executed by the Python interpreter, one instance and one step at a
    time, with no compilation: slow and obviously the same equations. Tests compare the compiled
    backend against it.

A GPU backend would compile ``run_instance`` with ``numba.cuda.jit`` (one thread per instance);
nothing in the physics needs to change.
"""
from __future__ import annotations

import os
from typing import Callable

import numpy as np

from ..errors import ConfigError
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

        block_fn = K.run_block

        @numba.njit(parallel=True, cache=_CACHE, fastmath=_FASTMATH, error_model="numpy")
        def batch(P, opts, dt, seeds, out, rec, method, law, corr):  # pragma: no cover - compiled
            # specialise on the batch-wide switches: their branches fold away and the lane loops
            # stay free of calls that would stop vectorisation
            numba.literally(method)
            numba.literally(law)
            numba.literally(corr)
            nb = P.shape[0] // K.BLOCK
            for b in numba.prange(nb):
                s = b * K.BLOCK
                e = s + K.BLOCK
                block_fn(P[s:e], opts, dt, seeds[s:e], out[s:e], rec[s:e], method, law, corr)

        _numba_batch = batch
    return _numba_batch


def _padded(P, seeds, out, rec):
    """Pad the batch to a whole number of blocks (repeating the last instance)."""
    n = P.shape[0]
    m = -(-n // BLOCK) * BLOCK
    if m == n:
        return P, seeds, out, rec, False
    idx = np.minimum(np.arange(m), n - 1)
    return (np.ascontiguousarray(P[idx]), np.ascontiguousarray(seeds[idx]),
            np.empty((m, out.shape[1])), np.empty((m,) + rec.shape[1:]), True)


def _switches(opts):
    return int(opts[K.OPT_METHOD]), int(opts[K.OPT_LAW]), int(opts[K.OPT_CORR])


def run_numba(P, opts, dt, seeds, out, rec, threads: int | None = None) -> None:
    """Run the batch with the compiled kernel, on ``threads`` threads (default: all cores)."""
    import numba

    fn = _compile_numba()
    nmax = numba.config.NUMBA_NUM_THREADS
    numba.set_num_threads(nmax if threads is None else max(1, min(int(threads), nmax)))
    n = P.shape[0]
    Pp, sp, op, rp, padded = _padded(P, seeds, out, rec)
    fn(Pp, opts, float(dt), sp, op, rp, *_switches(opts))
    if padded:
        out[:] = op[:n]
        rec[:] = rp[:n]


def run_reference(P, opts, dt, seeds, out, rec, threads: int | None = None) -> None:
    """Run the batch with the same kernel in the Python interpreter, no compilation (about
    10^4 times slower; for tests and debugging)."""
    n = P.shape[0]
    Pp, sp, op, rp, padded = _padded(P, seeds, out, rec)
    for s in range(0, Pp.shape[0], BLOCK):
        e = s + BLOCK
        K.run_block(Pp[s:e], opts, float(dt), sp[s:e], op[s:e], rp[s:e], *_switches(opts))
    if padded:
        out[:] = op[:n]
        rec[:] = rp[:n]


BACKENDS: dict[str, Callable] = {"numba": run_numba, "reference": run_reference}


def get_backend(name: str) -> Callable:
    """Return the runner of backend ``name``."""
    if name not in BACKENDS:
        raise ConfigError("backend", name, "one of " + ", ".join(BACKENDS))
    return BACKENDS[name]


def default_backend() -> str:
    """``$PAMTUNE_BACKEND`` or ``"numba"``."""
    return os.environ.get("PAMTUNE_BACKEND", "numba")
