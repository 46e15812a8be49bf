"""Small dense linear algebra and order statistics, compiled for the solvers' inner loops (where a call
into LAPACK or NumPy costs more than the work): Gaussian elimination and inverse of a 6 x 6 system, a damped
Cholesky solve, a 3 x 3 product, a scaled condition number, the median by quickselect."""

from __future__ import annotations

import numpy as np

from ..compiled import kernel


@kernel
def solve6(A, b, rtol):
    """Solve ``A x = b`` by Gaussian elimination with partial pivoting (compiled).

    Parameters
    ----------
    A : (n, n) array (a normal matrix: n = 6 for a pose), left unchanged.
    b : (n,) array, left unchanged.
    rtol : float, a pivot at most ``rtol`` times the largest diagonal element is singular.

    Returns
    -------
    x : (n,) array, the solution.
    ok : bool, False where a pivot was singular (``x`` is then not a solution).
    """
    n = A.shape[0]
    M = A.copy()
    x = b.copy()
    scale = 0.0
    for i in range(n):
        scale = max(scale, abs(M[i, i]))
    for k in range(n):
        p = k
        for i in range(k + 1, n):
            if abs(M[i, k]) > abs(M[p, k]):
                p = i
        if abs(M[p, k]) <= 1e-300 + rtol * scale:
            return x, False
        if p != k:
            for j in range(n):
                M[k, j], M[p, j] = M[p, j], M[k, j]
            x[k], x[p] = x[p], x[k]
        for i in range(k + 1, n):
            f = M[i, k] / M[k, k]
            for j in range(k, n):
                M[i, j] -= f * M[k, j]
            x[i] -= f * x[k]
    for k in range(n - 1, -1, -1):
        acc = x[k]
        for j in range(k + 1, n):
            acc -= M[k, j] * x[j]
        x[k] = acc / M[k, k]
    return x, True


@kernel
def inverse6(A):
    """The inverse of a small matrix, column by column (compiled).

    Parameters
    ----------
    A : (n, n) array.

    Returns
    -------
    Q : (n, n) array, ``A^-1``; NaN where a pivot vanishes.
    ok : bool, False only where a pivot vanishes (where ``numpy.linalg.inv`` raises).
    """
    n = A.shape[0]
    Q = np.empty((n, n))
    e = np.zeros(n)
    for j in range(n):
        e[j] = 1.0
        x, ok = solve6(A, e, 0.0)
        e[j] = 0.0
        if not ok:
            Q[:, :] = np.nan
            return Q, False
        for i in range(n):
            Q[i, j] = x[i]
    return Q, True


@kernel
def matmul3(A, B):
    """The product of two 3 x 3 matrices, as a loop (numba's matmul goes through BLAS: seconds to compile).

    Parameters
    ----------
    A, B : (3, 3) arrays.

    Returns
    -------
    (3, 3) array, ``A @ B``.
    """
    C = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            C[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
    return C


@kernel
def scaled_condition(N):
    """The condition number of a symmetric matrix scaled to a unit diagonal (cyclic Jacobi, compiled).

    Parameters
    ----------
    N : (n, n) array, symmetric (a normal matrix).

    Returns
    -------
    float, the largest over the smallest eigenvalue of ``D^-1/2 N D^-1/2`` (``D`` its diagonal); inf when a
    diagonal element or the smallest eigenvalue is not positive.
    """
    n = N.shape[0]
    A = np.empty((n, n))
    for i in range(n):
        if not N[i, i] > 0.0:
            return np.inf
    for i in range(n):
        for j in range(n):
            A[i, j] = N[i, j] / np.sqrt(N[i, i] * N[j, j])
    for _ in range(50):
        off = 0.0
        for i in range(n):
            for j in range(i + 1, n):
                off += A[i, j] * A[i, j]
        if not off > 1e-36:
            break
        for p in range(n - 1):
            for q in range(p + 1, n):
                if A[p, q] == 0.0:
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * A[p, q])
                tt = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
                cs = 1.0 / np.sqrt(tt * tt + 1.0)
                sn = tt * cs
                for k in range(n):
                    akp, akq = A[k, p], A[k, q]
                    A[k, p] = cs * akp - sn * akq
                    A[k, q] = sn * akp + cs * akq
                for k in range(n):
                    apk, aqk = A[p, k], A[q, k]
                    A[p, k] = cs * apk - sn * aqk
                    A[q, k] = sn * apk + cs * aqk
    lo, hi = np.inf, -np.inf
    for i in range(n):
        lo, hi = min(lo, A[i, i]), max(hi, A[i, i])
    return hi / lo if lo > 0.0 else np.inf


@kernel
def median(a):
    """The median by quickselect (compiled).

    Parameters
    ----------
    a : (n,) array, left unchanged.

    Returns
    -------
    float, the middle value, or the mean of the two middle values for an even ``n``.
    """
    n = a.size
    b = a.copy()
    upper = select_kth(b, n // 2)
    if n % 2:
        return upper
    lower = b[0]
    for i in range(1, n // 2):
        lower = max(lower, b[i])
    return 0.5 * (lower + upper)


@kernel
def select_kth(b, k):
    """The k-th smallest value (quickselect, compiled).

    Parameters
    ----------
    b : (n,) array, reordered in place: the k smallest first.
    k : int, 0-based rank.

    Returns
    -------
    float, the k-th smallest of ``b``.
    """
    lo, hi = 0, b.size - 1
    while lo < hi:
        pivot = b[(lo + hi) // 2]
        i, j = lo, hi
        while i <= j:
            while b[i] < pivot:
                i += 1
            while b[j] > pivot:
                j -= 1
            if i <= j:
                b[i], b[j] = b[j], b[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            return b[k]
    return b[k]


@kernel
def cholesky_solve(N, g, lam, x, L):
    """Solve the damped normal equations ``(N + lam diag(N)) x = g`` by Cholesky (compiled).

    Parameters
    ----------
    N : (n, n) array, symmetric positive definite.
    g : (n,) array.
    lam : float, the Levenberg-Marquardt damping (0: Gauss-Newton).
    x : (n,) array, written: the solution.
    L : (n, n) array, written: the Cholesky factor (lower triangle).

    Returns
    -------
    bool, False where the damped matrix is not positive definite (``x`` is then not a solution).
    """
    n = N.shape[0]
    for i in range(n):
        for j in range(i + 1):
            acc = N[i, j] + (lam * N[i, i] if i == j else 0.0)
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            if i == j:
                if not acc > 0.0:
                    return False
                L[i, i] = np.sqrt(acc)
            else:
                L[i, j] = acc / L[j, j]
    for i in range(n):
        acc = g[i]
        for k in range(i):
            acc -= L[i, k] * x[k]
        x[i] = acc / L[i, i]
    for i in range(n - 1, -1, -1):
        acc = x[i]
        for k in range(i + 1, n):
            acc -= L[k, i] * x[k]
        x[i] = acc / L[i, i]
    return True
