"""Multi-camera space resection (paper section 3.3).

Unknowns: the rig pose ``T_world_rig`` (6 parameters). Observations: image
coordinates of LEDs with known world coordinates, seen by any camera of the rig.
The collinearity equations run through each camera's fixed extrinsics; the
weighted least-squares problem is solved by Levenberg-Marquardt with the analytic
Jacobian. The rotation is parameterized minimally by a left (world-frame)
rotation vector update, ``R <- exp([d_theta]x) R``, so no orthogonality
constraint is needed.

Pose covariance convention (used everywhere in the suite): the 6-vector
``(d_theta_x, d_theta_y, d_theta_z, d_x, d_y, d_z)`` with ``R_true = exp(d_theta) R_est``
about world axes, in degrees, and ``t_true = t_est + d_t`` in mm, world frame,
where ``t`` is the rig origin in the world.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numba import njit

from ..geometry.camera import project_point
from ..geometry.rig import Rig
from ..geometry.transforms import invert_transform, make_transform, rodrigues

#: Unit conversion from the internal (rad, mm) parameter order to the reported (deg, mm).
TO_REPORTED = np.array([180.0 / np.pi] * 3 + [1.0] * 3)
POSE_PARAMETERS = ("rx_deg", "ry_deg", "rz_deg", "x_mm", "y_mm", "z_mm")

STATUS_CONVERGED = "converged"
STATUS_MAX_ITERATIONS = "max_iterations"
STATUS_TOO_FEW_POINTS = "too_few_points"
STATUS_DEGENERATE = "degenerate"
STATUS_NO_INITIAL_POSE = "no_initial_pose"
STATUS_SINGULAR = "singular"              # the normal matrix could not be solved during the iterations
STATUS_DAMPED_OUT = "damped_out"          # no damped step lowered the cost any more


@dataclass
class ResectionResult:
    """Outcome of one space resection.

    Attributes
    ----------
    T_world_rig : (4, 4) array, mm. NaN when ``ok`` is False.
    covariance : (6, 6) array
        Pose covariance in the order of :data:`POSE_PARAMETERS` (deg, mm). It is the
        a-priori covariance when image sigmas were given, else scaled by ``sigma0**2``.
    sigma0 : float
        A-posteriori standard deviation of unit weight, sqrt(r'Wr / (2m - 6)).
        Near 1 when the stated image sigmas are right.
    residuals_px : (m, 2) array, observed minus projected, px.
    weights : (m,) array, final weight of each observation (1/px^2, robust weights included).
    rms_per_camera_px : (C,) array, RMS of the residual vector length per camera (NaN if unseen).
    n_per_camera : (C,) int array, observations used per camera.
    iterations : int
    status : str, one of the ``STATUS_*`` constants.
    """

    T_world_rig: np.ndarray
    covariance: np.ndarray
    sigma0: float
    residuals_px: np.ndarray
    weights: np.ndarray
    rms_per_camera_px: np.ndarray
    n_per_camera: np.ndarray
    iterations: int
    status: str
    message: str = ""
    information: np.ndarray = field(default=None, repr=False)
    dropped: np.ndarray = field(default=None, repr=False)   # (m,) bool: observations that could not be used

    @property
    def ok(self) -> bool:
        return self.status == STATUS_CONVERGED

    @property
    def std(self) -> np.ndarray:
        """(6,) standard deviations (deg, deg, deg, mm, mm, mm)."""
        return np.sqrt(np.diag(self.covariance))


LOSSES = {"linear": 0, "huber": 1, "cauchy": 2}


@njit(cache=True)
def _rig_system(R_wr, t_wr, R_cr, t_cr, idx, X, uv, f, c, d, w0, loss, scale, r, J, w, N, g):
    """Residuals, Jacobian and weighted normal equations of the collinearity equations.

    Fills ``r`` (m, 2) = observed - projected, ``J`` (m, 2, 6) = d projected / d pose
    (left world-frame rotation, then position), ``w`` (m,) final weights (IRLS for
    ``loss`` 1 Huber, 2 Cauchy, threshold ``scale`` in sigmas), ``N`` = J'WJ, ``g`` = J'Wr.
    Returns the cost sum(rho(w0 |r|^2)) of the loss (the plain weighted sum of squares for
    ``loss`` 0), or inf when a point is behind its camera.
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
    N[:, :] = 0.0
    g[:] = 0.0
    cost = 0.0
    for n in range(X.shape[0]):
        k = idx[n]
        P = np.empty(3)
        for i in range(3):
            P[i] = R_cw[k, i, 0] * X[n, 0] + R_cw[k, i, 1] * X[n, 1] + R_cw[k, i, 2] * X[n, 2] + t_cw[k, i]
        u, v, a0, a1, a2, b0, b1, b2 = project_point(P[0], P[1], P[2], f[k, 0], f[k, 1], c[k, 0], c[k, 1], d[k])
        if not P[2] > 0.0:
            return np.inf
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


@njit(cache=True)
def _solve6(A, b):
    """Gaussian elimination with partial pivoting; returns (x, ok). ``ok`` is False when singular."""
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
        if abs(M[p, k]) <= 1e-300 + 1e-15 * scale:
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


@njit(cache=True)
def _levenberg_marquardt(R, t, R_cr, t_cr, idx, X, uv, f, c, d, w0, loss, scale, max_iterations, xtol_mm, ftol_rel,
                         r, J, w):
    """Gauss-Newton while it works, Levenberg-Marquardt damping when a step fails.

    Steps are left (world-frame) rotation-vector and translation updates; a step is accepted
    when the loss does not grow. Converged when the undamped step moves a point at 1 m by
    less than ``xtol_mm`` and the position by less than ``xtol_mm``, or when the cost decrease
    it predicts (g' step / 2) is below ``ftol_rel`` of the cost: then the pose is at the
    minimum to floating-point precision even where one direction is weakly determined and its
    steps jitter above ``xtol_mm``. Returns (R, t, cost, N, iterations, status) with status 0
    converged, 1 iteration limit, 2 singular normal matrix, 3 a point behind its camera at the
    start, 4 damping gave up (no step lowers the cost); ``r``, ``J`` and ``w`` hold the
    residuals, Jacobian and weights at the returned pose.
    """
    N = np.empty((6, 6))
    g = np.empty(6)
    cost = _rig_system(R, t, R_cr, t_cr, idx, X, uv, f, c, d, w0, loss, scale, r, J, w, N, g)
    if not np.isfinite(cost):
        return R, t, cost, N, 0, 3
    rt, Jt, wt = np.empty_like(r), np.empty_like(J), np.empty_like(w)
    Nt, gt = np.empty((6, 6)), np.empty(6)
    dR = np.empty((3, 3))
    lam = 0.0
    status = 1
    it = 0
    for it in range(1, max_iterations + 1):
        step, ok = _solve6(N, g)                        # r = obs - proj, so J step = r
        if not ok:
            status = 2
            break
        moved = np.sqrt(step[0] ** 2 + step[1] ** 2 + step[2] ** 2) * 1000.0 + \
            np.sqrt(step[3] ** 2 + step[4] ** 2 + step[5] ** 2)
        predicted = 0.5 * (g[0] * step[0] + g[1] * step[1] + g[2] * step[2] + g[3] * step[3] + g[4] * step[4]
                           + g[5] * step[5])
        if moved < xtol_mm or predicted <= ftol_rel * cost:
            status = 0
            break
        if lam > 0.0:
            A = N.copy()
            for i in range(6):
                A[i, i] += lam * N[i, i]
            step, ok = _solve6(A, g)
        rodrigues(step[:3], dR)
        R_new = dR @ R
        t_new = t + step[3:]
        cost_new = _rig_system(R_new, t_new, R_cr, t_cr, idx, X, uv, f, c, d, w0, loss, scale, rt, Jt, wt, Nt, gt)
        if cost_new <= cost * (1.0 + 1e-12):
            R, t, cost = R_new, t_new, cost_new
            r[:], J[:], w[:], N[:], g[:] = rt, Jt, wt, Nt, gt
            lam = 0.0 if lam < 1e-9 else lam / 10.0
        else:
            lam = max(1e-4, lam * 10.0)
            if lam > 1e10:
                status = 4
                break
    return R, t, cost, N, it, status


class _Problem:
    """Observations gathered per point once, so that each LM iteration is one compiled call."""

    def __init__(self, rig: Rig, camera_index, uv, points_world):
        self.idx = np.ascontiguousarray(camera_index, dtype=np.int64)
        self.uv = np.ascontiguousarray(uv, dtype=float).reshape(-1, 2)
        self.X = np.ascontiguousarray(points_world, dtype=float).reshape(-1, 3)
        self.f, self.c, self.d = rig.per_camera_arrays()
        T_cam_rig = rig.T_cam_rig
        self.R_cr = np.ascontiguousarray(T_cam_rig[:, :3, :3])
        self.t_cr = np.ascontiguousarray(T_cam_rig[:, :3, 3])
        m = self.X.shape[0]
        self.r = np.empty((m, 2))
        self.J = np.empty((m, 2, 6))
        self.w = np.empty(m)

    def system(self, R_wr, t_wr, w0, loss: int = 0, scale: float = 3.0):
        """Weighted cost, normal matrix (6, 6), gradient (6,), weights (m,) and residuals (m, 2)."""
        N, g = np.empty((6, 6)), np.empty(6)
        cost = _rig_system(np.ascontiguousarray(R_wr), np.ascontiguousarray(t_wr), self.R_cr, self.t_cr,
                           self.idx, self.X, self.uv, self.f, self.c, self.d, w0, loss, scale,
                           self.r, self.J, self.w, N, g)
        return cost, N, g, self.w.copy(), self.r.copy()

    def evaluate(self, R_wr, t_wr):
        """Residuals (m, 2) = observed - projected and the (m, 2, 6) Jacobian; NaN behind a camera."""
        cost, *_ = self.system(R_wr, t_wr, np.ones(self.X.shape[0]))
        if not np.isfinite(cost):
            return np.full(self.r.shape, np.nan), np.full(self.J.shape, np.nan)
        return self.r.copy(), self.J.copy()


def observation_sigma(sigma_px, point_sigma_mm, problem: _Problem, R_wr, t_wr) -> np.ndarray:
    """Per-observation image sigma (m,), px: the stated image noise, plus control-point
    uncertainty projected into the image when ``point_sigma_mm`` is given."""
    m = problem.X.shape[0]
    s = np.broadcast_to(np.asarray(1.0 if sigma_px is None else sigma_px, dtype=float), (m,)).copy()
    if point_sigma_mm is not None:
        _, J = problem.evaluate(R_wr, t_wr)
        A = -J[:, :, 3:]                                  # d uv / d X_world
        ps = np.broadcast_to(np.asarray(point_sigma_mm, dtype=float).reshape(m, -1), (m, 3))
        var = np.einsum("nij,nj->ni", A**2, ps**2).mean(axis=1)
        s = np.sqrt(s**2 + var)
    return s


def pose_information(rig: Rig, camera_index, points_world, T_world_rig, sigma_px) -> np.ndarray:
    """Fisher information (6, 6) of the pose, internal units (rad, mm).

    For Gaussian image noise of ``sigma_px`` (scalar or (m,)) the inverse is the
    Cramér-Rao bound of any unbiased pose estimator from these observations.
    """
    problem = _Problem(rig, camera_index, np.zeros((len(camera_index), 2)), points_world)
    _, J = problem.evaluate(T_world_rig[:3, :3], T_world_rig[:3, 3])
    w = 1.0 / np.broadcast_to(np.asarray(sigma_px, dtype=float), (J.shape[0],)) ** 2
    Jf = J.reshape(-1, 6)
    return Jf.T @ (np.repeat(w, 2)[:, None] * Jf)


def cramer_rao_std(rig: Rig, camera_index, points_world, T_world_rig, sigma_px) -> np.ndarray:
    """(6,) Cramér-Rao standard deviations in the reported units (deg, mm)."""
    cov = np.linalg.inv(pose_information(rig, camera_index, points_world, T_world_rig, sigma_px))
    return np.sqrt(np.diag(cov)) * TO_REPORTED


def control_field_pose_covariance(rig: Rig, camera_index, points_world, point_sigma_mm,
                                  T_world_rig) -> np.ndarray:
    """Pose covariance (6, 6) from the control points' survey uncertainty alone.

    Reported units and order (rx, ry, rz in deg about world axes, x, y, z in mm). A still rig
    sees the same LEDs in every frame, so this part of a station's pose error does not average
    out over frames (the image-noise part does).

    Parameters
    ----------
    camera_index : (m,) camera of each observation; points_world : (m, 3) mm;
    point_sigma_mm : (m,) or (m, 3) standard uncertainty of each control point; T_world_rig : (4, 4).
    """
    problem = _Problem(rig, camera_index, np.zeros((len(camera_index), 2)), points_world)
    sigma = observation_sigma(0.0, point_sigma_mm, problem, T_world_rig[:3, :3], T_world_rig[:3, 3])
    cov = np.linalg.inv(pose_information(rig, camera_index, points_world, T_world_rig, sigma))
    return cov * np.outer(TO_REPORTED, TO_REPORTED)


def initial_pose_pnp(rig: Rig, camera_index, uv, points_world, method: int = cv2.SOLVEPNP_SQPNP):
    """Initial ``T_world_rig`` from single-camera PnP (OpenCV), best camera wins.

    Each camera with at least 4 points is solved alone; the candidate pose with the
    smallest median reprojection error over *all* observations is returned, or
    None when no camera has enough points.
    """
    idx = np.asarray(camera_index, dtype=int)
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    X = np.asarray(points_world, dtype=float).reshape(-1, 3)
    problem = _Problem(rig, idx, uv, X)
    best, best_err = None, np.inf
    for k, cam in enumerate(rig.cameras):
        sel = idx == k
        if sel.sum() < 4:
            continue
        ok, rvec, tvec = cv2.solvePnP(X[sel], uv[sel], cam.K, cam.dist8, flags=method)
        if not ok:
            continue
        T_cam_world = make_transform(cv2.Rodrigues(rvec)[0], tvec.ravel())
        T_world_rig = invert_transform(rig.T_rig_cam[k] @ T_cam_world)
        r, _ = problem.evaluate(T_world_rig[:3, :3], T_world_rig[:3, 3])
        err = np.nanmedian(np.linalg.norm(r, axis=1)) if np.isfinite(r).any() else np.inf
        if np.isnan(r).any():
            err = max(err, 1e6)
        if err < best_err:
            best, best_err = T_world_rig, err
    return best


def _failed(status, message, rig, m) -> ResectionResult:
    nan6 = np.full((6, 6), np.nan)
    return ResectionResult(np.full((4, 4), np.nan), nan6, np.nan, np.full((m, 2), np.nan),
                           np.zeros(m), np.full(rig.n_cameras, np.nan), np.zeros(rig.n_cameras, int),
                           0, status, message)


def resect(rig: Rig, camera_index, uv, points_world, T_world_rig_prior=None, *,
           sigma_px=None, point_sigma_mm=None, loss: str = "linear", loss_scale: float = 3.0,
           min_points: int = 4, max_iterations: int = 50, xtol_mm: float = 1e-10, ftol_rel: float = 1e-12,
           max_condition: float = 1e12) -> ResectionResult:
    """Solve the rig pose from matched image points of all cameras jointly.

    Parameters
    ----------
    rig : Rig
    camera_index : (m,) int array, camera of each observation (index into ``rig.cameras``).
    uv : (m, 2) array, observed image points, px (distorted, as measured).
    points_world : (m, 3) array, matched control points, world frame, mm.
    T_world_rig_prior : (4, 4) array, optional
        Starting pose. Without it, the start comes from :func:`initial_pose_pnp`.
    sigma_px : float or (m,) array, optional
        Image standard deviation. Given: weights 1/sigma^2 and an a-priori
        covariance. Omitted: unit weights, covariance scaled by ``sigma0**2``.
    point_sigma_mm : (m,) or (m, 3) array, optional
        Control-point standard uncertainty, propagated into the weights.
    loss : {'linear', 'huber', 'cauchy'}
        Robust loss on the normalized residual length (IRLS), threshold ``loss_scale``.
    min_points : int
        Fewer observations give status ``too_few_points``.
    max_iterations, xtol_mm, ftol_rel : stopping rules: a step moves no point at 1 m by more
        than ``xtol_mm`` (rotation) and no position by more than ``xtol_mm``, or the cost decrease
        it predicts is below ``ftol_rel`` of the cost (the floating-point floor, relative to the
        problem).
    max_condition : float
        Normal matrices worse conditioned than this (after scaling) give ``degenerate``.

    Returns
    -------
    ResectionResult
    """
    idx_all = np.asarray(camera_index, dtype=int).ravel()
    uv_all = np.asarray(uv, dtype=float).reshape(-1, 2)
    X_all = np.asarray(points_world, dtype=float).reshape(-1, 3)
    m_all = idx_all.size
    finite = np.all(np.isfinite(uv_all), axis=1) & np.all(np.isfinite(X_all), axis=1)
    if T_world_rig_prior is None and finite.sum() >= min_points:
        T_world_rig_prior = initial_pose_pnp(rig, idx_all[finite], uv_all[finite], X_all[finite])
    # observations that cannot be used are dropped and reported, never fatal: a non-finite pixel or point,
    # or a control point behind its camera at the starting pose (a wrong label)
    behind = np.zeros(m_all, bool)
    if T_world_rig_prior is not None and finite.any():
        T_cam_world = rig.T_cam_rig[idx_all[finite]] @ invert_transform(T_world_rig_prior)
        depth = np.einsum("nj,nj->n", T_cam_world[:, 2, :3], X_all[finite]) + T_cam_world[:, 2, 3]
        behind[np.flatnonzero(finite)] = ~(depth > 0)
    keep = finite & ~behind
    note = ", ".join(t for t in (f"{(~finite).sum()} not finite" if (~finite).any() else "",
                                 f"{behind.sum()} behind their camera at the starting pose" if behind.any() else "")
                     if t)
    note = f"dropped {note}" if note else ""
    sigma_kept = sigma_px if sigma_px is None or np.ndim(sigma_px) == 0 else np.asarray(sigma_px, float)[keep]
    point_sigma_kept = None if point_sigma_mm is None else \
        np.asarray(point_sigma_mm, float).reshape(m_all, -1)[keep]
    res = _resect_kept(rig, idx_all[keep], uv_all[keep], X_all[keep], T_world_rig_prior, sigma_kept,
                       point_sigma_kept, loss, loss_scale, min_points, max_iterations, xtol_mm, ftol_rel,
                       max_condition)
    if keep.all():
        res.dropped = np.zeros(m_all, bool)
        return res
    r_full, w_full = np.full((m_all, 2), np.nan), np.zeros(m_all)
    r_full[keep], w_full[keep] = res.residuals_px, res.weights
    res.residuals_px, res.weights, res.dropped = r_full, w_full, ~keep
    res.message = "; ".join(t for t in (note, res.message) if t)
    return res


def _resect_kept(rig, idx, uv, points_world, T_world_rig_prior, sigma_px, point_sigma_mm, loss, loss_scale,
                 min_points, max_iterations, xtol_mm, ftol_rel, max_condition) -> ResectionResult:
    """:func:`resect` on observations that can all be used."""
    m = idx.size
    if m < min_points:
        return _failed(STATUS_TOO_FEW_POINTS, f"{m} usable observations, at least {min_points} needed", rig, m)
    problem = _Problem(rig, idx, uv, points_world)
    if T_world_rig_prior is None:
        return _failed(STATUS_NO_INITIAL_POSE, "no camera sees 4 or more points for PnP", rig, m)
    R = np.array(T_world_rig_prior[:3, :3], dtype=float)
    t = np.array(T_world_rig_prior[:3, 3], dtype=float)

    sigma = observation_sigma(sigma_px, point_sigma_mm, problem, R, t)
    w0 = 1.0 / sigma**2

    if loss not in LOSSES:
        raise ValueError(f"unknown loss {loss!r}; expected one of {sorted(LOSSES)}")
    loss_code = LOSSES[loss]
    R, t, cost, N, it, code = _levenberg_marquardt(
        np.ascontiguousarray(R), np.ascontiguousarray(t), problem.R_cr, problem.t_cr, problem.idx, problem.X,
        problem.uv, problem.f, problem.c, problem.d, np.ascontiguousarray(w0, dtype=float), loss_code,
        float(loss_scale), int(max_iterations), float(xtol_mm), float(ftol_rel), problem.r, problem.J, problem.w)
    if code == 3:
        return _failed(STATUS_DEGENERATE, "a control point lies behind its camera at the initial pose",
                       rig, m)
    status = {0: STATUS_CONVERGED, 1: STATUS_MAX_ITERATIONS, 2: STATUS_SINGULAR, 4: STATUS_DAMPED_OUT}[code]
    r, w = problem.r.copy(), problem.w.copy()

    scale = np.sqrt(np.diag(N))
    Ns = N / np.outer(scale, scale)
    cond = np.linalg.cond(Ns) if np.all(scale > 0) else np.inf
    if not np.isfinite(cond) or cond > max_condition:
        res = _failed(STATUS_DEGENERATE, f"normal matrix condition number {cond:.3g} (geometry too weak)",
                      rig, m)
        res.iterations = it
        return res

    dof = 2 * m - 6
    sigma0 = float(np.sqrt(cost / dof)) if dof > 0 else np.nan
    Q = np.linalg.inv(N)
    cov_internal = Q if sigma_px is not None else Q * (sigma0**2 if dof > 0 else np.nan)
    cov = cov_internal * np.outer(TO_REPORTED, TO_REPORTED)

    rlen2 = np.einsum("ni,ni->n", r, r)
    n_per = np.bincount(idx, minlength=rig.n_cameras)
    sums = np.bincount(idx, weights=rlen2, minlength=rig.n_cameras)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt(sums / n_per)
    message = {STATUS_CONVERGED: "", STATUS_MAX_ITERATIONS: f"stopped after {it} iterations without converging",
               STATUS_SINGULAR: f"the normal matrix became singular at iteration {it}",
               STATUS_DAMPED_OUT: f"no damped step lowered the cost after iteration {it}"}[status]
    return ResectionResult(make_transform(R, t), cov, sigma0, r, w, rms, n_per, it, status, message,
                           information=N)


def resect_single_camera(rig: Rig, camera: int, camera_index, uv, points_world,
                         T_world_rig_prior=None, **kwargs) -> ResectionResult:
    """Resection from one camera of the rig alone (the paper's single-camera mode).

    The returned pose is still ``T_world_rig``, through that camera's extrinsics, so
    that rig and single-camera results compare directly.
    """
    idx = np.asarray(camera_index, dtype=int).ravel()
    sel = idx == camera
    sigma = kwargs.pop("sigma_px", None)
    if sigma is not None and np.ndim(sigma) > 0:
        sigma = np.asarray(sigma)[sel]
    psig = kwargs.pop("point_sigma_mm", None)
    if psig is not None:
        psig = np.asarray(psig)[sel]
    res = resect(rig, idx[sel], np.asarray(uv)[sel], np.asarray(points_world)[sel],
                 T_world_rig_prior, sigma_px=sigma, point_sigma_mm=psig, **kwargs)
    return res
