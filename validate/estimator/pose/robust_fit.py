"""The robust fit of a rig pose, compiled: Levenberg-Marquardt on the collinearity equations, and data
snooping around it, one compiled call per attempt (:func:`attempt`); :func:`rigval.estimator.pose.resection.resect`
chooses the attempts and makes the result."""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from ...compiled import kernel
from ...geometry.transforms import rodrigues
from ..dense import inverse6, matmul3, median, scaled_condition, solve6
from .collinearity import ObservationProblem, all_rows, rig_system
from .snooping import observation_test


class LMStatus(IntEnum):
    """How :func:`levenberg_marquardt` ended (compiled code returns these members)."""
    CONVERGED = 0
    MAX_ITERATIONS = 1
    SINGULAR = 2           # the normal matrix could not be solved
    BEHIND_AT_START = 3    # a point behind its camera at the start
    DAMPED_OUT = 4         # no damped step lowers the cost


#: how one robust attempt fits (:func:`attempt`): the first loss (an index of ``collinearity.LOSS_*``), its
#: threshold in sigmas, whether to snoop, whether the image sigma is known (else the variance factor is
#: estimated), the observation test's chi-square(2) limit, the fewest observations, and the stopping rule of
#: :func:`levenberg_marquardt`
AttemptSettings = namedtuple("AttemptSettings", "first_loss loss_scale snoop sigma_known q_obs min_points "
                                                "max_iterations xtol_mm ftol_rel")

#: what :func:`attempt_kernel` returns: ``found`` False where no fit was made, else :class:`Fit`'s fields
AttemptOutput = namedtuple("AttemptOutput", "found R t used outliers front r w N cost iterations code Q "
                                            "n_per_camera rms_per_camera_px n_outliers n_behind T condition")


@kernel(inline="always")
def levenberg_marquardt(R, t, R_cr, t_cr, idx, X, uv, f, c, d, any_equidistant, w0, loss, scale, max_iterations,
                        xtol_mm, ftol_rel):
    """Gauss-Newton while it works, Levenberg-Marquardt damping when a step fails.

    Steps are left (world-frame) rotation-vector and translation updates; a step is accepted
    when the loss does not grow. Converged when the undamped step moves a point at 1 m by
    less than ``xtol_mm`` and the position by less than ``xtol_mm``, or when the cost decrease
    it predicts (g' step / 2) is below ``ftol_rel`` of the cost: then the pose is at the
    minimum to floating-point precision even where one direction is weakly determined and its
    steps jitter above ``xtol_mm``.

    Parameters
    ----------
    R, t : (3, 3) and (3,) arrays, the starting ``T_world_rig`` (translation in mm).
    R_cr, t_cr, idx, X, uv, f, c, d, any_equidistant, w0, loss, scale : the observations, their weights and
        the loss, as :func:`rigval.estimator.pose.collinearity.rig_system` takes them.
    max_iterations : int, the most steps.
    xtol_mm, ftol_rel : float, the stopping rule above.

    Returns
    -------
    R, t : (3, 3) and (3,) arrays, the fitted ``T_world_rig``, mm.
    cost : float, the loss at it.
    N : (6, 6) array, the normal matrix ``J'WJ`` at it.
    w : (m,) array, the weights at it, 1/px^2.
    iterations : int.
    status : :class:`LMStatus`.
    """
    m = X.shape[0]
    r, J, w = np.empty((m, 2)), np.empty((m, 2, 6)), np.empty(m)
    N, g = np.empty((6, 6)), np.empty(6)
    rt, Jt, wt = np.empty((m, 2)), np.empty((m, 2, 6)), np.empty(m)
    Nt, gt = np.empty((6, 6)), np.empty(6)
    dR = np.empty((3, 3))
    lam, cost = 0.0, np.inf
    status = LMStatus.MAX_ITERATIONS
    it = 0
    R_try, t_try = R, t
    # one evaluation of the system in the loop (it is inlined: a second would double the code to compile):
    # k = 0 evaluates the start, k >= 1 the trial step of iteration k
    for k in range(max_iterations + 1):
        cost_try = rig_system(R_try, t_try, R_cr, t_cr, idx, X, uv, f, c, d, any_equidistant, w0, loss, scale, rt, Jt,
                              wt, Nt, gt)
        if k == 0 and not np.isfinite(cost_try):
            return R, t, cost_try, Nt, wt, 0, LMStatus.BEHIND_AT_START
        if k == 0 or cost_try <= cost * (1.0 + 1e-12):
            R, t, cost = R_try, t_try, cost_try
            r, rt, J, Jt, w, wt, N, Nt, g, gt = rt, r, Jt, J, wt, w, Nt, N, gt, g
            if k > 0:
                lam = 0.0 if lam < 1e-9 else lam / 10.0
        else:
            lam = max(1e-4, lam * 10.0)
            if lam > 1e10:
                status = LMStatus.DAMPED_OUT
                break
        if k == max_iterations:
            break
        it = k + 1
        step, ok = solve6(N, g, 1e-15)                 # r = obs - proj, so J step = r
        if not ok:
            status = LMStatus.SINGULAR
            break
        moved = np.sqrt(step[0] ** 2 + step[1] ** 2 + step[2] ** 2) * 1000.0 + \
            np.sqrt(step[3] ** 2 + step[4] ** 2 + step[5] ** 2)
        predicted = 0.5 * (g[0] * step[0] + g[1] * step[1] + g[2] * step[2] + g[3] * step[3] + g[4] * step[4]
                           + g[5] * step[5])
        if moved < xtol_mm or predicted <= ftol_rel * cost:
            status = LMStatus.CONVERGED
            break
        if lam > 0.0:
            A = N.copy()
            for i in range(6):
                A[i, i] += lam * N[i, i]
            step, ok = solve6(A, g, 1e-15)
        rodrigues(step[:3], dR)
        R_try = matmul3(dR, R)
        t_try = np.empty(3)
        for i in range(3):
            t_try[i] = t[i] + step[3 + i]
    return R, t, cost, N, w, it, status


