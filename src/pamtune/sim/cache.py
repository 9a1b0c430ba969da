"""What the compiled kernels depend on, hashed in one place, and the start-up layout check.

numba's on-disk cache (``cache=True``) is keyed on the file that defines a jitted function (its
modification time and size) and the function's signature. A kernel compiles much more into its
machine code: every :mod:`pamtune.models` function, the PID, the row indices of
:mod:`pamtune.params.spec` (its column layout is compiled in as constants), numba's and
llvmlite's code generation and the CPU it was tuned for. :func:`kernel_digest` hashes all of
them; :func:`drop_stale_cache` deletes a dispatcher's cached machine code whenever the digest
differs from the one it was compiled under. Both compiled entry points of pamtune use it: the
simulator's batch kernel (:mod:`pamtune.sim.backends`) and the virtual bench's lane stepper
(:mod:`pamtune.bench.virtual`).

As a second line of defence, each compiled kernel returns :data:`LAYOUT_ID`, a hash of the layout
(kernel fields, derived rows, states, outputs, recorded signals, options) frozen into it when it
was compiled; :func:`check_layout` compares it with the layout of the code now imported, so a
stale kernel is caught at its first call whatever the digest missed.
"""
from __future__ import annotations

import hashlib
import os
import platform
import sys
from pathlib import Path
from typing import Any, Iterable

from . import kernel as K

_ROOT = Path(__file__).resolve().parents[1]
#: Source files compiled into the kernels (globs relative to the ``pamtune`` package).
COMPILED_SOURCES: tuple[str, ...] = ("models/*.py", "control/pid.py", "params/spec.py", "sim/kernel.py",
                                     "sim/backends.py", "sim/cache.py", "bench/virtual.py")


def source_files(patterns: Iterable[str] = COMPILED_SOURCES) -> list[Path]:
    """The files matched by ``patterns`` (sorted, without duplicates)."""
    return sorted({p for pat in patterns for p in _ROOT.glob(pat)})


def toolchain() -> dict[str, str]:
    """Versions and the CPU the machine code is generated for: Python, NumPy, numba, llvmlite,
    the host CPU's name and feature string as LLVM sees them (and numba's overrides of both)."""
    import numba
    import numpy
    import llvmlite
    from llvmlite import binding as ll

    try:
        cpu, features = ll.get_host_cpu_name(), ll.get_host_cpu_features().flatten()
    except Exception:  # pragma: no cover - llvmlite without host introspection
        cpu, features = platform.processor(), ""
    return {"python": sys.version, "numpy": numpy.__version__, "numba": numba.__version__,
            "llvmlite": llvmlite.__version__, "cpu": cpu, "cpu_features": features,
            "NUMBA_CPU_NAME": os.environ.get("NUMBA_CPU_NAME", ""),
            "NUMBA_CPU_FEATURES": os.environ.get("NUMBA_CPU_FEATURES", "")}


def layout() -> dict[str, Any]:
    """The kernel's data layout as the imported code defines it."""
    return {"kernel_fields": sorted(K.KERNEL_INDEX.items(), key=lambda kv: kv[1]), "derived": K.DERIVED,
            "states": K.STATE_NAMES, "outputs": K.OUT_FIELDS, "signals": K.REC_SIGNALS, "options": K.OPT_NAMES}


def layout_id(lay: dict[str, Any] | None = None) -> int:
    """A 62-bit hash of :func:`layout` (an int, so that a compiled kernel can return it)."""
    h = hashlib.sha256(repr(lay if lay is not None else layout()).encode())
    return int.from_bytes(h.digest()[:8], "little") >> 2


#: The layout hash of the imported code; compiled into every kernel, which returns it.
LAYOUT_ID: int = layout_id()


def kernel_digest(files: Iterable[Path] | None = None, tools: dict[str, str] | None = None) -> str:
    """Hash of everything the compiled kernels depend on: the content of every compiled source
    file, the toolchain and CPU (:func:`toolchain`) and the layout."""
    h = hashlib.sha256()
    for f in (source_files() if files is None else files):
        h.update(str(Path(f).relative_to(_ROOT) if Path(f).is_relative_to(_ROOT) else Path(f).name).encode())
        h.update(b"\0")
        h.update(Path(f).read_bytes())
    for k, v in sorted((toolchain() if tools is None else tools).items()):
        h.update(f"{k}={v}\n".encode())
    h.update(str(LAYOUT_ID).encode())
    return h.hexdigest()[:24]


