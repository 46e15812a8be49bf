"""The collinearity equations of a rig: each observation's residual (observed - projected) and its Jacobian
with respect to the rig pose, through its camera's fixed extrinsics, compiled.

Pose parameters: a left (world-frame) rotation vector update ``R_world_rig <- exp([d_theta]x) R_world_rig``,
then the rig origin's position in the world, mm. An :class:`ObservationProblem` gathers the observations once
(camera index, image point, world point, and each camera's intrinsics and ``T_cam_rig``) so that each
iteration of a solver is one compiled call.
"""

from __future__ import annotations

import numpy as np

from ...compiled import kernel, kernel_array
from ...geometry.camera import is_equidistant, project_point
from ...geometry.rig import Rig


@kernel(inline="always")
def camera_from_world(R_wr, t_wr, R_cr, t_cr):
    """Every camera's ``T_cam_world`` from the rig pose and the extrinsics.

    Parameters
    ----------
    R_wr : (3, 3) array, ``R_world_rig``.
    t_wr : (3,) array, the rig origin in the world frame, mm.
    R_cr, t_cr : (C, 3, 3) and (C, 3) arrays, every camera's ``T_cam_rig`` (rotation, translation in mm).

    Returns
    -------
    R_cw, t_cw : (C, 3, 3) and (C, 3) arrays, every camera's ``T_cam_world`` (translation in mm).
    """
    C = R_cr.shape[0]
    R_cw = np.empty((C, 3, 3))
    t_cw = np.empty((C, 3))
    for k in range(C):
        for i in range(3):
            for j in range(3):
                R_cw[k, i, j] = R_cr[k, i, 0] * R_wr[j, 0] + R_cr[k, i, 1] * R_wr[j, 1] + R_cr[k, i, 2] * R_wr[j, 2]
        for i in range(3):
            t_cw[k, i] = t_cr[k, i] - (R_cw[k, i, 0] * t_wr[0] + R_cw[k, i, 1] * t_wr[1] + R_cw[k, i, 2] * t_wr[2])
    return R_cw, t_cw


@kernel(inline="always")
def point_rows(n, k, R_cw, t_cw, t_wr, X, uv, f, c, d, r, J, equidistant):
    """Residual ``r[n]`` (observed - projected) and Jacobian ``J[n]`` (d projected / d pose, left
    world-frame rotation then position) of observation ``n`` by camera ``k``, written in place.

    Parameters
    ----------
    n, k : int, the observation and its camera.
    R_cw, t_cw : (C, 3, 3) and (C, 3) arrays, every camera's ``T_cam_world`` (:func:`camera_from_world`), mm.
    t_wr : (3,) array, the rig origin in the world frame, mm.
    X, uv : (m, 3) and (m, 2) arrays, the observed world points, mm, and image points, px.
    f, c, d : (C, 2), (C, 2) and (C, 9) arrays, the cameras' focal lengths and principal points, px, and
        lens vectors.
    r, J : (m, 2) and (m, 2, 6) arrays, filled at row ``n``: px, and px per rad (rotation) and px per mm.
    equidistant : bool, whether camera ``k``'s lens is equidistant (``is_equidistant(d[k])``).

    Returns
    -------
    bool, False (``r[n]`` and ``J[n]`` untouched) when the point is not in front of the camera.
    """
    P0 = R_cw[k, 0, 0] * X[n, 0] + R_cw[k, 0, 1] * X[n, 1] + R_cw[k, 0, 2] * X[n, 2] + t_cw[k, 0]
    P1 = R_cw[k, 1, 0] * X[n, 0] + R_cw[k, 1, 1] * X[n, 1] + R_cw[k, 1, 2] * X[n, 2] + t_cw[k, 1]
    P2 = R_cw[k, 2, 0] * X[n, 0] + R_cw[k, 2, 1] * X[n, 1] + R_cw[k, 2, 2] * X[n, 2] + t_cw[k, 2]
    if not P2 > 0.0:
        return False
    u, v, a0, a1, a2, b0, b1, b2 = project_point(P0, P1, P2, f[k, 0], f[k, 1], c[k, 0], c[k, 1], d[k], equidistant)
    r[n, 0] = uv[n, 0] - u
    r[n, 1] = uv[n, 1] - v
    vx, vy, vz = X[n, 0] - t_wr[0], X[n, 1] - t_wr[1], X[n, 2] - t_wr[2]
    for row in range(2):
        p0, p1, p2 = (a0, a1, a2) if row == 0 else (b0, b1, b2)
        # d uv / d X_world = Jp @ R_cw
        A0 = p0 * R_cw[k, 0, 0] + p1 * R_cw[k, 1, 0] + p2 * R_cw[k, 2, 0]
        A1 = p0 * R_cw[k, 0, 1] + p1 * R_cw[k, 1, 1] + p2 * R_cw[k, 2, 1]
        A2 = p0 * R_cw[k, 0, 2] + p1 * R_cw[k, 1, 2] + p2 * R_cw[k, 2, 2]
        J[n, row, 0] = A1 * vz - A2 * vy          # A x v: left rotation about world axes
        J[n, row, 1] = A2 * vx - A0 * vz
        J[n, row, 2] = A0 * vy - A1 * vx
        J[n, row, 3] = -A0
        J[n, row, 4] = -A1
        J[n, row, 5] = -A2
    return True


