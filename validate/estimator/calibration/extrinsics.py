"""A rig's calibration adjusted on captures of the control field: the rig's station poses, the chosen
cameras' ``T_rig_cam`` and, on request, cameras' intrinsics estimated together (a bundle adjustment), the
other cameras holding the rig frame.

The rig frame of a multi-camera rig is defined by its cameras: with every camera free, the frame has no
datum (six degrees of freedom of gauge). The cameras held at their calibrated extrinsics (at least one)
are the datum; each freed camera's change is measured against the rig frame they define. The world frame
is the control field's: its coordinates are known, or observations with the survey's sigmas.

A change of camera ``c`` is ``delta_c = (omega_c, dc_c)``: its orientation turned by the small rotation
``omega_c`` (deg, about rig axes, applied on the left: ``R_rig_cam = R(omega) R_rig_cam_stated``) and its
centre moved by ``dc_c`` (mm, rig axes: ``t_rig_cam = t_stated + dc``). Intrinsics are OpenCV's: focal
lengths and principal point (px) and the distortion's k1, k2, p1, p2.

Observations are spot centres averaged over the still frames of a station (:mod:`.observations`), the
parameters named and stated as in :mod:`.parameters`:
each with its standard uncertainty from the frames' scatter (and the camera model's residual where the rig
file states it), so that a long still burst weighs what it is worth.
"""
from __future__ import annotations

from dataclasses import dataclass, field as dataclass_field

import numpy as np
from scipy.special import chdtri

from ...geometry.camera import LENS_SIZE, distort_normalized, project_camera_points
from ...geometry.rig import ControlField, Rig
from ...geometry.transforms import rotvec_to_matrix, skew
from ...io.rig_file import READ_NOTES
# the capture and the parameters, where the suite and its users import them from
from .observations import StationObservations, resect_stations, station_observations  # noqa: F401
from .parameters import (DEG, DISTORTION_FREED, EXTRINSIC_NAMES, INTRINSIC_GROUPS, INTRINSIC_UNITS,  # noqa: F401
                         _N_FREED, apply_changes, camera_with_intrinsics, intrinsic_column, intrinsic_names,
                         intrinsic_value, stated_covariance, stated_intrinsic_covariance)


@dataclass
class CalibrationAdjustment:
    """Result of :func:`adjust_calibration`.

    T_world_rig : (S, 4, 4) station poses; delta : (C, 6) each camera's extrinsic change (deg, mm; zero where
    held); free : the cameras whose extrinsics were adjusted (those freed, then those adjusted within the
    covariance the rig file states for them); intrinsics : {camera index: {name: value}} the
    adjusted values of the intrinsics freed (px; distortion coefficients unitless); parameters : the names of
    the calibration's adjusted parameters, ``(camera index, name)`` with the freed extrinsics first (in
    ``free`` order, :data:`EXTRINSIC_NAMES`) and then the intrinsics; covariance : their covariance (deg, mm,
    px), scaled by the variance factor unless the sigmas are known; field_xyz : (N, 3) mm the control points
    as adjusted (the survey itself when the field was held); chi2, dof : the weighted residuals' sum of
    squares (field observations included) and the redundancy; variance_factor : chi2 / dof;
    residuals_px : (m, 2); outliers : (m,) bool, spot centres removed by data snooping; converged.
    """

    T_world_rig: np.ndarray
    delta: np.ndarray
    covariance: np.ndarray
    free: tuple
    chi2: float
    dof: int
    variance_factor: float
    sigma_known: bool
    residuals_px: np.ndarray
    converged: bool
    intrinsics: dict = dataclass_field(default_factory=dict)
    parameters: list = dataclass_field(default_factory=list)
    field_xyz: np.ndarray | None = None
    outliers: np.ndarray | None = None

    def camera_covariance(self, camera: int) -> np.ndarray:
        """(6, 6) covariance of one freed camera's extrinsic change (deg, mm)."""
        k = list(self.free).index(camera)
        return self.covariance[6 * k:6 * k + 6, 6 * k:6 * k + 6]

    def parameter_covariance(self, camera: int, names) -> np.ndarray:
        """Covariance of one camera's parameters ``names`` (of :data:`EXTRINSIC_NAMES` and the intrinsics)."""
        idx = [self.parameters.index((camera, n)) for n in names]
        return self.covariance[np.ix_(idx, idx)]

    def standard_uncertainty(self) -> np.ndarray:
        """(P,) the standard uncertainty of each of ``parameters``."""
        return np.sqrt(np.diag(self.covariance))

    def correlations(self, threshold: float = 0.9) -> list:
        """Pairs of ``parameters`` correlated beyond ``threshold`` in magnitude: ``(a, b, rho)``."""
        sd = self.standard_uncertainty()
        with np.errstate(invalid="ignore", divide="ignore"):
            rho = self.covariance / np.outer(sd, sd)
        i, j = np.nonzero(np.triu(np.abs(rho) > threshold, 1))
        return [(self.parameters[a], self.parameters[b], float(rho[a, b])) for a, b in zip(i, j)]

    def T_rig_cam(self, rig: Rig) -> np.ndarray:
        """(C, 4, 4) the extrinsics with the changes applied."""
        return apply_changes(rig.T_rig_cam, self.delta)


