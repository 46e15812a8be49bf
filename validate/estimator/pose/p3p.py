"""The perspective-three-point problem, compiled: up to four camera poses from three rays and three points.

Grunert's solution in the form of Haralick et al. (1994, "Review and analysis of solutions of the
three point perspective pose estimation problem", IJCV 13(3)): the depths ``s2 = u s1`` and
``s3 = v s1`` of the three points along their unit rays make a quartic in ``v``; each real root
gives the depths, which are polished by Gauss-Newton on the three distance equations, and the
rotation follows from the two triangles (camera-frame points against world points). The solver is
a plain kernel over arrays so that acquisition (:mod:`.acquisition`) can try tens of thousands of
LED triples in one call; it is checked against OpenCV's ``solveP3P`` in the tests.
"""

from __future__ import annotations

import numpy as np
from ...compiled import kernel

#: Floats of scratch space :func:`p3p` needs.
WORK_SIZE = 36


@kernel
def _quartic_positive_roots(a4, a3, a2, a1, a0, out, crit) -> int:
    """Positive real roots of ``a4 x^4 + ... + a0`` (``a4 != 0``) into ``out`` (4,), ascending; returns
    their number (``crit``: scratch of 5 floats).

    The quartic is monotone between the real roots of its derivative (a cubic, solved in closed
    form), so each sign change in ``(0, bound]`` is bracketed and found by Newton steps kept inside
    the bracket; ``bound`` is the smaller of Cauchy's and Fujiwara's bounds on every root. (P3P needs
    positive roots only: a depth ratio. Searching from 0, within the tighter bound, halves the steps.)"""
    b3, b2, b1, b0 = a3 / a4, a2 / a4, a1 / a4, a0 / a4
    cauchy = 1.0 + max(abs(b3), abs(b2), abs(b1), abs(b0))
    fujiwara = 2.0 * max(abs(b3), np.sqrt(abs(b2)), np.cbrt(abs(b1)), np.sqrt(np.sqrt(0.5 * abs(b0))))
    bound = min(cauchy, fujiwara)
    # critical points: roots of 4x^3 + 3 b3 x^2 + 2 b2 x + b1, i.e. x^3 + p2 x^2 + p1 x + p0
    p2, p1, p0 = 0.75 * b3, 0.5 * b2, 0.25 * b1
    q = (3.0 * p1 - p2 * p2) / 9.0
    r = (9.0 * p2 * p1 - 27.0 * p0 - 2.0 * p2 * p2 * p2) / 54.0
    disc = q * q * q + r * r
    nc = 1
    crit[0] = 0.0
    if disc > 0.0:
        sq = np.sqrt(disc)
        x = np.cbrt(r + sq) + np.cbrt(r - sq) - p2 / 3.0
        if 0.0 < x < bound:
            crit[nc] = x
            nc += 1
    else:
        theta = np.arccos(min(1.0, max(-1.0, r / np.sqrt(-q * q * q)))) if q < 0.0 else 0.0
        m = 2.0 * np.sqrt(-q) if q < 0.0 else 0.0
        for k in range(3):
            x = m * np.cos((theta + 2.0 * np.pi * k) / 3.0) - p2 / 3.0
            if 0.0 < x < bound:
                crit[nc] = x
                nc += 1
    for i in range(2, nc):                  # insertion sort of at most three values
        x, m = crit[i], i
        while m > 1 and crit[m - 1] > x:
            crit[m] = crit[m - 1]
            m -= 1
        crit[m] = x
    n = 0
    lo = 0.0
    for i in range(1, nc + 1):
        hi = crit[i] if i < nc else bound
        flo = (((lo + b3) * lo + b2) * lo + b1) * lo + b0
        fhi = (((hi + b3) * hi + b2) * hi + b1) * hi + b0
        if flo == 0.0 and lo > 0.0:
            if n == 0 or out[n - 1] != lo:
                out[n] = lo
                n += 1
        elif flo * fhi < 0.0:
            # safeguarded Newton: a step leaving the bracket is replaced by bisection
            a, b = lo, hi
            x = 0.5 * (a + b)
            for _ in range(60):
                fx = (((x + b3) * x + b2) * x + b1) * x + b0
                if fx == 0.0:
                    break
                if (fx < 0.0) == (flo < 0.0):
                    a = x
                else:
                    b = x
                dfx = ((4.0 * x + 3.0 * b3) * x + 2.0 * b2) * x + b1
                step = fx / dfx if dfx != 0.0 else np.inf
                xn = x - step
                if not (a < xn < b):
                    xn = 0.5 * (a + b)
                if abs(xn - x) <= 1e-14 * (1.0 + abs(x)):
                    x = xn
                    break
                x = xn
            out[n] = x
            n += 1
        lo = hi
    return n


