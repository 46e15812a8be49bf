"""The spot fit: a maximum-likelihood fit of a pixel-integrated circular Gaussian on a plane background to a
spot's pixels, with the sensor's noise model as weights (shot noise at the stated gain, read noise, the
background's own uncertainty), and the two tests of its residuals that find a second source beside the spot
(a reflection, another LED a few px away): a cubic template of residual asymmetry and a companion test at the
mirror points. Compiled; called from the spot measurement of :mod:`.spots`.
"""

from __future__ import annotations

import math

import numpy as np

from ...compiled import kernel
from ..dense import cholesky_solve

COMPANION_CHI2 = 1.5      # the fit's reduced chi-square above which a second source is looked for


SQRT2 = np.sqrt(2.0)


INV_SQRT2PI = 1.0 / np.sqrt(2.0 * np.pi)


@kernel
def _pixel_profile(x, u, s, E, dEu, dEs):
    """Pixel-integrated unit Gaussian along one axis: E[i] = integral over pixel x[i] (+-0.5) of the
    normal density of mean u and std s, with its derivatives by u and s. ``x`` holds consecutive
    pixels, so each pixel edge (one erf, one exp) is computed once."""
    zm = (x[0] - 0.5 - u) / s
    pm, fm = np.exp(-0.5 * zm * zm) * INV_SQRT2PI, math.erf(zm / SQRT2)
    for i in range(x.size):
        zp = (x[i] + 0.5 - u) / s
        pp, fp = np.exp(-0.5 * zp * zp) * INV_SQRT2PI, math.erf(zp / SQRT2)
        E[i] = 0.5 * (fp - fm)
        dEu[i] = (pm - pp) / s
        dEs[i] = (zm * pm - zp * pp) / s
        zm, pm, fm = zp, pp, fp


# The model's Jacobian by (u, v, s, A, b0, bx, by) is a sum of 8 separable terms, column
# _TERM_COL[k] += (A if _TERM_FLUX[k] else 1) fx[_TERM_P[k]](x) fy[_TERM_Q[k]](y), with the x and y
# functions fx = (Ex, dEx/du, dEx/ds, 1, x - x0) and fy = (Ey, dEy/dv, dEy/ds, 1, y - y0).
_TERM_COL = np.array([0, 1, 2, 2, 3, 4, 5, 6])


_TERM_P = np.array([1, 0, 2, 0, 0, 3, 4, 3])


_TERM_Q = np.array([0, 1, 0, 2, 0, 3, 3, 4])


_TERM_FLUX = np.array([1, 1, 1, 1, 0, 0, 0, 0])


# the 15 products fx[p] fx[p'] (p <= p') by their index _PAIR[p, p']
_PAIR = np.array([[0, 1, 2, 3, 4], [1, 5, 6, 7, 8], [2, 6, 9, 10, 11], [3, 7, 10, 12, 13], [4, 8, 11, 13, 14]])


_PAIR_P = np.array([0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 3, 3, 4])


_PAIR_PP = np.array([0, 1, 2, 3, 4, 1, 2, 3, 4, 2, 3, 4, 3, 4, 4])


