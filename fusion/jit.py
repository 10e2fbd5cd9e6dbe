"""Compilation of the hot numerical kernels with numba, when numba is there.

``kernel`` marks a function written in the subset of Python and numpy that numba compiles
(scalars, tuples, contiguous float arrays, ``@``). With numba installed it is compiled on
first call in nopython mode and cached beside its module (``__pycache__``), so a process
pays the compilation once per source change, not per start. Without numba, or with
``NUMBA_DISABLE_JIT=1`` in the environment (numba's own switch), the same source runs as
plain Python: slower, with the same results to rounding.

A kernel compiles once per argument-type signature. The callers pass float64 scalars,
tuples of float64 and C-contiguous float64 arrays only, and ``fusion.warmup.warm_up`` (a
module above the kernels: this one imports none of them) calls every kernel once with those
types before the service opens its sensors, so no sample waits for the compiler.

Each kernel keeps its Python original as ``.py_func`` (numba's attribute; set here too when
nothing is compiled), so tests can compare the two.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

Fn = TypeVar("Fn", bound=Callable[..., Any])

_numba: Any
try:
    import numba as _numba
except ImportError:  # pragma: no cover - numba is a declared dependency
    _numba = None

COMPILED: bool = _numba is not None and not _numba.config.DISABLE_JIT


def kernel(fn: Fn) -> Fn:
    """Compile ``fn`` with ``numba.njit(cache=True)``, or return it unchanged."""
    if not COMPILED:
        setattr(fn, "py_func", fn)  # noqa: B010 - the attribute numba's dispatchers carry
        return fn
    return cast(Fn, _numba.njit(cache=True, nogil=True)(fn))