@dataclass
class Fit:
    """One robust attempt: the pose, the observations it used and how it ended."""
    R: np.ndarray
    t: np.ndarray
    used: np.ndarray            # (m,) bool, observations of the final least-squares fit
    outliers: np.ndarray        # (m,) bool, rejected by their test
    front: np.ndarray           # (m,) bool, in front of their camera at the pose
    r: np.ndarray
    w: np.ndarray
    N: np.ndarray
    cost: float
    iterations: int
    code: LMStatus
    Q: np.ndarray               # inverse of N
    n_per_camera: np.ndarray    # (C,) observations used per camera
    rms_per_camera_px: np.ndarray
    n_used: int
    n_outliers: int
    n_behind: int
    T: np.ndarray               # (4, 4) the pose as T_world_rig, mm
    condition: float            # of N scaled to a unit diagonal (dense.scaled_condition)

    def accepted(self, n_usable: int, min_points: int, variance_limit) -> bool:
        n = self.n_used
        return (self.code == LMStatus.CONVERGED and n >= max(min_points, 0.5 * n_usable)
                and (variance_limit is None or self.cost <= variance_limit(2 * n - 6)))


@kernel
def attempt_kernel(R, t, R_cr, t_cr, idx, X, uv, f, c, d, any_equidistant, w0, used_in, has_used, settings_values,
                   n_cameras):
    """The whole of :func:`attempt` in one compiled call, as ``settings`` say.

    Written as loops over the observations: array expressions would each bring numba's shape checks
    and their error messages to compile.

    Parameters
    ----------
    R, t : (3, 3) and (3,) arrays, the starting ``T_world_rig`` (translation in mm).
    R_cr, t_cr, idx, X, uv, f, c, d, any_equidistant, w0 : the observations and their weights, 1/px^2, as
        :func:`rigval.estimator.pose.collinearity.rig_system` takes them.
    used_in : (m,) bool array, the observations of the first fit when ``has_used``.
    has_used : bool, False: the first fit uses those in front of their cameras (see :func:`attempt`).
    settings_values : tuple, the fields of an :data:`AttemptSettings` in its order: numba's dispatcher types
        a plain tuple in C and a named one in Python (0.2 us against 17 us a call).
    n_cameras : int, C.

    Returns
    -------
    :data:`AttemptOutput`: the fit, with its observations used per camera (C,), their RMS residual length
    per camera, px (NaN for a camera with none), the counts of outliers and of observations behind
    their camera, the pose as a (4, 4) ``T_world_rig`` and the scaled condition of its normal matrix.
    """
    settings = AttemptSettings(*settings_values)
    snoop, sigma_known, q_obs, min_points = settings.snoop, settings.sigma_known, settings.q_obs, settings.min_points
    m = X.shape[0]
    r = np.empty((m, 2))
    J = np.empty((m, 2, 6))
    front = np.empty(m, np.bool_)
    all_rows(R, t, R_cr, t_cr, idx, X, uv, f, c, d, any_equidistant, r, J, front)
    used = np.empty(m, np.bool_)
    n_front = 0
    for n in range(m):
        used[n] = front[n] and (used_in[n] if has_used else True)
        n_front += front[n]
    if not has_used and snoop and n_front > 0:
        e2 = np.empty(n_front)
        k = 0
        for n in range(m):
            if front[n]:
                e2[k] = r[n, 0] ** 2 + r[n, 1] ** 2
                k += 1
        largest = 0.0                           # a loop: NumPy's max brings its own kernel to compile
        for k in range(n_front):
            if e2[k] > largest or e2[k] != e2[k]:
                largest = e2[k]
                if largest != largest:          # NaN, as NumPy's max gives it
                    break
        if largest > 2500.0:
            limit = max(2500.0, 100.0 * median(e2))
            for n in range(m):
                used[n] = front[n] and r[n, 0] ** 2 + r[n, 1] ** 2 <= limit
    found = False
    loss, total = settings.first_loss, 0
    fit_used, fit_out, fit_front, fit_r, fit_w = used, used, front, r, np.zeros(m)
    fit_N, fit_Q = np.zeros((6, 6)), np.zeros((6, 6))
    fit_R, fit_t, fit_cost, fit_total, fit_code = R, t, 0.0, 0, LMStatus.CONVERGED
    for _ in range(10):
        n_used = 0
        for n in range(m):
            n_used += used[n]
        if n_used < min_points:
            break
        sel = np.empty(n_used, np.int64)
        k = 0
        for n in range(m):
            if used[n]:
                sel[k] = n
                k += 1
        idx_s, X_s, uv_s, w0_s = np.empty(n_used, np.int64), np.empty((n_used, 3)), np.empty((n_used, 2)), \
            np.empty(n_used)
        for k in range(n_used):
            n = sel[k]
            idx_s[k], w0_s[k] = idx[n], w0[n]
            X_s[k, 0], X_s[k, 1], X_s[k, 2] = X[n, 0], X[n, 1], X[n, 2]
            uv_s[k, 0], uv_s[k, 1] = uv[n, 0], uv[n, 1]
        R, t, cost, N, w_s, it, code = levenberg_marquardt(R, t, R_cr, t_cr, idx_s, X_s, uv_s, f, c, d,
                                                            any_equidistant, w0_s, loss, settings.loss_scale,
                                                            settings.max_iterations, settings.xtol_mm,
                                                            settings.ftol_rel)
        total += it
        w = np.zeros(m)
        for k in range(n_used):
            w[sel[k]] = w_s[k]
        r = np.empty((m, 2))
        J = np.empty((m, 2, 6))
        front = np.empty(m, np.bool_)
        all_rows(R, t, R_cr, t_cr, idx, X, uv, f, c, d, any_equidistant, r, J, front)
        Q, _ = inverse6(N)
        dof = 2 * n_used - 6
        stat = observation_test(r, J, used, w0, Q)
        if not sigma_known:                     # the statistic scales with 1 / s2
            if not found or dof <= 0:           # robust scale: the median of chi2(2) is 2 ln 2
                unit_used = np.empty(n_used)
                for k in range(n_used):
                    unit_used[k] = stat[sel[k]]
                s2 = max(median(unit_used) / (2.0 * np.log(2.0)), 1e-300)
            else:
                acc = 0.0
                for k in range(n_used):
                    n = sel[k]
                    acc += w0[n] * (r[n, 0] * r[n, 0] + r[n, 1] * r[n, 1])
                s2 = max(acc / dof, 1e-300)
            for n in range(m):
                stat[n] = stat[n] / s2          # an exact fit (s2 at its floor): every test fails
        outliers = np.empty(m, np.bool_)
        new_used = np.empty(m, np.bool_)
        same = True
        for n in range(m):
            outliers[n] = front[n] and stat[n] > q_obs
            new_used[n] = front[n] and not outliers[n]
            same = same and new_used[n] == used[n]
        found = True
        fit_R, fit_t, fit_used, fit_out, fit_front, fit_r, fit_w = R, t, used, outliers, front, r, w
        fit_N, fit_cost, fit_total, fit_code, fit_Q = N, cost, total, code, Q
        if code != LMStatus.CONVERGED or not snoop:
            break
        if loss == 0 and same:
            break
        used, loss = new_used, 0
    n_per = np.zeros(n_cameras, np.int64)      # the summary of the returned fit, per camera
    rms = np.zeros(n_cameras)
    n_out, n_behind = 0, 0
    for n in range(m):
        if fit_used[n]:
            n_per[idx[n]] += 1
            rms[idx[n]] += fit_r[n, 0] * fit_r[n, 0] + fit_r[n, 1] * fit_r[n, 1]
        n_out += fit_out[n]
        n_behind += not fit_front[n]
    for k in range(n_cameras):
        rms[k] = np.sqrt(rms[k] / n_per[k]) if n_per[k] > 0 else np.nan
    T = np.zeros((4, 4))                        # np.eye would bring its own kernel to compile
    T[3, 3] = 1.0
    for i in range(3):
        for j in range(3):
            T[i, j] = fit_R[i, j]
        T[i, 3] = fit_t[i]
    return AttemptOutput(found, fit_R, fit_t, fit_used, fit_out, fit_front, fit_r, fit_w, fit_N, fit_cost, fit_total,
                         fit_code, fit_Q, n_per, rms, n_out, n_behind, T, scaled_condition(fit_N))