@kernel(fastmath=True)
def _fit_system(q, win, use, xa, ya, xs, ys, x0, y0, gain, var0, floor, N, g, fxy, prod, acc):
    """Normal matrix (7, 7), gradient and weighted cost of the spot model at ``q``, each pixel
    weighted by the inverse of its variance under the model at ``q`` (Fisher scoring):
    ``var0 + max(model - floor, 0) / gain`` DN^2 (``gain`` 0: ``var0``).

    The Jacobian is separable (``_TERM_*``), so each sum over the box is a sum over rows of
    row sums of the weights times products of x functions: 20 multiply-adds per pixel. Scratch:
    ``fxy`` (10, n), ``prod`` (n, 20), ``acc`` (n, 20) with n >= the box's side.
    """
    nx, ny = xs.size, ys.size
    fx, fy, wgt, wr = fxy[0:5], fxy[5:10], fxy[10], fxy[11]
    _pixel_profile(xs, q[0], q[2], fx[0], fx[1], fx[2])
    _pixel_profile(ys, q[1], q[2], fy[0], fy[1], fy[2])
    for i in range(nx):
        fx[3, i] = 1.0
        fx[4, i] = xs[i] - x0
        for k in range(15):
            prod[k, i] = fx[_PAIR_P[k], i] * fx[_PAIR_PP[k], i]
        for k in range(5):
            prod[15 + k, i] = fx[k, i]
    for j in range(ny):
        fy[3, j] = 1.0
        fy[4, j] = ys[j] - y0
    A = q[3]
    inv_gain = 1.0 / gain if gain > 0 else 0.0
    cost = 0.0
    for j in range(ny):
        a_ey, b_j = A * fy[0, j], q[4] + q[6] * fy[4, j]
        for i in range(nx):
            model = a_ey * fx[0, i] + b_j + q[5] * fx[4, i]
            wgt[i] = use[j, i] / (var0 + max(model - floor, 0.0) * inv_gain)
            r = win[ya + j, xa + i] - model
            wr[i] = wgt[i] * r
            cost += wr[i] * r
        # row sums into local accumulators (arrays would be reloaded each pixel: they might alias)
        for k in range(20):
            wk = wgt if k < 15 else wr
            sk = 0.0
            for i in range(nx):
                sk += wk[i] * prod[k, i]
            acc[j, k] = sk
    N[:, :] = 0.0
    g[:] = 0.0
    for s in range(8):
        cs = A if _TERM_FLUX[s] else 1.0
        ps, qs = _TERM_P[s], _TERM_Q[s]
        gs = 0.0
        for j in range(ny):
            gs += fy[qs, j] * acc[j, 15 + ps]
        g[_TERM_COL[s]] += cs * gs
        for t in range(s, 8):
            pt, qt = _TERM_P[t], _TERM_Q[t]
            k = _PAIR[ps, pt]
            m = 0.0
            for j in range(ny):
                m += fy[qs, j] * fy[qt, j] * acc[j, k]
            v = cs * (A if _TERM_FLUX[t] else 1.0) * m
            N[_TERM_COL[s], _TERM_COL[t]] += v
            if t != s:
                N[_TERM_COL[t], _TERM_COL[s]] += v
    return cost


@kernel
def _residual_asymmetry(q, win, use, xa, ya, xs, ys, x0, y0, gain, var0, floor, fxy):
    """The odd part of a fitted spot's residuals that no fitted parameter can take up: along each axis their
    projection on the cubic template ``t = e^3 - c e`` (``e`` the distance from the fitted centre, ``c`` making
    ``t`` orthogonal to the background's slope over the pixels used), over its standard deviation under the pixel
    variances, squared and summed. About chi-square with 2 dof for a point-symmetric spot of any width or
    profile; large when a second source (a reflection a few px away) was fitted into one. ``fxy``:
    :func:`_fit_system`'s scratch."""
    nx, ny = xs.size, ys.size
    fx, fy = fxy[0], fxy[5]
    _pixel_profile(xs, q[0], q[2], fx, fxy[1], fxy[2])
    _pixel_profile(ys, q[1], q[2], fy, fxy[6], fxy[7])
    inv_gain = 1.0 / gain if gain > 0 else 0.0
    s2u, s4u, s2v, s4v = 0.0, 0.0, 0.0, 0.0
    for j in range(ny):
        for i in range(nx):
            if use[j, i] > 0.0:
                eu, ev = xs[i] - q[0], ys[j] - q[1]
                s2u += eu * eu
                s4u += eu ** 4
                s2v += ev * ev
                s4v += ev ** 4
    cu, cv = s4u / max(s2u, 1e-300), s4v / max(s2v, 1e-300)
    du, dv, vu, vv = 0.0, 0.0, 0.0, 0.0
    for j in range(ny):
        for i in range(nx):
            if use[j, i] <= 0.0:
                continue
            model = q[3] * fy[j] * fx[i] + q[4] + q[5] * (xs[i] - x0) + q[6] * (ys[j] - y0)
            var = var0 + max(model - floor, 0.0) * inv_gain
            r = win[ya + j, xa + i] - model
            eu, ev = xs[i] - q[0], ys[j] - q[1]
            tu, tv = eu * (eu * eu - cu), ev * (ev * ev - cv)
            du += r * tu
            dv += r * tv
            vu += var * tu * tu
            vv += var * tv * tv
    return du * du / max(vu, 1e-300) + dv * dv / max(vv, 1e-300)


