"""Multi-camera space resection (paper section 3.3).

Unknowns: the rig pose ``T_world_rig`` (6 parameters). Observations: image
coordinates of LEDs with known world coordinates, seen by any camera of the rig.
The collinearity equations run through each camera's fixed extrinsics; the
weighted least-squares problem is solved by Levenberg-Marquardt with the analytic
Jacobian. The rotation is parameterized minimally by a left (world-frame)
rotation vector update, ``R <- exp([d_theta]x) R``, so no orthogonality
constraint is needed.

The collinearity equations are in :mod:`.collinearity`, the compiled fit and its data snooping in
:mod:`.robust_fit`, the small dense algebra in :mod:`..dense`, the pose's covariance and its convention (used
everywhere in the suite) in :mod:`.pose_covariance`, the observations' tests in :mod:`.snooping`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field

import numpy as np

from ...compiled import kernel_array
from ...geometry.rig import Rig
from ...geometry.transforms import make_transform
from .absolute_pose import consensus_pose, reprojection_errors, single_camera_pose
from .collinearity import ObservationProblem, usable_observations
from .robust_fit import AttemptSettings, Fit, LMStatus, attempt
from .pose_covariance import TO_REPORTED, observation_sigma
from .snooping import chi2_limit
from ..statuses import (STATUS_CONVERGED, STATUS_DAMPED_OUT, STATUS_DEGENERATE,  # noqa: F401
                       STATUS_INCONSISTENT, STATUS_MAX_ITERATIONS, STATUS_NO_INITIAL_POSE, STATUS_SINGULAR,
                       STATUS_TOO_FEW_POINTS)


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
    rms_px : float, RMS of the residual vector length over every observation, px (NaN when one was not usable);
        computed once, when first read.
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
    outliers: np.ndarray = field(default=None, repr=False)  # (m,) bool: observations that failed their test

    @property
    def n_outliers(self) -> int:
        return 0 if self.outliers is None else int(self.outliers.sum())

    @property
    def ok(self) -> bool:
        return self.status == STATUS_CONVERGED

    @property
    def std(self) -> np.ndarray:
        """(6,) standard deviations (deg, deg, deg, mm, mm, mm)."""
        return np.sqrt(np.diag(self.covariance))

    @functools.cached_property
    def rms_px(self) -> float:
        r = self.residuals_px
        if not len(r):
            return float("nan")
        # np.sqrt(np.mean(np.sum(r ** 2, axis=1))) to the last bit (the same pairwise sums), without the
        # wrappers' 10 us: the tracker reads it twice a frame
        return math.sqrt(np.add.reduce(np.add.reduce(r * r, axis=1)) / len(r))


from .losses import LOSS_CHOICES, LOSSES, ROBUST, Loss  # noqa: E402  (the names, light enough for the command line)


def initial_pose_pnp(rig: Rig, camera_index, uv, points_world):
    """Initial ``T_world_rig`` from single-camera PnP (OpenCV SQPnP), best camera wins.

    Each camera with at least 4 points is solved alone; the candidate pose with the
    smallest median reprojection error over *all* observations wins.

    Parameters
    ----------
    rig : Rig
    camera_index : (m,) int array, the camera of each observation.
    uv : (m, 2) array, observed image points, px.
    points_world : (m, 3) array, their control points, world frame, mm.

    Returns
    -------
    (4, 4) array ``T_world_rig``, mm, or None when no camera gives a pose.
    """
    idx = np.asarray(camera_index, dtype=int)
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    X = np.asarray(points_world, dtype=float).reshape(-1, 3)
    best, best_err = None, np.inf
    for k in range(rig.n_cameras):
        sel = idx == k
        if sel.sum() < 4:
            continue
        T_world_rig = single_camera_pose(rig, k, uv[sel], X[sel])
        if T_world_rig is None:
            continue
        err = np.median(reprojection_errors(rig, idx, uv, X, T_world_rig))
        if err < best_err:
            best, best_err = T_world_rig, err
    return best


def _per_observation(sigma_px, m: int) -> np.ndarray:
    """(m,) image sigmas, px, of a scalar or an (m,) array (writable and contiguous, as kernels take them)."""
    if np.ndim(sigma_px) == 0:
        return np.full(m, float(sigma_px))
    return kernel_array(np.broadcast_to(np.asarray(sigma_px, float), (m,)))


def _failed(status, message, rig, m) -> ResectionResult:
    nan6 = np.full((6, 6), np.nan)
    return ResectionResult(np.full((4, 4), np.nan), nan6, np.nan, np.full((m, 2), np.nan),
                           np.zeros(m), np.full(rig.n_cameras, np.nan), np.zeros(rig.n_cameras, int),
                           0, status, message, dropped=np.zeros(m, bool), outliers=np.zeros(m, bool))


@dataclass(frozen=True)
class ResectionOptions:
    """How :func:`resect` solves: the loss, the tests, the stopping rule and the fall-backs.

    Attributes
    ----------
    loss : {'robust', 'linear', 'huber', 'cauchy'}
        ``'robust'`` (the default): least squares with data snooping. Every observation is tested
        (its residual against its own covariance, chi-square with 2 dof at ``outlier_alpha``);
        the ones that fail are removed and the rest refitted, until the set is stable. When
        anything is flagged the same is done from a Cauchy fit, and from a consensus start when
        no attempt is accepted; the attempt with most observations that passes wins. The other
        losses fit once (IRLS for Huber and Cauchy, threshold ``loss_scale`` sigmas) and only
        *mark* the observations that fail their test.
    loss_scale : sigmas, the Huber and Cauchy losses' threshold.
    outlier_alpha : false-alarm probability of each observation's test.
    variance_alpha : false-alarm probability of the chi-square test of the variance factor
        (sigmas stated); a frame that fails it, or has more than half its observations flagged,
        is ``inconsistent``, never ``converged``.
    min_points : fewer observations give status ``too_few_points``.
    max_iterations, xtol_mm, ftol_rel : the stopping rule: a step moves no point at 1 m by more
        than ``xtol_mm`` (rotation) and no position by more than ``xtol_mm``, or the cost decrease
        it predicts is below ``ftol_rel`` of the cost (the floating-point floor, relative to the
        problem); at most ``max_iterations`` steps.
    max_condition : normal matrices worse conditioned than this (after scaling) give ``degenerate``.
    seed : seed of the consensus sampler.
    max_sigma0_px : where the variance factor is estimated (no ``sigma_px``, or relative ones), the
        largest plausible a-posteriori image sigma, px (``sigma0`` itself with unit weights, ``sigma0``
        times the RMS of the relative sigmas otherwise). A frame above it is ``inconsistent``, never
        ``converged``: residuals of several px RMS are not a calibrated rig seeing its LEDs (wrong
        labels, a wrong rig file), and a covariance scaled by them would hide that.
    consensus : with the robust loss, fall back to a consensus start (RANSAC) when no attempt from
        the start is accepted. False: a caller that already chose the pairs (the tracker) gets the
        rejection at once.
    """
    loss: str = ROBUST
    loss_scale: float = 3.0
    outlier_alpha: float = 1e-3
    variance_alpha: float = 1e-3
    min_points: int = 4
    max_iterations: int = 50
    xtol_mm: float = 1e-10
    ftol_rel: float = 1e-12
    max_condition: float = 1e12
    seed: int = 0
    max_sigma0_px: float = 3.0
    consensus: bool = True


DEFAULT_OPTIONS = ResectionOptions()


def resect(rig: Rig, camera_index, uv, points_world, T_world_rig_prior=None, *, sigma_px=None,
           point_sigma_mm=None, variance_known: bool | None = None, options: ResectionOptions | None = None,
           **changes) -> ResectionResult:
    """Solve the rig pose from matched image points of all cameras jointly.

    Parameters
    ----------
    rig : Rig
    camera_index : (m,) int array, camera of each observation (index into ``rig.cameras``).
    uv : (m, 2) array, observed image points, px (distorted, as measured).
    points_world : (m, 3) array, matched control points, world frame, mm.
    T_world_rig_prior : (4, 4) array, optional
        Starting pose. Without it, the start comes from :func:`initial_pose_pnp`, and from a
        consensus of generalized-pose samples (:func:`.absolute_pose.consensus_pose`) when that
        start does not lead to an accepted pose.
    sigma_px : float or (m,) array, optional
        Image standard deviation. Given: weights 1/sigma^2, an a-priori covariance and the
        chi-square test of the variance factor. Omitted: unit weights, covariance scaled by
        ``sigma0**2``, outliers tested against the variance factor estimated from the data.
    point_sigma_mm : (m,) or (m, 3) array, optional
        Control-point standard uncertainty, propagated into the weights.
    variance_known : False: ``sigma_px`` are relative (each spot's own uncertainty from the spot fit,
        whose overall scale is not trusted): weights 1/sigma^2, but the covariance is scaled by
        ``sigma0**2`` and the variance factor is estimated, not tested. Default: True when
        ``sigma_px`` is given.
    options : ResectionOptions, optional
        How to solve (default :data:`DEFAULT_OPTIONS`); ``**changes``: fields of it to change for this
        call (``resect(..., loss="huber")``).

    Returns
    -------
    ResectionResult
        ``outliers`` marks the observations that failed their test, ``dropped`` the ones that
        could not be used (not finite, or behind their camera at the pose).
    """
    o = dataclasses.replace(options or DEFAULT_OPTIONS, **changes) if changes else (options or DEFAULT_OPTIONS)
    loss, loss_scale, outlier_alpha, variance_alpha = o.loss, o.loss_scale, o.outlier_alpha, o.variance_alpha
    min_points, max_iterations, xtol_mm, ftol_rel = o.min_points, o.max_iterations, o.xtol_mm, o.ftol_rel
    max_condition, seed, max_sigma0_px, consensus = o.max_condition, o.seed, o.max_sigma0_px, o.consensus
    if loss not in LOSS_CHOICES:
        raise ValueError(f"unknown loss {loss!r}; expected one of {list(LOSS_CHOICES)}")
    idx_all = np.asarray(camera_index, dtype=np.int64).ravel()
    # one array type for the kernels: a read-only or strided array compiles them again
    uv_all = kernel_array(np.asarray(uv, dtype=float).reshape(-1, 2))
    X_all = kernel_array(np.asarray(points_world, dtype=float).reshape(-1, 3))
    m_all = idx_all.size
    sig_all = None if sigma_px is None else _per_observation(sigma_px, m_all)
    finite, m, w_image = usable_observations(uv_all, X_all, _NO_SIGMA if sig_all is None else sig_all, sig_all is not None)
    if m < min_points:
        res = _failed(STATUS_TOO_FEW_POINTS, f"{m} usable observations, at least {min_points} needed", rig, m_all)
        res.dropped = ~finite
        return res
    keep = slice(None) if m == m_all else np.flatnonzero(finite)
    problem = ObservationProblem(rig, idx_all[keep], uv_all[keep], X_all[keep])
    start = T_world_rig_prior
    if start is None:
        start = initial_pose_pnp(rig, problem.idx, problem.uv, problem.X)
    psig = None if point_sigma_mm is None else np.asarray(point_sigma_mm, float).reshape(m_all, -1)[keep]
    sigma_known = sigma_px is not None and (variance_known is None or bool(variance_known))
    q_obs = chi2_limit(float(outlier_alpha), 2)
    if sigma_known:
        def limit(dof):
            return chi2_limit(float(variance_alpha), dof) if dof > 0 else np.inf
    else:                       # estimated variance factor: plausible only up to max_sigma0_px
        ref_px = 1.0 if sig_all is None else float(np.sqrt(np.mean(sig_all[keep] ** 2)))
        s2_max = (float(max_sigma0_px) / ref_px) ** 2

        def limit(dof):
            return s2_max * dof if dof > 0 else np.inf
        limit.ref_px = ref_px

    if psig is None:                # the weights of the image sigmas alone: the same at every pose
        w_fixed = w_image if m == m_all else w_image[keep]

        def weights(R, t):
            return w_fixed
    else:
        def weights(R, t):
            return 1.0 / observation_sigma(None if sig_all is None else sig_all[keep], psig, problem, R, t) ** 2

    settings = AttemptSettings(first_loss=0, loss_scale=loss_scale, snoop=True, sigma_known=sigma_known, q_obs=q_obs,
                               min_points=min_points, max_iterations=max_iterations, xtol_mm=xtol_mm,
                               ftol_rel=ftol_rel)

    def run(T, first_loss, snoop, used=None):
        R, t = np.ascontiguousarray(T[:3, :3], float), np.ascontiguousarray(T[:3, 3], float)
        return attempt(problem, R, t, weights(R, t), settings._replace(first_loss=first_loss, snoop=snoop), used)

    def better(a, b):
        if b is None:
            return a
        if a is None:
            return b
        ka, kb = a.accepted(m, min_points, limit), b.accepted(m, min_points, limit)
        if ka != kb:
            return a if ka else b
        return a if (a.n_used, -a.cost) >= (b.n_used, -b.cost) else b

    fit = None
    if loss != ROBUST:
        if start is not None:
            fit = run(start, LOSSES[loss], snoop=False)
    else:
        if start is not None:
            fit = run(start, 0, snoop=True)
            if fit is None or fit.outliers.any() or not fit.accepted(m, min_points, limit):
                fit = better(fit, run(start, LOSSES[Loss.CAUCHY], snoop=True))
        if consensus and (fit is None or not fit.accepted(m, min_points, limit)):
            def refine(T, inliers):
                f = attempt(problem.subset(inliers), T[:3, :3].copy(), T[:3, 3].copy(), np.ones(int(inliers.sum())),
                            settings._replace(snoop=False, sigma_known=False, q_obs=np.inf))
                return None if f is None or f.code != LMStatus.CONVERGED else make_transform(f.R, f.t)
            T_cons, inliers = consensus_pose(rig, problem.idx, problem.uv, problem.X, seed=seed, refine=refine)
            if T_cons is not None:
                fit = better(fit, run(T_cons, 0, snoop=True, used=inliers))
    if fit is None:
        status = STATUS_NO_INITIAL_POSE if start is None else STATUS_DEGENERATE
        message = "no start: no camera sees 4 or more points for PnP and no consensus was found" \
            if start is None else "no start pose keeps enough observations in front of their cameras"
        res = _failed(status, message, rig, m_all)
        res.dropped = ~finite
        return res
    return _result(rig, problem, fit, keep, finite, m_all, sigma_known, limit, min_points, max_condition,
                   robust=loss == ROBUST)


def _result(rig, problem, fit: Fit, keep, finite, m_all, sigma_known, limit, min_points, max_condition,
            robust) -> ResectionResult:
    """The :class:`ResectionResult` of the chosen attempt, observations in the caller's order."""
    m = fit.used.size
    cond = fit.condition
    if not np.isfinite(cond) or cond > max_condition:
        res = _failed(STATUS_DEGENERATE, f"normal matrix condition number {cond:.3g} (geometry too weak)",
                      rig, m_all)
        res.iterations, res.dropped = fit.iterations, ~finite
        return res
    n_per, rms, n_used, n_out, n_behind = fit.n_per_camera, fit.rms_per_camera_px, fit.n_used, fit.n_outliers, \
        fit.n_behind
    dof = 2 * n_used - 6
    sigma0 = float(np.sqrt(fit.cost / dof)) if dof > 0 else np.nan
    cov = fit.Q * _REPORTED_OUTER if sigma_known else fit.Q * ((sigma0**2 if dof > 0 else np.nan) * _REPORTED_OUTER)
    status, it, message = _LM_STATUS[fit.code], fit.iterations, ""
    if status != STATUS_CONVERGED:
        message = _LM_MESSAGE[status].format(it=it)
    elif limit is not None and dof > 0 and fit.cost > limit(dof):
        status = STATUS_INCONSISTENT
        if sigma_known:
            message = (f"variance factor {fit.cost / dof:.3g} fails its chi-square test (limit "
                       f"{limit(dof) / dof:.3g}, {dof} dof): the residuals are larger than the stated image sigma")
        else:
            message = (f"a-posteriori image sigma {sigma0 * limit.ref_px:.3g} px exceeds the plausible "
                       f"{np.sqrt(limit(dof) / dof) * limit.ref_px:.3g} px: wrong labels or a wrong rig file?")
    elif robust and n_used < max(min_points, 0.5 * m):
        status = STATUS_INCONSISTENT
        message = f"{m - n_used} of {m} usable observations failed their test: no consistent majority"
    n_bad = m_all - m
    if n_bad or n_behind or n_out:
        notes = [message] if message else []
        if n_bad:
            notes.append(f"dropped {n_bad} not finite")
        if n_behind:
            notes.append(f"dropped {n_behind} behind their camera at the pose (wrong labels?)")
        if n_out:
            notes.append(f"{n_out} outlier{'s' if n_out > 1 else ''} {'removed' if robust else 'marked'} by data "
                         "snooping")
        message = "; ".join(notes)
    if n_bad:
        r_full, w_full = np.full((m_all, 2), np.nan), np.zeros(m_all)
        r_full[keep], w_full[keep] = fit.r, fit.w
        out_full, drop_full = np.zeros(m_all, bool), ~finite
        out_full[keep] = fit.outliers
        drop_full[keep] = ~fit.front
    else:                                       # the attempt's arrays are its own: no copy needed
        r_full, w_full, out_full, drop_full = fit.r, fit.w, fit.outliers, ~fit.front
    return ResectionResult(fit.T, cov, sigma0, r_full, w_full, rms, n_per, it, status, message, information=fit.N,
                           dropped=drop_full, outliers=out_full)


