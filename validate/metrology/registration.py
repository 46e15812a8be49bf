"""Registration of the rig's world frame to a reference instrument's frame.

The laser tracker sees an SMR fixed on the rig at an unknown lever arm ``l`` (rig frame).
At station i the rig reports ``T_world_rig_i`` and the tracker measures ``q_i``:

    q_i = R_tw (p_i + s d_i) + t_tw,    p_i = R_i l + t_i,    T_tracker_world = [R_tw, t_tw]

with ``d_i`` how station i's SMR point moves per unit scale of the world frame (``p_i`` itself, a scale
about the origin, unless the caller computed it: a rigid rig resected in a scaled field does not scale).

The unknowns (T_tracker_world, and l unless it is stated, and the scale s between the world frame and
the tracker's where asked: a field surveyed at the wrong scale is then measured, not a misfit) are
solved by weighted Gauss-Newton over the stations chosen for fitting; residuals of held-out stations are reported apart, since
residuals on the fitting stations flatter the result (they are labelled as such).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry.transforms import make_transform, rotvec_to_matrix, skew

PARAMETERS = ("rx_deg", "ry_deg", "rz_deg", "tx_mm", "ty_mm", "tz_mm", "lx_mm", "ly_mm", "lz_mm", "scale_ppm")
_TO_REPORTED = np.array([180.0 / np.pi] * 3 + [1.0] * 6 + [1e6])


def rigid_fit(A: np.ndarray, B: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Least-squares rigid transform ``T_B_A`` with ``B ~ R A + t`` (Kabsch / Umeyama without scale).

    Parameters
    ----------
    A : (n, 3) array, points in frame A (mm).
    B : (n, 3) array, the same points in frame B (mm).
    weights : (n,) array, optional, their weights (their sum need not be 1).

    Returns
    -------
    (4, 4) array, ``T_B_A`` (a proper rotation, translation in mm).
    """
    A, B = np.asarray(A, float), np.asarray(B, float)
    w = np.ones(A.shape[0]) if weights is None else np.asarray(weights, float)
    w = w / w.sum()
    ca, cb = w @ A, w @ B
    H = ((A - ca) * w[:, None]).T @ (B - cb)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return make_transform(R, cb - R @ ca)


@dataclass
class Registration:
    """Result of :func:`register_lever_arm`.

    T_tracker_world : (4, 4); lever_arm_rig : (3,) mm; scale : s (0 unless fitted); covariance :
    (9, 9), or (10, 10) with the scale fitted, in the order of :data:`PARAMETERS` (deg for the rotation
    about tracker axes, ppm for the scale, mm otherwise);
    fit_residuals_mm : (n_fit, 3) on the fitting stations (these flatter: the fit chose them);
    sigma0 : a-posteriori sigma of unit weight; fit_stations : indices used.
    """

    T_tracker_world: np.ndarray
    lever_arm_rig: np.ndarray
    covariance: np.ndarray
    fit_residuals_mm: np.ndarray
    sigma0: float
    fit_stations: np.ndarray
    iterations: int
    lever_arm_estimated: bool
    scale: float = 0.0
    scale_estimated: bool = False

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))

    def predict(self, T_world_rig: np.ndarray, scale_sensitivity: np.ndarray | None = None) -> np.ndarray:
        """SMR positions (n, 3) in the tracker frame predicted from rig poses (n, 4, 4);
        ``scale_sensitivity`` (n, 3) as in :func:`register_lever_arm` (None: the points scale about the origin)."""
        p = self._points(T_world_rig, scale_sensitivity)
        return p @ self.T_tracker_world[:3, :3].T + self.T_tracker_world[:3, 3]

    def _points(self, T_world_rig, scale_sensitivity=None) -> np.ndarray:
        """The SMR points (n, 3) in the world frame, moved by the fitted scale."""
        T_world_rig = np.asarray(T_world_rig, float)
        p = np.einsum("nij,j->ni", T_world_rig[:, :3, :3], self.lever_arm_rig) + T_world_rig[:, :3, 3]
        return p + self.scale * (p if scale_sensitivity is None else np.asarray(scale_sensitivity, float))

    def prediction_jacobian(self, T_world_rig: np.ndarray, scale_sensitivity: np.ndarray | None = None) -> np.ndarray:
        """(n, 3, P) derivative of :meth:`predict` with respect to the parameters (internal units:
        radians, mm, and the scale as a ratio), P the size of :attr:`covariance`."""
        T_world_rig = np.asarray(T_world_rig, float)
        R = self.T_tracker_world[:3, :3]
        p0 = np.einsum("nij,j->ni", T_world_rig[:, :3, :3], self.lever_arm_rig) + T_world_rig[:, :3, 3]
        d = p0 if scale_sensitivity is None else np.asarray(scale_sensitivity, float)
        J = np.zeros((p0.shape[0], 3, self.covariance.shape[0]))
        J[:, :, :3] = -skew((p0 + self.scale * d) @ R.T)
        J[:, :, 3:6] = np.eye(3)
        if self.lever_arm_estimated:
            J[:, :, 6:9] = (1.0 + (self.scale if scale_sensitivity is None else 0.0)) * R @ T_world_rig[:, :3, :3]
        if self.scale_estimated:
            J[:, :, 9] = d @ R.T
        return J

    def prediction_covariance(self, T_world_rig: np.ndarray, joint: bool = False,
                              scale_sensitivity: np.ndarray | None = None) -> np.ndarray:
        """Covariance mm^2 of :meth:`predict` from the registration's own uncertainty, for testing held-out
        stations (their residual covariance is theirs plus this): (n, 3, 3) per station, or with
        ``joint`` (3n, 3n) with the correlation between stations the shared parameters make."""
        J = self.prediction_jacobian(T_world_rig, scale_sensitivity)
        n = J.shape[0]
        scale = _TO_REPORTED[:J.shape[2]]
        C = self.covariance / np.outer(scale, scale)
        if joint:
            Jf = J.reshape(3 * n, -1)
            return Jf @ C @ Jf.T
        return np.einsum("nij,jk,nlk->nil", J, C, J)

    def residuals(self, T_world_rig: np.ndarray, q_tracker: np.ndarray,
                  scale_sensitivity: np.ndarray | None = None) -> np.ndarray:
        """Measured minus predicted (n, 3) mm, e.g. on held-out stations."""
        return np.asarray(q_tracker, float) - self.predict(T_world_rig, scale_sensitivity)