@kernel
def _companion_test(q, win, use, xa, ya, xs, ys, x0, y0, gain, var0, floor, fxy):
    """A second source beside a fitted spot: the residuals' amplitude in a spot-shaped template at a point
    against the same at the point mirrored through the fitted centre (a point-symmetric spot, of any profile,
    leaves them equal), as a squared z-score, the largest over 4 directions x 3 distances (1.5, 2.5 and 3.5 px).
    ``fxy``: :func:`_fit_system`'s scratch (its rows are free after the fit)."""
    nx, ny = xs.size, ys.size
    inv_gain = 1.0 / gain if gain > 0 else 0.0
    _pixel_profile(xs, q[0], q[2], fxy[0], fxy[1], fxy[2])
    _pixel_profile(ys, q[1], q[2], fxy[3], fxy[4], fxy[5])
    res = np.empty((ny, nx))
    wt = np.empty((ny, nx))
    for j in range(ny):
        for i in range(nx):
            model = q[3] * fxy[3, j] * fxy[0, i] + q[4] + q[5] * (xs[i] - x0) + q[6] * (ys[j] - y0)
            wt[j, i] = use[j, i] / (var0 + max(model - floor, 0.0) * inv_gain)
            res[j, i] = win[ya + j, xa + i] - model
    best = 0.0
    for k in range(4):
        ang = k * np.pi / 4.0
        ca, sa = np.cos(ang), np.sin(ang)
        for d in (1.5, 2.5, 3.5):
            amp = np.zeros(2)
            inf = np.zeros(2)
            for side in range(2):
                sgn = 1.0 if side == 0 else -1.0
                _pixel_profile(xs, q[0] + sgn * d * ca, q[2], fxy[6], fxy[7], fxy[8])
                _pixel_profile(ys, q[1] + sgn * d * sa, q[2], fxy[9], fxy[10], fxy[11])
                num, den = 0.0, 0.0
                for j in range(ny):
                    for i in range(nx):
                        t = fxy[6, i] * fxy[9, j]
                        num += wt[j, i] * res[j, i] * t
                        den += wt[j, i] * t * t
                if den <= 0.0:
                    return 0.0
                amp[side] = num / den
                inf[side] = den
            z2 = (amp[0] - amp[1]) ** 2 / (1.0 / inf[0] + 1.0 / inf[1])
            best = max(best, z2)
    return best