class NotDetermined(np.linalg.LinAlgError):
    """The capture does not determine some of the adjustment's parameters (its normal matrix is singular
    or nearly so): ``parameters`` names them, ``(camera index, name)``, or ``("station", index)``."""

    def __init__(self, parameters):
        self.parameters = list(parameters)
        super().__init__("not determined: " + ", ".join(f"{a} {b}" for a, b in self.parameters))


MAX_CONDITION = 1e12         # of the column-equilibrated normal matrix: beyond it a parameter is not determined


def observation_jacobians(X, obs: StationObservations, T_world_rig, T_rig_cam, f, c, d):
    """Every observation's predicted image point and its Jacobians.

    Parameters
    ----------
    X : (N, 3) mm, the control points (world frame).
    obs : anything with ``station``, ``camera``, ``led`` (m,) int arrays (:class:`StationObservations`).
    T_world_rig : (S, 4, 4) the stations' poses; T_rig_cam : (C, 4, 4) the cameras' extrinsics.
    f, c : (C, 2) px, each camera's focal lengths and principal point; d : (C, 9) its lens vector.

    Returns
    -------
    uv : (m, 2) px; d uv / d (station rotation rad, station translation mm; world axes, on the left) (m, 2, 6);
    d uv / d (camera rotation deg, camera centre mm; rig axes) (m, 2, 6); d uv / d (the LED's world
    coordinates, mm) (m, 2, 3); d uv / d (fx, fy, cx, cy and the first four lens coefficients) (m, 2, 8).
    """
    R_wr, t_wr = T_world_rig[obs.station, :3, :3], T_world_rig[obs.station, :3, 3]
    R_rc, t_rc = T_rig_cam[obs.camera, :3, :3], T_rig_cam[obs.camera, :3, 3]
    v = X[obs.led] - t_wr
    X_rig = np.einsum("mji,mj->mi", R_wr, v)                            # R_wr' (X - t_wr)
    u = X_rig - t_rc
    X_cam = np.einsum("mji,mj->mi", R_rc, u)                            # R_rc' (X_rig - t_rc)
    fo, co, do = f[obs.camera], c[obs.camera], d[obs.camera]
    uv, J_proj = project_camera_points(X_cam, fo, co, do, jacobian=True)
    A = np.einsum("mij,mjk->mik", J_proj, np.transpose(R_rc, (0, 2, 1)))   # d uv / d X_rig
    # a rotation rho on the left of R_wr: d X_rig = R_wr' [v]x rho; a translation: d X_rig = -R_wr' d t
    R_wr_T = np.transpose(R_wr, (0, 2, 1))
    J_point = np.einsum("mij,mjk->mik", A, R_wr_T)
    J_station = np.concatenate([np.einsum("mij,mjk->mik", J_point, skew(v)), -J_point], axis=2)
    # the camera turned by omega (deg) on the left of R_rc: d X_cam = R_rc' [u]x omega; its centre moved: -R_rc' dc
    J_camera = np.concatenate([np.einsum("mij,mjk->mik", A, skew(u)) * DEG, -A], axis=2)
    # uv = f * distorted(x / z) + c; either lens is linear in its first four coefficients, so a unit step is
    # the derivative
    xy = X_cam[:, :2] / X_cam[:, 2:3]
    xd = distort_normalized(xy, do)
    J_intrinsic = np.zeros((len(uv), 2, 4 + _N_FREED))
    J_intrinsic[:, 0, 0], J_intrinsic[:, 1, 1] = xd[:, 0], xd[:, 1]
    J_intrinsic[:, 0, 2] = J_intrinsic[:, 1, 3] = 1.0
    for i in range(_N_FREED):
        step = np.zeros(LENS_SIZE)
        step[i] = 1.0
        J_intrinsic[:, :, 4 + i] = fo * (distort_normalized(xy, do + step) - xd)
    return uv, J_station, J_camera, J_point, J_intrinsic