def attempt(problem: ObservationProblem, R, t, w0, settings: AttemptSettings, used=None) -> Fit | None:
    """Fit from (R, t) as ``settings`` say; with ``settings.snoop``, remove the observations whose test fails
    and refit (least squares), re-admitting any that pass again, until the set is stable.

    The first fit uses ``used`` (default: the observations in front of their cameras, and when snooping only
    those whose residual at the start is below ten times the median or 50 px: a gross error, e.g. a label
    naming an LED near a camera's image plane, would dominate the first fit; its test may re-admit it
    later). One compiled call (:func:`attempt_kernel`).

    Parameters
    ----------
    problem : :class:`rigval.estimator.pose.collinearity.ObservationProblem`, the m observations.
    R, t : (3, 3) and (3,) arrays, the starting ``T_world_rig`` (translation in mm).
    w0 : (m,) array, the observations' weights, 1/px^2.
    settings : :data:`AttemptSettings`.
    used : (m,) bool array, optional, the observations of the first fit.

    Returns
    -------
    :class:`Fit`, or None when fewer than ``settings.min_points`` observations were left to fit.
    """
    p = problem
    has_used = used is not None
    s = settings
    values = (int(s.first_loss), float(s.loss_scale), bool(s.snoop), bool(s.sigma_known), float(s.q_obs),
              int(s.min_points), int(s.max_iterations), float(s.xtol_mm), float(s.ftol_rel))
    out = attempt_kernel(
        np.ascontiguousarray(R, dtype=float), np.ascontiguousarray(t, dtype=float), p.R_cr, p.t_cr, p.idx, p.X, p.uv,
        p.f, p.c, p.d, p.any_equidistant, np.ascontiguousarray(w0, dtype=float),
        np.ascontiguousarray(used, dtype=np.bool_) if has_used else _NO_MASK, has_used, values,
        int(p.R_cr.shape[0]))
    if not out.found:
        return None
    return Fit(out.R, out.t, out.used, out.outliers, out.front, out.r, out.w, out.N, float(out.cost),
               int(out.iterations), LMStatus(out.code), out.Q, out.n_per_camera, out.rms_per_camera_px,
               int(out.n_per_camera.sum()), int(out.n_outliers), int(out.n_behind), out.T, float(out.condition))


_NO_MASK = np.zeros(0, np.bool_)