@kernel
def all_rows(R_wr, t_wr, R_cr, t_cr, idx, X, uv, f, c, d, any_equidistant, r, J, front):
    """Residuals and Jacobians of every observation, written in place.

    Parameters
    ----------
    R_wr : (3, 3) array, ``R_world_rig``.
    t_wr : (3,) array, the rig origin in the world frame, mm.
    R_cr, t_cr : (C, 3, 3) and (C, 3) arrays, every camera's ``T_cam_rig`` (rotation, translation in mm).
    idx : (m,) int64 array, the camera of each observation (an index into ``R_cr``).
    X : (m, 3) array, the observed points, world frame, mm.
    uv : (m, 2) array, the observed image points, px (distorted, as measured).
    f, c, d : (C, 2), (C, 2) and (C, 9) arrays, each camera's focal lengths and principal point, px, and its
        lens vector (:meth:`rigval.geometry.rig.Rig.per_camera_arrays`).
    any_equidistant : True when a lens of ``d`` is equidistant, else None
        (:func:`rigval.geometry.camera.any_equidistant`; with None the equidistant pass is not compiled).
    r, J : (m, 2) and (m, 2, 6) arrays, filled: observed - projected, px, and d projected / d pose (left
        world-frame rotation, px/rad, then position, px/mm); NaN and zero behind the camera.
    front : (m,) bool array, filled: each observation in front of its camera.
    """
    R_cw, t_cw = camera_from_world(R_wr, t_wr, R_cr, t_cr)
    _model_rows(False, R_cw, t_cw, t_wr, idx, X, uv, f, c, d, r, J, front)     # one pass per lens model
    if any_equidistant is not None:                                            # (geometry.camera.distort_point)
        _model_rows(True, R_cw, t_cw, t_wr, idx, X, uv, f, c, d, r, J, front)


@kernel(inline="always")
def _model_rows(equidistant, R_cw, t_cw, t_wr, idx, X, uv, f, c, d, r, J, front):
    """:func:`all_rows` for the observations of the cameras whose lens is (not) ``equidistant``."""
    for n in range(X.shape[0]):
        k = idx[n]
        if is_equidistant(d[k]) != equidistant:
            continue
        front[n] = point_rows(n, k, R_cw, t_cw, t_wr, X, uv, f, c, d, r, J, equidistant)
        if not front[n]:
            r[n, 0] = np.nan
            r[n, 1] = np.nan
            J[n, :, :] = 0.0


