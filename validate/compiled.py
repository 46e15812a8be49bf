"""The one way the suite compiles a numerical kernel (numba).

Every compiled function is cached on disk and divides as IEEE arithmetic does: ``x / 0`` gives inf or
NaN, as in NumPy, instead of raising. Python's rule puts a zero-divisor test and an exception path in
every division, which keeps LLVM from vectorizing the loops; the collinearity equations of the
resection ran 3.6 x slower with it. The kernels test their inputs for finiteness themselves.

A kernel compiles once per signature, and numba's array type includes whether the array is writable: a
read-only view (``np.broadcast_to``, a rig's cached intrinsics, a pandas column) and a writable array of
the same shape compile the kernel twice. The resection's kernel took 5 s to compile a second time on the
main job's first run; arrays handed to a kernel go through :func:`kernel_array`.

numba's cache is kept per source file: a kernel's cached machine code holds the kernels it calls from
other files, and numba does not notice when those files change (numba issues #1833 and #8396). After an
in-place upgrade that changed only :func:`rigval.geometry.camera.project_point`, the resection would have
gone on projecting with the old code. The suite's kernels are therefore cached under a stamp of every
source file their code can come from (:data:`KERNEL_SOURCES`): a change to any of them compiles them
all again.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

import numpy as np
from numba import njit
from numba.core import caching

_PACKAGE = Path(__file__).resolve().parent
#: the package's folders and modules that the kernels' code and frozen constants come from
KERNEL_SOURCES = ("compiled.py", "geometry", "estimator")


@functools.lru_cache(maxsize=None)
def kernel_sources_digest() -> str:
    """SHA-256 (hex) of the paths and contents of every Python file of :data:`KERNEL_SOURCES`, in order.

    Returns
    -------
    str, 64 hex digits; the same in every process of one installation, until one of the files changes.
    """
    digest = hashlib.sha256()
    for entry in KERNEL_SOURCES:
        path = _PACKAGE / entry
        for file in sorted(path.rglob("*.py")) if path.is_dir() else [path]:
            digest.update(file.relative_to(_PACKAGE).as_posix().encode() + b"\0" + file.read_bytes() + b"\0")
    return digest.hexdigest()


def _stamped(locator):
    """numba's cache ``locator`` class, for the suite's files only, with :func:`kernel_sources_digest` and
    the kernel's module name in the stamp each cache index is checked against."""
    class Stamped(locator):
        @classmethod
        def from_function(cls, py_func, py_file):
            if not Path(py_file).resolve().is_relative_to(_PACKAGE):
                return None
            found = super().from_function(py_func, py_file)
            if found is not None:
                found.module = py_func.__module__
            return found

        def get_source_stamp(self):
            # the module's name too: the same files imported under another name (the source folder
            # ``validate`` on the path) would leave machine code whose globals name modules not importable
            return super().get_source_stamp(), kernel_sources_digest(), self.module

    Stamped.__name__ = Stamped.__qualname__ = f"Stamped{locator.__name__}"
    return Stamped


if not any(c.__name__.startswith("Stamped") for c in caching.CacheImpl._locator_classes):
    caching.CacheImpl._locator_classes[:0] = [_stamped(c) for c in (
        caching.UserProvidedCacheLocator, caching.InTreeCacheLocator, caching.UserWideCacheLocator)]


def kernel(fn=None, **options):
    """``numba.njit`` with the suite's options (``cache=True``, ``error_model='numpy'``); extra options, e.g.
    ``inline='always'`` or ``fastmath=True``, pass through. Use as ``@kernel`` or ``@kernel(...)``.

    Parameters
    ----------
    fn : function, optional, the function compiled (``@kernel``); omitted with options (``@kernel(...)``).
    **options : numba's ``njit`` options.

    Returns
    -------
    numba dispatcher, or the decorator that makes one.
    """
    compile_ = njit(cache=True, error_model="numpy", **options)
    return compile_ if fn is None else compile_(fn)


def kernel_array(a, dtype=float) -> np.ndarray:
    """An array as a C-contiguous, writable array of ``dtype`` (a copy only where it is neither), so that
    every call of a kernel sees one array type (see the module's note).

    Parameters
    ----------
    a : array_like
    dtype : the NumPy dtype.

    Returns
    -------
    ndarray, ``a`` itself where it is one already.
    """
    if type(a) is np.ndarray and a.dtype == dtype and a.flags.c_contiguous and a.flags.writeable:
        return a                            # what np.require returns, without its 1.5 us
    return np.require(a, dtype=dtype, requirements="CW")
