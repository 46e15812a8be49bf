"""Data snooping: each observation's residual tested against its own covariance (Baarda's w-test in two
dimensions: chi-square with 2 degrees of freedom), compiled, and the chi-square quantiles the tests use."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.special import chdtri

from ...compiled import kernel


@lru_cache(maxsize=4096)
def chi2_limit(alpha: float, dof: int) -> float:
    """The chi-square quantile a test statistic is compared with.

    Parameters
    ----------
    alpha : float, the test's significance (the probability that a good statistic exceeds the limit).
    dof : int, degrees of freedom.

    Returns
    -------
    float, the quantile of chi-square(``dof``) at 1 - ``alpha``.
    """
    return float(chdtri(dof, alpha))      # scipy.special: scipy.stats is slow to import


@kernel
def observation_test(r, J, used, w0, Q, s2=1.0):
    """Data snooping: each observation's test statistic, chi-square with 2 dof when it is good.

    Parameters
    ----------
    r : (m, 2) residuals, px; J : (m, 2, 6) Jacobian (internal units); used : (m,) bool, the
    observations of the fit; w0 : (m,) a-priori weights 1/sigma^2; Q : (6, 6) inverse of the fit's
    normal matrix; s2 : variance factor (1 when the sigmas are stated, else its estimate).

    Returns
    -------
    (m,) ``r' C^-1 r / s2`` with ``C = I/w0 -+ J Q J'`` the covariance of the residual of a used
    observation (minus) or of the prediction error of an unused one (plus); 0 where a used
    observation has almost no redundancy (it cannot be tested); inf where an unused one's
    prediction is less certain than the observation itself (a label naming an LED near the image
    plane would pass any test on its prediction), or where ``r`` is not finite.
    """
    m = r.shape[0]
    out = np.empty(m)
    JQ = np.empty((2, 6))
    for n in range(m):
        if not (np.isfinite(r[n, 0]) and np.isfinite(r[n, 1])):
            out[n] = np.inf
            continue
        for a in range(2):
            for j in range(6):
                acc = 0.0
                for i in range(6):
                    acc += J[n, a, i] * Q[i, j]
                JQ[a, j] = acc
        h00, h01, h11 = 0.0, 0.0, 0.0
        for j in range(6):
            h00 += JQ[0, j] * J[n, 0, j]
            h01 += JQ[0, j] * J[n, 1, j]
            h11 += JQ[1, j] * J[n, 1, j]
        sign = -1.0 if used[n] else 1.0
        c00, c01, c11 = 1.0 / w0[n] + sign * h00, sign * h01, 1.0 / w0[n] + sign * h11
        det = c00 * c11 - c01 * c01
        if used[n]:
            if not det > (0.01 / w0[n]) ** 2:          # redundancy below about 0.1: cannot be tested
                out[n] = 0.0
                continue
        elif not (h00 + h11) * w0[n] < 1.0:
            out[n] = np.inf
            continue
        out[n] = (r[n, 0] ** 2 * c11 - 2.0 * r[n, 0] * r[n, 1] * c01 + r[n, 1] ** 2 * c00) / det / s2
    return out
