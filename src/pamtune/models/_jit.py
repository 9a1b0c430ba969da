"""Marks a physics function as compilable into the simulator kernels.

``@physics`` registers the function with numba (``register_jitable``; LLVM inlines it into the
kernel. IR-level ``inline="always"`` made the first compile take 136 s instead of 4 s, for no
speed gain):
in Python the function stays a plain function (it works on NumPy arrays through the ufuncs it
uses); when a numba-compiled kernel calls it, numba compiles it into the kernel. A GPU backend
(numba.cuda) can compile the same functions, so the physics is written once.
"""
from __future__ import annotations

from typing import Callable, TypeVar

F = TypeVar("F", bound=Callable)

try:
    from numba.extending import register_jitable
except ImportError:  # pragma: no cover - numba is a declared dependency
    register_jitable = None


def physics(fn: F) -> F:
    """Register ``fn`` for compiled kernels; return it unchanged."""
    if register_jitable is not None:
        register_jitable(fn)
    return fn


def physics_inline(fn: F) -> F:
    """Like :func:`physics`, but numba inlines ``fn`` into its caller at the IR level. For the
    simulator's per-lane step functions: LLVM will not inline functions that large by itself, and
    a lane loop that calls a function cannot vectorise."""
    if register_jitable is not None:
        register_jitable(inline="always")(fn)
    return fn
