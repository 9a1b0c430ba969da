"""Marks a physics function as compilable into the simulator kernels.

``@physics`` registers the function with numba (``register_jitable``, inlined into its caller):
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
    """Register ``fn`` for inlining into compiled kernels; return it unchanged."""
    if register_jitable is not None:
        # a fresh options dict per function: register_jitable pops 'inline' from the dict it is given
        register_jitable(inline="always")(fn)
    return fn