def register_lever_arm(T_world_rig: np.ndarray, q_tracker: np.ndarray, point_cov: np.ndarray | None = None,
                       fit: np.ndarray | None = None, lever_arm_rig: np.ndarray | None = None,
                       max_iterations: int = 50, scale: bool = False,
                       scale_sensitivity: np.ndarray | None = None) -> Registration:
    """Fit ``T_tracker_world`` and the SMR lever arm from stations.

    Parameters
    ----------
    T_world_rig : (n, 4, 4) rig poses at the stations.
    q_tracker : (n, 3) mm, SMR positions measured by the tracker.
    point_cov : (n, 3, 3) mm^2 covariance of each observation (tracker and rig together);
        identity when omitted (then the covariance is scaled by sigma0^2).
    fit : indices or boolean mask of the stations used for fitting (default: all).
    lever_arm_rig : (3,) mm, a known lever arm (not estimated); None estimates it, which
        needs stations at different orientations.
    scale : also fit the scale s between the world frame and the tracker's.
    scale_sensitivity : (n, 3) mm per unit scale, how each station's SMR point (world frame) moves with the
        world frame's scale (e.g. a control field's, through the rig's resection: a rigid rig does not
        scale with the room). None: the points scale about the world origin, ``p (1 + s)``.

    Returns
    -------
    Registration
    """
    T_world_rig = np.asarray(T_world_rig, float)
    q = np.asarray(q_tracker, float)
    n_all = q.shape[0]
    sel = np.arange(n_all) if fit is None else np.flatnonzero(np.isin(np.arange(n_all), fit)) \
        if np.asarray(fit).dtype != bool else np.flatnonzero(fit)
    Ti, qi = T_world_rig[sel], q[sel]
    di = None if scale_sensitivity is None else np.asarray(scale_sensitivity, float)[sel]
    C = np.broadcast_to(np.eye(3), (sel.size, 3, 3)) if point_cov is None else np.asarray(point_cov)[sel]
    W = np.linalg.inv(C)
    estimate_l = lever_arm_rig is None
    l = np.zeros(3) if estimate_l else np.asarray(lever_arm_rig, float)
    p = np.einsum("nij,j->ni", Ti[:, :3, :3], l) + Ti[:, :3, 3]
    T = rigid_fit(p, qi)
    R, t, s = T[:3, :3], T[:3, 3], 0.0
    # parameter columns: rotation, translation, lever arm (where estimated), scale (where fitted)
    cols = list(range(6)) + (list(range(6, 9)) if estimate_l else []) + ([9] if scale else [])
    size = 10 if scale else 9
    it = 0
    for it in range(1, max_iterations + 1):
        p = np.einsum("nij,j->ni", Ti[:, :3, :3], l) + Ti[:, :3, 3]
        d = p if di is None else di
        RP = (p + s * d) @ R.T
        r = qi - (RP + t)
        J = np.zeros((sel.size, 3, size))
        J[:, :, :3] = -skew(RP)
        J[:, :, 3:6] = np.eye(3)
        if estimate_l:
            J[:, :, 6:9] = (1.0 + (s if di is None else 0.0)) * R @ Ti[:, :3, :3]
        if scale:
            J[:, :, 9] = d @ R.T
        J = J[:, :, cols]
        JW = np.einsum("nki,nkj->nij", J, W)
        N = np.einsum("nij,njk->ik", JW, J)
        g = np.einsum("nij,nj->i", JW, r)
        step = np.zeros(size)
        step[cols] = np.linalg.solve(N, g)
        R = rotvec_to_matrix(step[:3]) @ R
        t = t + step[3:6]
        l = l + step[6:9]
        ds = step[9] if scale else 0.0
        s = s + ds
        if np.linalg.norm(step[:3]) * 1e4 + np.linalg.norm(step[3:9]) + abs(ds) * 1e4 < 1e-10:
            break
    p = np.einsum("nij,j->ni", Ti[:, :3, :3], l) + Ti[:, :3, 3]
    r = qi - ((p + s * (p if di is None else di)) @ R.T + t)
    dof = 3 * sel.size - len(cols)
    chi2 = float(np.einsum("ni,nij,nj->", r, W, r))
    sigma0 = np.sqrt(chi2 / dof) if dof > 0 else np.nan
    Q = np.linalg.inv(N)
    if point_cov is None:
        Q = Q * sigma0**2
    cov = np.zeros((size, size))
    cov[np.ix_(cols, cols)] = Q
    cov *= np.outer(_TO_REPORTED[:size], _TO_REPORTED[:size])
    return Registration(make_transform(R, t), l, cov, r, float(sigma0), sel, it, estimate_l, float(s), bool(scale))