def _summed(index: np.ndarray, values: np.ndarray, size: int) -> np.ndarray:
    """(size,) the sums of ``values`` at flat ``index`` (a scatter-add, as ``np.add.at`` but faster)."""
    return np.bincount(index.ravel(), weights=values.ravel(), minlength=size)


def _null_parameters(N: np.ndarray, names: list) -> list:
    """The parameters in the weak directions of the normal matrix ``N`` (column-equilibrated condition beyond
    :data:`MAX_CONDITION`); empty when it is well conditioned."""
    s = np.sqrt(np.diag(N))
    if not np.all(s > 0):
        return [names[i] for i in np.flatnonzero(~(s > 0))]
    lam, V = np.linalg.eigh(N / np.outer(s, s))
    weak = lam < lam[-1] / MAX_CONDITION
    if not weak.any():
        return []
    share = np.sqrt(np.sum(V[:, weak] ** 2, axis=1))                   # each parameter's part in the weak space
    return [names[i] for i in np.flatnonzero(share > 0.3)] or [names[int(np.argmax(share))]]


def adjust_calibration(rig: Rig, field: ControlField, obs: StationObservations, T_world_rig0: np.ndarray,
                       free=(), intrinsics=None, field_observed: bool = False, sigma_known: bool = False,
                       robust: bool = False, outlier_alpha: float = 1e-3, stated=None,
                       max_iterations: int = 50) -> CalibrationAdjustment:
    """Bundle adjustment (Gauss-Newton) of the station poses and the chosen camera parameters.

    Parameters
    ----------
    rig : the rig as calibrated (the cameras whose extrinsics are held define the rig frame).
    field : the control field (world frame, mm).
    obs : the stations' mean spot centres (:func:`station_observations`).
    T_world_rig0 : (S, 4, 4) initial station poses (e.g. each station's resection).
    free : indices of the cameras whose extrinsics are estimated; at least one camera stays held.
    intrinsics : {camera index: groups of :data:`INTRINSIC_GROUPS`} the intrinsics estimated (any camera,
        held or freed).
    field_observed : the control points' coordinates are parameters, observed by the survey with its stated
        sigmas (``field.sigma``, mm), instead of known: their uncertainty then enters the covariance.
    sigma_known : the observations' sigmas are absolute (the covariance is not scaled by the variance
        factor).
    stated : {camera index: (6, 6) covariance (deg, mm)} of extrinsics known within that uncertainty
        (default: :func:`stated_covariance`, the rig file's recalibrated cameras). Such a camera, unless
        freed, is adjusted with its stated extrinsics as an observation (a change of zero with that
        covariance) and is listed in ``free`` with the freed ones; the rig frame is held by the cameras
        neither freed nor stated with an uncertainty (at least one).
    robust : data snooping: after the fit every spot centre is tested (its residual against its own
        covariance, chi-square with 2 dof at ``outlier_alpha``, scaled by the variance factor unless the
        sigmas are known); the worst failing one is removed and the adjustment repeated, until none fails.
    max_iterations : of each Gauss-Newton fit; it converges when every step is below 1e-8 of its
        parameter's standard deviation given the others.

    Returns
    -------
    CalibrationAdjustment

    Raises
    ------
    NotDetermined : the capture does not determine some parameters (named).
    """
    free = tuple(int(c) for c in free)
    stated = stated_covariance(rig) if stated is None else {int(c): np.asarray(Q, float) for c, Q in stated.items()}
    prior = {c: Q for c, Q in stated.items() if c not in free}
    if len(set(free) | set(prior)) == rig.n_cameras:
        raise ValueError("at least one camera must stay held at extrinsics known exactly: the held cameras "
                         "define the rig frame")
    free = free + tuple(sorted(prior))
    # a stated change of zero, whitened: W' W = Q^-1, so the rows W (0 - delta) have unit covariance
    prior_rows = {c: np.linalg.cholesky(np.linalg.inv(Q)).T for c, Q in prior.items()}
    intr = {int(c): intrinsic_names(g, rig.cameras[int(c)].lens_model) for c, g in sorted((intrinsics or {}).items())
            if g}
    S, m, C = T_world_rig0.shape[0], obs.uv.shape[0], rig.n_cameras
    k = len(free)
    parameters = [(c, n) for c in free for n in EXTRINSIC_NAMES] + [(c, n) for c, ns in intr.items() for n in ns]
    P_cal = len(parameters)
    leds = np.unique(obs.led) if field_observed else np.zeros(0, int)
    L = len(leds)
    names = [("station", s) for s in range(S) for _ in range(6)] + parameters + \
        [("point", field.ids[i]) for i in leds for _ in range(3)]
    slot = np.full(C, -1)
    slot[list(free)] = np.arange(k)
    led_slot = np.full(len(field), -1)
    led_slot[leds] = np.arange(L)
    intr_cols = {c: (np.array([intrinsic_column(n, rig.cameras[c].lens_model) for n in ns]),
                     6 * S + parameters.index((c, ns[0])) + np.arange(len(ns))) for c, ns in intr.items()}
    T = np.array(T_world_rig0, float, copy=True)
    delta = np.zeros((C, 6))
    lens = np.hstack(rig.per_camera_arrays())        # (C, 13): fx fy cx cy and the lens vector
    f, cc, d = lens[:, :2], lens[:, 2:4], lens[:, 4:]     # views: a step to ``lens`` moves them
    X = np.array(field.xyz, float, copy=True)
    w = 1.0 / obs.sigma
    w_field = 1.0 / field.sigma[leds].reshape(-1) if L else np.zeros(0)
    used = np.ones(m, bool)
    outliers = np.zeros(m, bool)
    q_obs = float(chdtri(2, outlier_alpha))

    R = 6 * S + P_cal                                   # the parameters other than the control points
    width = max([len(ns) for ns in intr.values()], default=0)

    def system():
        """Each used spot centre's whitened residual and Jacobian, compactly: its non-zero columns among the
        first R parameters (station, extrinsic change, intrinsics; -1: none) and its point's 3 columns."""
        uv, Js, Jc, Jx, Ji = observation_jacobians(X, obs, T, apply_changes(rig.T_rig_cam, delta), f, cc, d)
        u = np.flatnonzero(used)
        n = len(u)
        cam = obs.camera[u]
        cols = np.full((n, 12 + width), -1)
        vals = np.zeros((n, 2, 12 + width))
        cols[:, :6] = 6 * obs.station[u, None] + np.arange(6)
        vals[:, :, :6] = Js[u]
        on = slot[cam] >= 0
        cols[on, 6:12] = 6 * S + 6 * slot[cam[on], None] + np.arange(6)
        vals[on, :, 6:12] = Jc[u[on]]
        for c, (src, dst) in intr_cols.items():
            sel = np.flatnonzero(cam == c)
            cols[sel, 12:12 + len(dst)] = dst
            vals[sel, :, 12:12 + len(dst)] = Ji[u[sel]][:, :, src]
        wu = w[u, None]
        return uv, u, cols, vals * wu[:, :, None], Jx[u] * wu[:, :, None], led_slot[obs.led[u]], (obs.uv[u] - uv[u]) * wu

    def normal_equations():
        """The normal equations with the control points eliminated (their normal blocks are 3 x 3 each):
        the reduced matrix over the first R parameters, its right-hand side, and what recovers the points."""
        uv, u, cols, vals, pv, lp, e = system()
        ok = cols >= 0
        ci = np.where(ok, cols, 0)
        vals = vals * ok[:, None, :]
        B = np.einsum("maw,mav->mwv", vals, vals)
        N = _summed(ci[:, :, None] * R + ci[:, None, :], B, R * R).reshape(R, R)
        g = _summed(ci, np.einsum("maw,ma->mw", vals, e), R)
        chi2 = float(np.sum(e ** 2))
        for c, W in prior_rows.items():
            block = slice(6 * S + 6 * slot[c], 6 * S + 6 * slot[c] + 6)
            rp = -W @ delta[c]
            N[block, block] += W.T @ W
            g[block] += W.T @ rp
            chi2 += float(rp @ rp)
        if not L:
            return N, g, None, None, None, chi2, (uv, u, cols, ci, vals, pv, lp, e)
        nine = 9 * lp[:, None, None] + 3 * np.arange(3)[:, None] + np.arange(3)
        D = _summed(nine, np.einsum("mai,maj->mij", pv, pv), 9 * L).reshape(L, 3, 3)
        D[:, [0, 1, 2], [0, 1, 2]] += w_field.reshape(L, 3) ** 2
        rf = (field.xyz[leds] - X[leds]) * w_field.reshape(L, 3)
        chi2 += float(np.sum(rf ** 2))
        gp = _summed(3 * lp[:, None] + np.arange(3), np.einsum("mai,ma->mi", pv, e), 3 * L).reshape(L, 3)
        gp += rf * w_field.reshape(L, 3)
        at = (ci * L + lp[:, None])[:, :, None] * 3 + np.arange(3)
        Nrp = _summed(at, np.einsum("maw,mai->mwi", vals, pv), 3 * R * L).reshape(R, L, 3)
        return N, g, D, gp, Nrp, chi2, (uv, u, cols, ci, vals, pv, lp, e)

    def reduced(N, g, D, gp, Nrp):
        """(S_r, rhs, D^-1, G = N_rp D^-1): the Schur complement of the points' blocks."""
        if D is None:
            return N, g, None, None
        Dinv = np.linalg.inv(D)
        G = np.einsum("rli,lij->rlj", Nrp, Dinv)
        return N - np.einsum("rli,sli->rs", G, Nrp), g - np.einsum("rli,li->r", G, gp), Dinv, G

    def fit():
        for _ in range(max_iterations):
            N, g, D, gp, Nrp, _, _ = normal_equations()
            Sr, rhs, Dinv, G = reduced(N, g, D, gp, Nrp)
            weak = _null_parameters(Sr, names[:R])
            if weak:
                raise NotDetermined(dict.fromkeys(weak))
            step = np.linalg.solve(Sr, rhs)
            xs = step[:6 * S].reshape(S, 6)
            T[:, :3, :3] = rotvec_to_matrix(xs[:, :3]) @ T[:, :3, :3]
            T[:, :3, 3] += xs[:, 3:]
            cal = step[6 * S:R]
            if k:
                delta[list(free)] += cal[:6 * k].reshape(k, 6)
            for c, (src, dst) in intr_cols.items():
                lens[c, src] += cal[dst - 6 * S]
            size = np.abs(step) * np.sqrt(np.diag(N))
            if L:
                dX = np.einsum("lij,lj->li", Dinv, gp - np.einsum("rli,r->li", Nrp, step))
                X[leds] += dX
                size = np.r_[size, (np.abs(dX) * np.sqrt(np.diagonal(D, axis1=1, axis2=2))).ravel()]
            if np.max(size) < 1e-8:
                return True
        return False

    while True:
        converged = fit()
        N, g, D, gp, Nrp, chi2, (uv, u, cols, ci, vals, pv, lp, e) = normal_equations()
        Sr, _, Dinv, G = reduced(N, g, D, gp, Nrp)
        Q = np.linalg.inv(Sr)                           # the first R parameters' (marginal) cofactor matrix
        dof = int(2 * len(u) + 6 * len(prior_rows) - R)
        s2 = chi2 / dof if dof > 0 else np.nan
        if not robust or dof <= 0 or used.sum() <= 0.8 * m:
            break
        # the fit's share of each residual, J_i Q_full J_i', from the blocks of the full inverse it touches
        H = np.einsum("maw,mwv,mbv->mab", vals, Q[ci[:, :, None], ci[:, None, :]], vals)
        if L:
            Q_rp = -np.einsum("rs,sli->rli", Q, G)          # the inverse's parameter-point blocks
            Q_pp = Dinv - np.einsum("rli,rlj->lij", G, Q_rp)
            cross = np.einsum("maw,mwi,mbi->mab", vals, Q_rp[ci, lp[:, None]], pv)
            H += cross + np.transpose(cross, (0, 2, 1)) + np.einsum("mai,mij,mbj->mab", pv, Q_pp[lp], pv)
        Cr = np.eye(2) - H                                           # whitened residual covariance
        det = Cr[:, 0, 0] * Cr[:, 1, 1] - Cr[:, 0, 1] ** 2
        stat = (e[:, 0] ** 2 * Cr[:, 1, 1] - 2 * e[:, 0] * e[:, 1] * Cr[:, 0, 1] + e[:, 1] ** 2 * Cr[:, 0, 0])
        stat = np.where(det > 1e-4, stat / np.where(det > 1e-4, det, 1.0), 0.0) / (1.0 if sigma_known else s2)
        worst = int(np.argmax(stat))
        if not stat[worst] > q_obs:
            break
        used[u[worst]] = False
        outliers[u[worst]] = True
    res = obs.uv - uv
    scale = 1.0 if sigma_known else s2
    Q_cal = Q[6 * S:R, 6 * S:R] * scale                                    # deg, mm, px
    adjusted = {c: {n: float(lens[c, i]) for n, i in zip(ns, intr_cols[c][0])} for c, ns in intr.items()}
    return CalibrationAdjustment(T, delta, Q_cal, free, chi2, dof, float(s2), bool(sigma_known), res, converged,
                                 adjusted, parameters, X, outliers)