@kernel
def _frame(p0, p1, p2, F) -> bool:
    """Orthonormal frame (columns of ``F``) of a triangle: x along p0->p1, z normal to the triangle."""
    e1x, e1y, e1z = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
    n1 = np.sqrt(e1x * e1x + e1y * e1y + e1z * e1z)
    if not n1 > 0.0:
        return False
    e1x, e1y, e1z = e1x / n1, e1y / n1, e1z / n1
    wx, wy, wz = p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]
    e3x, e3y, e3z = e1y * wz - e1z * wy, e1z * wx - e1x * wz, e1x * wy - e1y * wx
    n3 = np.sqrt(e3x * e3x + e3y * e3y + e3z * e3z)
    if not n3 > 0.0:
        return False
    e3x, e3y, e3z = e3x / n3, e3y / n3, e3z / n3
    F[0, 0], F[1, 0], F[2, 0] = e1x, e1y, e1z
    F[0, 1], F[1, 1], F[2, 1] = e3y * e1z - e3z * e1y, e3z * e1x - e3x * e1z, e3x * e1y - e3y * e1x
    F[0, 2], F[1, 2], F[2, 2] = e3x, e3y, e3z
    return True


@kernel
def p3p(j, P, R_out, t_out, work) -> int:
    """Camera poses ``T_cam_world`` that put world points ``P`` (3, 3), mm, on unit rays ``j`` (3, 3)
    (camera frame, one per row) in front of the camera.

    The solver allocates nothing, for it runs inside loops over hundreds of thousands of triples.

    Parameters
    ----------
    j : (3, 3) array, the unit rays, one per row, camera frame.
    P : (3, 3) array, the world points, one per row, mm.
    R_out, t_out : (4, 3, 3) and (4, 3) arrays, filled with up to four solutions (``X_cam = R X + t``, mm).
    work : (:data:`WORK_SIZE`,) array, scratch space.

    Returns
    -------
    int, the number of solutions written (0 for a degenerate triple: collinear points or rays).
    """
    ca = j[1, 0] * j[2, 0] + j[1, 1] * j[2, 1] + j[1, 2] * j[2, 2]     # cos alpha: rays 2, 3
    cb = j[0, 0] * j[2, 0] + j[0, 1] * j[2, 1] + j[0, 2] * j[2, 2]     # cos beta: rays 1, 3
    cg = j[0, 0] * j[1, 0] + j[0, 1] * j[1, 1] + j[0, 2] * j[1, 2]     # cos gamma: rays 1, 2
    a2 = (P[1, 0] - P[2, 0]) ** 2 + (P[1, 1] - P[2, 1]) ** 2 + (P[1, 2] - P[2, 2]) ** 2
    b2 = (P[0, 0] - P[2, 0]) ** 2 + (P[0, 1] - P[2, 1]) ** 2 + (P[0, 2] - P[2, 2]) ** 2
    c2 = (P[0, 0] - P[1, 0]) ** 2 + (P[0, 1] - P[1, 1]) ** 2 + (P[0, 2] - P[1, 2]) ** 2
    if not (a2 > 0.0 and b2 > 0.0 and c2 > 0.0):
        return 0
    amc = (a2 - c2) / b2
    apc = (a2 + c2) / b2
    A4 = (amc - 1.0) ** 2 - 4.0 * c2 / b2 * ca * ca
    A3 = 4.0 * (amc * (1.0 - amc) * cb - (1.0 - apc) * ca * cg + 2.0 * c2 / b2 * ca * ca * cb)
    A2 = 2.0 * (amc * amc - 1.0 + 2.0 * amc * amc * cb * cb + 2.0 * (b2 - c2) / b2 * ca * ca
                - 4.0 * apc * ca * cb * cg + 2.0 * (b2 - a2) / b2 * cg * cg)
    A1 = 4.0 * (-amc * (1.0 + amc) * cb + 2.0 * a2 / b2 * cg * cg * cb - (1.0 - apc) * ca * cg)
    A0 = (1.0 + amc) ** 2 - 4.0 * a2 / b2 * cg * cg
    scale = max(abs(A4), abs(A3), abs(A2), abs(A1), abs(A0))
    if not scale > 0.0 or abs(A4) < 1e-12 * scale:
        return 0
    roots = work[0:4]
    nr = _quartic_positive_roots(A4, A3, A2, A1, A0, roots, work[31:36])
    if nr == 0:
        return 0
    FP = work[4:13].reshape(3, 3)
    if not _frame(P[0], P[1], P[2], FP):
        return 0
    FQ = work[13:22].reshape(3, 3)
    Q = work[22:31].reshape(3, 3)
    n = 0
    for i in range(nr):
        v = roots[i]
        den = 2.0 * (cg - v * ca)
        if v <= 0.0 or abs(den) < 1e-12:
            continue
        u = ((amc - 1.0) * v * v - 2.0 * amc * cb * v + 1.0 + amc) / den
        d1 = 1.0 + v * v - 2.0 * v * cb
        if u <= 0.0 or not d1 > 0.0:
            continue
        s0 = np.sqrt(b2 / d1)
        s1, s2 = u * s0, v * s0
        # Gauss-Newton on f = (|Q2-Q3|^2 - a^2, |Q1-Q3|^2 - b^2, |Q1-Q2|^2 - c^2) over the depths
        for _ in range(3):
            f0 = s1 * s1 + s2 * s2 - 2.0 * s1 * s2 * ca - a2
            f1 = s0 * s0 + s2 * s2 - 2.0 * s0 * s2 * cb - b2
            f2 = s0 * s0 + s1 * s1 - 2.0 * s0 * s1 * cg - c2
            # Jacobian rows: (0, j01, j02), (j10, 0, j12), (j20, j21, 0); solved by Cramer's rule
            j01, j02 = 2.0 * (s1 - s2 * ca), 2.0 * (s2 - s1 * ca)
            j10, j12 = 2.0 * (s0 - s2 * cb), 2.0 * (s2 - s0 * cb)
            j20, j21 = 2.0 * (s0 - s1 * cg), 2.0 * (s1 - s0 * cg)
            det = j01 * j12 * j20 + j02 * j10 * j21
            if abs(det) < 1e-12 * (1.0 + b2) ** 1.5:
                break
            d0 = (j01 * j12 * f2 + j02 * j21 * f1 - j12 * j21 * f0) / det
            d1 = (j12 * j20 * f0 + j02 * j10 * f2 - j02 * j20 * f1) / det
            d2 = (j10 * j21 * f0 + j01 * j20 * f1 - j01 * j10 * f2) / det
            s0, s1, s2 = s0 - d0, s1 - d1, s2 - d2
        if not (s0 > 0.0 and s1 > 0.0 and s2 > 0.0):
            continue
        for c in range(3):
            Q[0, c], Q[1, c], Q[2, c] = s0 * j[0, c], s1 * j[1, c], s2 * j[2, c]
        if not _frame(Q[0], Q[1], Q[2], FQ):
            continue
        for r in range(3):
            for c in range(3):
                R_out[n, r, c] = FQ[r, 0] * FP[c, 0] + FQ[r, 1] * FP[c, 1] + FQ[r, 2] * FP[c, 2]
        for r in range(3):
            t_out[n, r] = Q[0, r] - (R_out[n, r, 0] * P[0, 0] + R_out[n, r, 1] * P[0, 1] + R_out[n, r, 2] * P[0, 2])
        n += 1
    return n