def fit_residual_chi2(reg: Registration, T_world_rig: np.ndarray, point_cov: np.ndarray,
                      joint_cov: np.ndarray, scale_sensitivity: np.ndarray | None = None) -> tuple[float, int]:
    """The registration's fitting-station residuals tested with their full covariance: ``(chi2, dof)``.

    The fit weighed each station by its own covariance (``point_cov``); errors common to the stations (e.g.
    a lever-arm calibration error) correlate them, and the transform absorbs part of such an error. The
    statistic is ``r' C_r^+ r`` with ``C_r = (I - H) C (I - H)'`` the covariance of the residuals the fit
    leaves (``H`` its weighted hat matrix, ``C`` = ``joint_cov``), chi-square with ``3 n - p`` dof under the
    model. With ``joint_cov`` block-diagonal (``point_cov``) it is the usual ``sigma0^2 dof``.

    Parameters
    ----------
    reg : the registration; ``reg.fit_stations`` index ``T_world_rig`` and ``point_cov``.
    T_world_rig : (N, 4, 4) every station's rig pose.
    point_cov : (N, 3, 3) mm^2, the covariance each station was weighed with.
    joint_cov : (3 n, 3 n) mm^2, the fitting stations' residual covariance with their correlation.
    scale_sensitivity : (N, 3), as the registration was fitted with.

    Returns
    -------
    chi2 : float, the statistic.
    dof : int, ``3 n - p``.
    """
    sel = np.asarray(reg.fit_stations, int)
    T, C_own = np.asarray(T_world_rig, float)[sel], np.asarray(point_cov, float)[sel]
    n = sel.size
    J = reg.prediction_jacobian(T, None if scale_sensitivity is None else np.asarray(scale_sensitivity)[sel])
    keep = np.abs(J).reshape(-1, J.shape[2]).max(axis=0) > 0
    J = J[:, :, keep].reshape(3 * n, -1)
    W = np.zeros((3 * n, 3 * n))
    for i, Wi in enumerate(np.linalg.inv(C_own)):
        W[3 * i:3 * i + 3, 3 * i:3 * i + 3] = Wi
    WJ = W @ J
    I_H = np.eye(3 * n) - J @ np.linalg.solve(J.T @ WJ, WJ.T)
    C_r = I_H @ np.asarray(joint_cov, float) @ I_H.T
    dof = 3 * n - J.shape[1]
    lam, vec = np.linalg.eigh(0.5 * (C_r + C_r.T))
    lam, vec = lam[-dof:], vec[:, -dof:]                     # the residuals' space: rank 3 n - p
    z = vec.T @ reg.fit_residuals_mm.reshape(-1)
    return float(np.sum(z * z / lam)), int(dof)


NO_LENGTH_EFFECT = 1e-3      # mm of length per mm of lever-arm error: below it, a direction moves no length