#: A parameter known worse than this (standard uncertainty) is not determined by the capture: rotation (deg),
#: camera centre (mm), focal length and principal point (fractions of the focal length and of the image
#: width), radial and tangential distortion (unitless).
DETERMINATION_LIMITS = {"rotation_deg": 1.0, "position_mm": 10.0, "focal_fraction": 0.01,
                        "principal_point_fraction": 0.01, "radial": 0.1, "tangential": 0.01}


def _limit(rig: Rig, camera: int, name: str) -> float:
    cam = rig.cameras[camera]
    if name.startswith("r") and name.endswith("_deg"):
        return DETERMINATION_LIMITS["rotation_deg"]
    if name.endswith("_mm"):
        return DETERMINATION_LIMITS["position_mm"]
    if name in ("fx", "fy"):
        return DETERMINATION_LIMITS["focal_fraction"] * getattr(cam, name)
    if name in ("cx", "cy"):
        return DETERMINATION_LIMITS["principal_point_fraction"] * cam.width
    return DETERMINATION_LIMITS["radial" if name.startswith("k") else "tangential"]


def undetermined(rig: Rig, adjustment: CalibrationAdjustment) -> list:
    """The parameters an adjustment knows worse than :data:`DETERMINATION_LIMITS`.

    Parameters
    ----------
    rig : Rig, the cameras the limits scale with (focal length, image width).
    adjustment : CalibrationAdjustment

    Returns
    -------
    list of ``(camera name, parameter, standard uncertainty, limit)``, in the parameters' units (deg, mm, px,
    unitless for distortion).
    """
    sd = adjustment.standard_uncertainty()
    out = []
    for (c, name), s in zip(adjustment.parameters, sd):
        lim = _limit(rig, c, name)
        if not s <= lim:
            out.append((rig.names[c], name, float(s), lim))
    return out