@kernel
def fit_gaussian(win, labels, sizes, c, u0, v0, x0, y0, s0, A0, bg, noise, gain, read_var, black, sat, half, close2,
                  min_area, out):
    """Maximum-likelihood fit of a pixel-integrated circular Gaussian on a plane background.

    Model ``A Ex(u, s) Ey(v, s) + b0 + bx (x - x0) + by (y - y0)`` over the box of ``half`` px around
    the pixel ``(x0, y0)``, started at ``(u0, v0)``, without clipped (>= ``sat``) pixels. Pixel variance
    ``read_var + 1/12 + (model - black) / gain`` (DN^2) under the current model (without a read noise
    ``noise^2 + 1/12 + (model - bg) / gain``; without a gain the constant term alone); Fisher
    scoring (Gauss-Newton with the weights of the current model) from the moment centroid, steps
    damped only when they leave the box or make the width or flux non-positive. Writes
    ``out = (u, v, std_u, std_v, reduced chi2, sigma, residual asymmetry)`` (window px; the last
    :func:`_residual_asymmetry`) and returns 1 on convergence, 0 when
    it fails, -1 when another blob comes within ``sqrt(close2)`` px of the start (a close pair). Other
    blobs further away are left out of the fit with a 1 px ring around them. Blobs smaller than
    ``min_area`` px (``sizes[label - 1]``) are noise, not spots: they are fitted as pixels like any other.

    Parameters
    ----------
    win : (h, w) array, the window, DN.
    labels : (h, w) int array, each pixel's blob (0: none).
    sizes : (n,) int array, the blobs' pixel counts (label ``l`` at ``l - 1``).
    c : int, the label of the blob fitted.
    u0, v0 : float, window px, the start (the moment centroid).
    x0, y0 : int, window px, the pixel the box is about.
    s0, A0 : float, the starting width (px) and flux (DN).
    bg, noise : float, DN, the window's background level and noise.
    gain, read_var, black : float, the sensor model: e-/DN, DN^2, DN (a gain of 0: not stated).
    sat : float, DN, the clipping level.
    half : int, px, the box's half width.
    close2 : float, px^2, the squared distance within which another blob makes a close pair.
    min_area : int, px.
    out : (7,) array, written (above).

    Returns
    -------
    int, 1 converged, 0 failed, -1 a close pair.
    """
    h, w = win.shape
    xa, xb, ya, yb = max(x0 - half, 0), min(x0 + half + 1, w), max(y0 - half, 0), min(y0 + half + 1, h)
    nx, ny = xb - xa, yb - ya
    if nx < 3 or ny < 3:
        return 0
    xs = np.arange(xa, xb).astype(np.float64)
    ys = np.arange(ya, yb).astype(np.float64)
    use = np.zeros((ny, nx))
    for j in range(ny):
        for i in range(nx):
            if win[ya + j, xa + i] < sat:
                use[j, i] = 1.0
    # another blob's pixels, and the pixels next to them, are left out
    for yy in range(max(ya - 1, 0), min(yb + 1, h)):
        for xx in range(max(xa - 1, 0), min(xb + 1, w)):
            lab = labels[yy, xx]
            if lab == 0 or lab == c or sizes[lab - 1] < min_area:
                continue
            if (yy - v0) ** 2 + (xx - u0) ** 2 < close2:
                return -1         # a close pair: no single-spot model is right
            for j in range(max(yy - 1 - ya, 0), min(yy + 2 - ya, ny)):
                for i in range(max(xx - 1 - xa, 0), min(xx + 2 - xa, nx)):
                    use[j, i] = 0.0
    n_use = 0
    for j in range(ny):
        for i in range(nx):
            n_use += use[j, i] > 0.0
    if n_use < 12:
        return 0
    # pixel variance (DN^2): the read noise, quantisation and the shot noise of the light above the dark
    # offset ``black`` (EMVA 1288); without a read noise the measured background noise stands for the first
    # two and the background's shot noise, and only the spot's light adds to it
    var0 = (read_var if read_var > 0 else noise * noise) + 1.0 / 12.0
    floor = black if read_var > 0 else bg
    q = np.array([u0, v0, max(s0, 0.4), max(A0, 1e-6), bg, 0.0, 0.0])
    N, g, step, L = np.empty((7, 7)), np.empty(7), np.empty(7), np.empty((7, 7))
    side = max(nx, ny)
    fxy, prod, acc = np.empty((12, side)), np.empty((20, side)), np.empty((side, 20))
    lam = 0.0
    converged = False
    cost = 0.0
    for it in range(30):
        cost = _fit_system(q, win, use, xa, ya, xs, ys, x0, y0, gain, var0, floor, N, g, fxy, prod, acc)
        while True:
            if not cholesky_solve(N, g, lam, step, L):
                return 0
            if (q[2] + step[2] >= 0.25 and q[3] + step[3] > 0.0 and abs(q[0] + step[0] - u0) <= half
                    and abs(q[1] + step[1] - v0) <= half):
                break
            lam = max(10.0 * lam, 1e-2)
            if lam > 1e6:
                return 0
        for a in range(7):
            q[a] += step[a]
        # the step's length in the metric of the parameters' covariance (g' step = step' N step): below
        # 0.01 standard uncertainties the fit has converged, and N at the previous point is its information
        if lam == 0.0 and np.dot(g, step) < 1e-4:
            converged = True
            break
        lam = 0.0
    if not converged:
        return 0
    # the covariance is the inverse of the Fisher information N (unit vectors through the Cholesky factor)
    e = np.zeros(7)
    for k in range(2):
        e[:] = 0.0
        e[k] = 1.0
        if not cholesky_solve(N, e, 0.0, step, L):
            return 0
        out[2 + k] = np.sqrt(max(step[k], 0.0))
    out[0], out[1] = q[0], q[1]
    out[4] = cost / max(n_use - 7, 1)
    out[5] = q[2]
    out[6] = _residual_asymmetry(q, win, use, xa, ya, xs, ys, x0, y0, gain, var0, floor, fxy)
    # a misfit that may be a second source: the companion test (clean spots, chi2 about 1, skip its cost)
    out[7] = _companion_test(q, win, use, xa, ya, xs, ys, x0, y0, gain, var0, floor, fxy) \
        if out[4] > COMPANION_CHI2 else 0.0
    return 1