@dataclass
class LeverArmObservability:
    """How well a station design tests the stated SMR lever arm (:func:`lever_arm_observability`).

    directions_rig : (3, 3), rows the principal directions of a lever-arm error in the rig's axes, best
        tested first; detectable_mm : (3,) the error along each that the test finds with the stated power
        (inf: the design cannot test it); length_effect_mm_per_mm : (3,) the largest change of a test length
        per mm of error along each direction (below :data:`NO_LENGTH_EFFECT`: it moves no length).
    """

    directions_rig: np.ndarray
    detectable_mm: np.ndarray
    length_effect_mm_per_mm: np.ndarray
    alpha: float
    power: float
    dof: int

    def undetected_length_error_mm(self) -> np.ndarray:
        """(3,) the largest length error an error just below :attr:`detectable_mm` along each direction
        could cause (inf where the design cannot test a direction that moves lengths)."""
        with np.errstate(invalid="ignore"):
            e = self.detectable_mm * self.length_effect_mm_per_mm
        return np.where(self.length_effect_mm_per_mm < NO_LENGTH_EFFECT, 0.0, e)


def lever_arm_observability(reg: Registration, T_world_rig: np.ndarray, point_cov: np.ndarray,
                            pairs: np.ndarray, alpha: float, power: float = 0.5,
                            tested: np.ndarray | None = None,
                            scale_sensitivity: np.ndarray | None = None) -> LeverArmObservability:
    """Which components of a lever-arm error the registration's chi-square test (on the stations ``tested``,
    default all, the registration's own parameters fitted) can find, and what each does to the lengths.

    An error ``d`` (rig axes) of the stated lever arm moves station i's predicted SMR point by
    ``R_tracker_world R_i d`` (times ``1 + s`` for a scale about the origin); the part the registration's
    parameters absorb is removed (a weighted
    projection), and the rest raises the test statistic by the noncentrality ``d' M d``. Along each
    eigenvector of ``M`` the detectable error is the one whose noncentrality gives the test ``power`` at
    ``alpha`` (non-central chi-square, dof ``3 n - p``). A length between stations a and b moves by
    ``u_ab . (R_b - R_a) d``.

    Parameters
    ----------
    reg : the registration (lever arm stated, not estimated).
    T_world_rig : (n, 4, 4) the stations' rig poses.
    point_cov : (n, 3, 3) mm^2 the covariance of each station's residual.
    pairs : (m, 2) station indices of each test length.
    alpha, power : the test's false-alarm probability and the detection probability asked for.
    tested : indices of the stations the test is computed on (the registration's fitting stations).
    scale_sensitivity : (n, 3), as the registration was fitted with.

    Returns
    -------
    LeverArmObservability
    """
    from scipy import optimize, stats
    T_all = np.asarray(T_world_rig, float)
    tested = np.arange(T_all.shape[0]) if tested is None else np.asarray(tested, int)
    T, point_cov = T_all[tested], np.asarray(point_cov)[tested]
    n = T.shape[0]
    Jg = reg.prediction_jacobian(T, None if scale_sensitivity is None else np.asarray(scale_sensitivity)[tested])
    keep = np.abs(Jg).reshape(-1, Jg.shape[2]).max(axis=0) > 0          # the parameters the fit has
    Jg = Jg[:, :, keep].reshape(3 * n, -1)
    about_origin = reg.scale if scale_sensitivity is None else 0.0
    Jl = ((1.0 + about_origin) * reg.T_tracker_world[:3, :3] @ T[:, :3, :3]).reshape(3 * n, 3)
    W = np.zeros((3 * n, 3 * n))
    for i, Ci in enumerate(np.linalg.inv(point_cov)):
        W[3 * i:3 * i + 3, 3 * i:3 * i + 3] = Ci
    WJg = W @ Jg
    P = WJg @ np.linalg.solve(Jg.T @ WJg, WJg.T)
    M = Jl.T @ (W - P) @ Jl
    lam, vec = np.linalg.eigh(0.5 * (M + M.T))
    order = np.argsort(lam)[::-1]
    lam, vec = lam[order], vec[:, order].T
    dof = 3 * n - Jg.shape[1]
    crit = stats.chi2.isf(alpha, dof)
    nc = optimize.brentq(lambda x: stats.ncx2.sf(crit, dof, x) - power, 1e-9, 1e6)
    scale_of_M = max(float(lam.max()), 1e-300)
    # a direction 1000 times harder to find than the best one is one the design does not test
    detectable = np.where(lam > 1e-6 * scale_of_M, np.sqrt(nc / np.maximum(lam, 1e-300)), np.inf)
    p = np.einsum("nij,j->ni", T_all[:, :3, :3], reg.lever_arm_rig) + T_all[:, :3, 3]
    a, b = np.asarray(pairs, int).T
    u = p[b] - p[a]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    dR = T_all[b, :3, :3] - T_all[a, :3, :3]                             # (m, 3, 3)
    effect = np.abs(np.einsum("mi,mij,kj->mk", u, dR, vec)).max(axis=0)
    return LeverArmObservability(vec, detectable, effect, float(alpha), float(power), int(dof))