_REPORTED_OUTER = np.outer(TO_REPORTED, TO_REPORTED)
_NO_SIGMA = np.zeros(0)
_LM_STATUS = {LMStatus.CONVERGED: STATUS_CONVERGED, LMStatus.MAX_ITERATIONS: STATUS_MAX_ITERATIONS,
              LMStatus.SINGULAR: STATUS_SINGULAR, LMStatus.DAMPED_OUT: STATUS_DAMPED_OUT}
_LM_MESSAGE = {STATUS_MAX_ITERATIONS: "stopped after {it} iterations without converging",
               STATUS_SINGULAR: "the normal matrix became singular at iteration {it}",
               STATUS_DAMPED_OUT: "no damped step lowered the cost after iteration {it}"}


def resect_single_camera(rig: Rig, camera: int, camera_index, uv, points_world,
                         T_world_rig_prior=None, **kwargs) -> ResectionResult:
    """Resection from one camera of the rig alone (the paper's single-camera mode).

    The returned pose is still ``T_world_rig``, through that camera's extrinsics, so
    that rig and single-camera results compare directly.

    Parameters
    ----------
    rig : Rig
    camera : int, the camera used (an index into ``rig.cameras``); the other cameras' observations are left out.
    camera_index, uv, points_world, T_world_rig_prior : as :func:`resect` takes them.
    **kwargs : the keywords of :func:`resect`; a ``sigma_px`` or ``point_sigma_mm`` per observation is
        selected with the observations.

    Returns
    -------
    ResectionResult, its arrays over the selected camera's observations only.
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