def _cache_dir(dispatcher: Any) -> Path | None:
    try:
        return Path(dispatcher._cache._cache_path)
    except AttributeError:  # no cache (PAMTUNE_NO_CACHE) or numba internals changed
        return None


def _cache_prefix(dispatcher: Any) -> str | None:
    """numba's file-name base of the dispatcher's cache (``module.qualname-line.pyXY``)."""
    try:
        return str(dispatcher._cache._impl.filename_base)
    except AttributeError:  # pragma: no cover - numba internals changed
        return None


def cache_files(dispatcher: Any) -> list[Path]:
    """The on-disk cache files (index and machine code) of ``dispatcher``."""
    d, prefix = _cache_dir(dispatcher), _cache_prefix(dispatcher)
    if d is None or prefix is None or not d.is_dir():
        return []
    return sorted(p for p in d.glob(prefix + ".*") if p.suffix in (".nbi", ".nbc"))


def drop_cache(dispatcher: Any) -> int:
    """Delete ``dispatcher``'s cached machine code; returns how many files went."""
    n = 0
    for f in cache_files(dispatcher):
        try:
            f.unlink()
            n += 1
        except OSError:  # pragma: no cover - another process removed it, or read-only
            pass
    return n


def drop_stale_cache(dispatcher: Any, digest: str | None = None) -> bool:
    """Delete ``dispatcher``'s cached machine code unless it was compiled under ``digest``
    (default :func:`kernel_digest`), and record the digest. Returns True if it was stale."""
    d, prefix = _cache_dir(dispatcher), _cache_prefix(dispatcher)
    if d is None or prefix is None:
        return False
    digest = kernel_digest() if digest is None else digest
    stamp = d / f"{prefix}.pamtune-digest"
    try:
        if stamp.is_file() and stamp.read_text() == digest:
            return False
        drop_cache(dispatcher)
        d.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
    except OSError:  # pragma: no cover - read-only cache location: numba will not cache either
        return False
    return True


class CompileNotice:
    """While active, print one line on stderr when ``dispatcher`` really compiles: a cache miss
    of its final signature (the last ``n_literal`` argument types numba literals, for kernels
    specialised with ``numba.literally``), not when it loads its machine code from the on-disk
    cache.

    Parameters
    ----------
    dispatcher : numba dispatcher
    what : str
        What is compiled, e.g. ``"the simulator kernel for rk4, iso6358 valves, ..."``.
    n_literal : int
        How many trailing arguments the final signature has as literals.
    """

    def __init__(self, dispatcher: Any, what: str, n_literal: int = 0):
        from numba.core import event

        notice = self

        class _Listener(event.Listener):
            def on_start(self, ev: Any) -> None:
                data = ev.data or {}
                if notice.said or data.get("dispatcher") is not dispatcher:
                    return
                import numba
                args = tuple(data.get("args") or ())
                if n_literal and not (len(args) >= n_literal and all(
                        isinstance(t, numba.types.Literal) for t in args[-n_literal:])):
                    return  # the first, non-literal typing attempt of a literally() kernel
                notice.said = True
                print(f"pamtune: compiling {what} (first use on this machine, ~20-40 s; cached afterwards)",
                      file=sys.stderr, flush=True)

            def on_end(self, ev: Any) -> None:
                pass

        self.said = False
        self._listener = _Listener()

    def __enter__(self) -> "CompileNotice":
        from numba.core import event
        event.register("numba:compile", self._listener)
        return self

    def __exit__(self, *exc: Any) -> None:
        from numba.core import event
        event.unregister("numba:compile", self._listener)


class StaleKernelError(RuntimeError):
    """A compiled kernel was built for another data layout than the imported code's."""


def check_layout(reported: int, where: str = "kernel") -> None:
    """Raise :class:`StaleKernelError` unless a compiled kernel's ``reported`` layout hash is
    :data:`LAYOUT_ID`."""
    if int(reported) != LAYOUT_ID:
        raise StaleKernelError(f"the compiled {where} was built for another parameter/state layout "
                               f"(layout {int(reported):#x}, this code {LAYOUT_ID:#x})")


__all__ = ["COMPILED_SOURCES", "CompileNotice", "LAYOUT_ID", "StaleKernelError", "cache_files", "check_layout", "drop_cache",
           "drop_stale_cache", "kernel_digest", "layout", "layout_id", "source_files", "toolchain"]