@kernel(inline="always")
def rig_system(R_wr, t_wr, R_cr, t_cr, idx, X, uv, f, c, d, any_equidistant, w0, loss, scale, r, J, w, N, g):
    """Residuals, Jacobian and weighted normal equations of the collinearity equations.

    Parameters
    ----------
    R_wr, t_wr, R_cr, t_cr, idx, X, uv, f, c, d, any_equidistant : the rig pose and the observations, as
        :func:`all_rows` takes them.
    w0 : (m,) array, the observations' weights, 1/px^2.
    loss : int, 0 least squares, 1 Huber, 2 Cauchy (IRLS weights).
    scale : float, the Huber and Cauchy threshold, sigmas.
    r, J : (m, 2) and (m, 2, 6) arrays, filled: observed - projected, px, and d projected / d pose (left
        world-frame rotation, then position).
    w : (m,) array, filled: the final weights, 1/px^2.
    N, g : (6, 6) and (6,) arrays, filled: ``J'WJ`` and ``J'Wr``.

    Returns
    -------
    float, the cost sum(rho(w0 |r|^2)) of the loss (the plain weighted sum of squares for ``loss`` 0), or
    inf when a point is behind its camera.
    """
    front = np.empty(X.shape[0], np.bool_)
    all_rows(R_wr, t_wr, R_cr, t_cr, idx, X, uv, f, c, d, any_equidistant, r, J, front)
    N[:, :] = 0.0
    g[:] = 0.0
    cost = 0.0
    for n in range(X.shape[0]):
        if not front[n]:
            return np.inf
        r2 = r[n, 0] * r[n, 0] + r[n, 1] * r[n, 1]
        s2 = r2 * w0[n]                                # squared normalized residual length
        wn = w0[n]
        if loss == 0:
            cost += s2
        elif loss == 1:                                # Huber: rho = s2 inside, 2k|s| - k^2 outside
            s = np.sqrt(s2)
            if s <= scale:
                cost += s2
            else:
                cost += 2.0 * scale * s - scale * scale
                wn = wn * scale / s
        else:                                          # Cauchy: rho = k^2 log(1 + s2 / k^2)
            cost += scale * scale * np.log1p(s2 / (scale * scale))
            wn = wn / (1.0 + s2 / (scale * scale))
        w[n] = wn
        for row in range(2):
            for i in range(6):
                wi = wn * J[n, row, i]
                g[i] += wi * r[n, row]
                for j in range(i, 6):
                    N[i, j] += wi * J[n, row, j]
    for i in range(6):
        for j in range(i):
            N[i, j] = N[j, i]
    return cost


@kernel
def usable_observations(uv, X, sigma, has_sigma):
    """The observations a resection can use, and their weights (compiled: NumPy's calls on a frame's few
    points cost 10 us).

    Parameters
    ----------
    uv : (m, 2) array, image points, px.
    X : (m, 3) array, control points, mm.
    sigma : (m,) array, image sigmas, px (read only when ``has_sigma``).
    has_sigma : bool.

    Returns
    -------
    usable : (m,) bool array, those whose image point and control point are finite, and their sigma finite
        and positive.
    count : int, how many.
    weights : (m,) array, 1 / sigma^2, 1/px^2 (1 without sigmas), as ``pose_covariance.observation_sigma``
        gives them without control-point uncertainties.
    """
    m = uv.shape[0]
    usable = np.empty(m, np.bool_)
    weights = np.ones(m)
    count = 0
    for n in range(m):
        ok = (np.isfinite(uv[n, 0]) and np.isfinite(uv[n, 1]) and np.isfinite(X[n, 0]) and np.isfinite(X[n, 1])
              and np.isfinite(X[n, 2]))
        if has_sigma:
            ok = ok and np.isfinite(sigma[n]) and sigma[n] > 0.0
            weights[n] = 1.0 / (sigma[n] * sigma[n])
        usable[n] = ok
        count += ok
    return usable, count, weights


class ObservationProblem:
    """Observations gathered per point once, so that each LM iteration is one compiled call."""

    def __init__(self, rig: Rig, camera_index, uv, points_world):
        self.idx = kernel_array(camera_index, np.int64)
        self.uv = kernel_array(uv).reshape(-1, 2)
        self.X = kernel_array(points_world).reshape(-1, 3)
        self.f, self.c, self.d = rig.per_camera_arrays()       # read-only, always, as the extrinsics
        self.R_cr, self.t_cr = rig.R_cam_rig, rig.t_cam_rig
        self.any_equidistant = rig.any_equidistant

    def evaluate(self, R_wr, t_wr):
        """Residuals (m, 2) = observed - projected, the (m, 2, 6) Jacobian and (m,) bool in front of
        the camera; NaN residuals (and zero Jacobian rows) behind it."""
        m = self.X.shape[0]
        r, J, front = np.empty((m, 2)), np.empty((m, 2, 6)), np.empty(m, np.bool_)
        all_rows(np.ascontiguousarray(R_wr, dtype=float), np.ascontiguousarray(t_wr, dtype=float), self.R_cr,
                  self.t_cr, self.idx, self.X, self.uv, self.f, self.c, self.d, self.any_equidistant, r, J, front)
        return r, J, front

    def subset(self, keep) -> "ObservationProblem":
        sub = object.__new__(ObservationProblem)
        sub.idx, sub.uv, sub.X = (np.ascontiguousarray(a[keep]) for a in (self.idx, self.uv, self.X))
        sub.f, sub.c, sub.d, sub.R_cr, sub.t_cr = self.f, self.c, self.d, self.R_cr, self.t_cr
        sub.any_equidistant = self.any_equidistant
        return sub
