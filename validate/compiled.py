"""The one way the suite compiles a numerical kernel (numba).

Every compiled function is cached on disk and divides as IEEE arithmetic does: ``x / 0`` gives inf or
NaN, as in NumPy, instead of raising. Python's rule puts a zero-divisor test and an exception path in
every division, which keeps LLVM from vectorizing the loops; the collinearity equations of the
resection ran 3.6 x slower with it. The kernels test their inputs for finiteness themselves.

A kernel compiles once per signature, and numba's array type includes whether the array is writable: a
read-only view (``np.broadcast_to``, a rig's cached intrinsics, a pandas column) and a writable array of
the same shape compile the kernel twice. The resection's kernel took 5 s to compile a second time on the
main job's first run; arrays handed to a kernel go through :func:`kernel_array`.
"""

from __future__ import annotations

import numpy as np
from numba import njit


def kernel(fn=None, **options):
    """``numba.njit`` with the suite's options (``cache=True``, ``error_model='numpy'``); extra options, e.g.
    ``inline='always'`` or ``fastmath=True``, pass through. Use as ``@kernel`` or ``@kernel(...)``."""
    compile_ = njit(cache=True, error_model="numpy", **options)
    return compile_ if fn is None else compile_(fn)


def kernel_array(a, dtype=float) -> np.ndarray:
    """``a`` as a C-contiguous, writable array of ``dtype`` (a copy only where it is neither), so that
    every call of a kernel sees one array type (see the module's note)."""
    return np.require(a, dtype=dtype, requirements="CW")
