"""Compiled numerical kernels: numba (LLVM) with an on-disk cache.

The cores (plant, shaper reference, PD, PPF, RLS) keep their state in numpy
arrays and advance it with small functions decorated with :func:`kernel`. The
Python classes that the nodes use call a kernel once per sample; the ROS-free
loop (:mod:`flexarm_ros.runs.closed_loop`) calls the very same kernels from a compiled
loop. Both therefore run the same arithmetic, bit for bit.

Kernels are compiled on first use and cached beside their module (``make``
warms the cache through :mod:`flexarm_ros.runs.warm`). ``FLEXARM_JIT=0`` runs them as plain Python,
for debugging or coverage: the same code, about 100 times slower.
"""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable
from types import ModuleType
from typing import Any, TypeVar

import numpy as np

F = TypeVar("F", bound=Callable[..., Any])

ENABLED = os.environ.get("FLEXARM_JIT", "1") != "0"


def _numba() -> ModuleType:
    """numba, imported without its hook for ``coverage`` unless coverage is running.

    numba 0.68 imports ``coverage`` whenever it is installed (``numba.misc.coverage_support``,
    to report the lines of compiled code to a running coverage). The test extras install
    it (colcon-core needs pytest-cov): 90 ms of ``python -X importtime`` in every process
    that loads a kernel (each node, the orchestrator, a run in process), 50-60 ms of such
    a process's start measured from outside (benchmarks/results.md, "Whole commands").
    When no coverage runs in this process (it would have imported ``coverage`` already),
    ``coverage`` is hidden for the length of numba's import, and is importable again
    afterwards.
    """
    if "numba" in sys.modules:
        return sys.modules["numba"]
    hide = "coverage" not in sys.modules
    if hide:
        sys.modules["coverage"] = None  # type: ignore[assignment]  # import raises
    try:
        import numba
    finally:
        if hide and sys.modules.get("coverage", 0) is None:
            del sys.modules["coverage"]
    return numba


def kernel(fn: F) -> F:
    """Compile ``fn`` in nopython mode (cached) unless ``FLEXARM_JIT=0``."""
    if not ENABLED:
        return fn
    return _numba().njit(cache=True, nogil=True)(fn)  # type: ignore[no-any-return]


def record(dtype: np.dtype) -> np.recarray:
    """One zeroed record of ``dtype``: a kernel's named, mutable scalars.

    Kernels take it as an array of one record and write ``rec = r[0]; rec.k += 1``;
    numba compiles that, and NumPy runs it as it stands (``FLEXARM_JIT=0``).
    """
    return np.zeros(1, dtype=dtype).view(np.recarray)


def bind(fn: Callable[..., Any], *fixed: Any, floats: int) -> Callable[..., Any]:
    """``fn`` with its first arguments ``fixed``, called with ``floats`` floats after them:
    ``bind(k, a, b, floats=1)(x)`` returns ``k(a, b, x)``.

    A numba dispatcher finds the compiled version from the types of all its arguments
    at every call: about 3.3 us for the plant's named tuples of arrays, where the kernel
    itself takes under 1 us (``advance``: 4.2 us a call through the dispatcher, 0.9 us
    bound; benchmarks/results.md). Here the version for these arguments is found (loaded
    from the on-disk cache, or compiled) once. ``fixed`` must stay the same objects
    with the same types: named tuples of arrays that are written in place only, as the
    cores keep them. A core that replaces one binds again.
    """
    if not ENABLED:
        return functools.partial(fn, *fixed)
    numba = _numba()
    sig = tuple(fn.typeof_pyval(a) for a in fixed) + (numba.float64,) * floats  # type: ignore[attr-defined]
    fn.compile(sig)                                                             # type: ignore[attr-defined]
    return functools.partial(fn.overloads[sig].entry_point, *fixed)            # type: ignore[attr-defined]