def adjust_extrinsics(rig: Rig, field: ControlField, obs: StationObservations, T_world_rig0: np.ndarray,
                      free=(), sigma_known: bool = False, max_iterations: int = 50) -> CalibrationAdjustment:
    """The station poses and the ``free`` cameras' extrinsics adjusted, the control field known, no
    snooping: :func:`adjust_calibration`'s extrinsic case (what the camera check tests).

    Parameters
    ----------
    rig, field : the rig as calibrated and the control field (world frame, mm).
    obs : StationObservations, the mean spots of each station.
    T_world_rig0 : (S, 4, 4) array, the stations' starting poses, mm (:func:`resect_stations`).
    free : indices of the cameras whose extrinsics are adjusted.
    sigma_known : bool, whether the spots' sigmas are absolute (else the variance factor is estimated).
    max_iterations : int

    Returns
    -------
    CalibrationAdjustment
    """
    return adjust_calibration(rig, field, obs, T_world_rig0, free, sigma_known=sigma_known,
                              max_iterations=max_iterations)


def recalibrated(rig: Rig, adjustment: CalibrationAdjustment, calibration_id: str, method: str, date: str) -> Rig:
    """The rig with ``adjustment``'s changes applied: a new calibration (``calibration_id``, ``date``,
    ``method``) whose parent is ``rig``'s, with the covariance of the freed cameras' extrinsics (deg, mm) and
    of the intrinsics adjusted (px; distortion unitless) recorded. The extrinsics of the rig file's earlier
    recalibrations are kept for the cameras held.

    Parameters
    ----------
    rig : Rig, as calibrated before.
    adjustment : CalibrationAdjustment
    calibration_id, method, date : str, the new calibration's identity, how it was made, and when (ISO 8601).

    Returns
    -------
    Rig
    """
    meta = {k: v for k, v in rig.metadata.items() if k not in READ_NOTES}      # notes of reading the old file
    cameras = list(rig.cameras)
    for c, values in adjustment.intrinsics.items():
        cameras[c] = camera_with_intrinsics(cameras[c], values)
    meta.update(parent_calibration_id=rig.calibration_id or None, method=method, date=date,
                extrinsic_covariance={rig.names[c]: [[float(x) for x in row] for row in adjustment.camera_covariance(c)]
                                      for c in adjustment.free})
    if adjustment.intrinsics:
        meta["intrinsic_covariance"] = {
            rig.names[c]: {"parameters": list(values),
                           "covariance": [[float(x) for x in row]
                                          for row in adjustment.parameter_covariance(c, list(values))]}
            for c, values in adjustment.intrinsics.items()}
    else:
        meta.pop("intrinsic_covariance", None)
    return Rig(cameras, adjustment.T_rig_cam(rig), rig.serial, calibration_id, meta)
