"""scipy's start without two numpy submodules it loads only to list them.

Importing any of scipy's subpackages (``scipy.linalg``, ``scipy.signal``; numba's first
kernel load imports ``scipy.linalg.cython_blas`` too) builds scipy's array-API namespace
for numpy, ``scipy._lib.array_api_compat.numpy`` (scipy 1.17.1). It copies numpy's
whole namespace, ``from numpy import *`` and every name of ``dir(numpy)``, and so
imports ``numpy.f2py`` and ``numpy.testing``, which nothing here uses (``numpy.ma`` too,
but ``scipy.linalg.eigh`` asks for it). Under ``python -X importtime`` on this 2-core
machine that namespace took 174 ms, and 80 ms without those two. Importing this module
first builds the namespace with them left out of ``numpy.__all__`` and ``dir(numpy)``
for the length of that import; the namespace then hands them out on first use, as numpy
does, so nothing that reads them there changes. A process that has imported them
already (a test session) keeps them. Importing ``flexarm_ros.runs.orchestrator`` and
``flexarm_ros.model.plant`` in a fresh process, 10 rounds taking turns: medians 0.893 s
without it, 0.787 s with it; ``flexarm run pd --duration 0.5 --in-process``, 8 rounds:
the first sample at 1.673 against 1.613 s, the whole command 2.186 against 2.084 s.

Import it before scipy in every module that imports scipy (a second import is free).
"""

from __future__ import annotations

import sys
from typing import Any

UNUSED = ("f2py", "testing")
"""numpy's submodules left out of scipy's copy of numpy's namespace until it is asked."""

NAMESPACE = "scipy._lib.array_api_compat.numpy"


def _start() -> None:
    if NAMESPACE in sys.modules:
        return
    import numpy

    if "__dir__" not in vars(numpy) or not hasattr(numpy, "__all__"):
        return                  # another numpy: nothing to leave out the same way

    left_out = tuple(n for n in UNUSED if f"numpy.{n}" not in sys.modules)
    every, listing = numpy.__all__, numpy.__dir__
    numpy.__all__ = [n for n in every if n not in left_out]
    numpy.__dir__ = lambda: [n for n in listing() if n not in left_out]
    try:
        import scipy._lib.array_api_compat.numpy as namespace
    except ImportError:     # another scipy: it builds its namespace as it will
        return
    finally:
        numpy.__all__, numpy.__dir__ = every, listing

    def on_first_use(name: str) -> Any:
        if name in left_out:
            return getattr(numpy, name)
        raise AttributeError(f"module {NAMESPACE!r} has no attribute {name!r}")

    namespace.__getattr__ = on_first_use  # type: ignore[attr-defined]  # PEP 562


_start()
