"""The one way the suite compiles a numerical kernel (numba).

Every compiled function is cached on disk and divides as IEEE arithmetic does: ``x / 0`` gives inf or
NaN, as in NumPy, instead of raising. Python's rule puts a zero-divisor test and an exception path in
every division, which keeps LLVM from vectorizing the loops; the collinearity equations of the
resection ran 3.6 x slower with it. The kernels test their inputs for finiteness themselves.
"""

from __future__ import annotations

from numba import njit


def kernel(fn=None, **options):
    """``numba.njit`` with the suite's options (``cache=True``, ``error_model='numpy'``); extra options, e.g.
    ``inline='always'`` or ``fastmath=True``, pass through. Use as ``@kernel`` or ``@kernel(...)``."""
    compile_ = njit(cache=True, error_model="numpy", **options)
    return compile_ if fn is None else compile_(fn)
