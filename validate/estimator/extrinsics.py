"""Camera extrinsics adjusted on captures of the control field: the rig's station poses and the chosen
cameras' ``T_rig_cam`` estimated together, the other cameras holding the rig frame.

The rig frame of a multi-camera rig is defined by its cameras: with every camera free, the frame has no
datum (six degrees of freedom of gauge). The cameras held at their calibrated extrinsics (at least one)
are the datum; each freed camera's change is measured against the rig frame they define.

A change of camera ``c`` is ``delta_c = (omega_c, dc_c)``: its orientation turned by the small rotation
``omega_c`` (deg, about rig axes, applied on the left: ``R_rig_cam = R(omega) R_rig_cam_stated``) and its
centre moved by ``dc_c`` (mm, rig axes: ``t_rig_cam = t_stated + dc``).

Observations are spot centres averaged over the still frames of a station (:func:`station_observations`):
each with its standard uncertainty from the frames' scatter (and the camera model's residual where the rig
file states it), so that a long still burst weighs what it is worth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..geometry.camera import project_camera_points
from ..geometry.rig import ControlField, Rig
from ..geometry.transforms import rotvec_to_matrix, skew
from .resection import resect

DEG = np.pi / 180.0


@dataclass
class StationObservations:
    """Spot centres of a capture averaged per station, camera and LED.

    station, camera, led : (m,) int indices (station order, rig camera order, control-field row);
    uv : (m, 2) px, the mean spot centre; sigma : (m,) px, its standard uncertainty; n : (m,) frames
    averaged; stations : the station names, in index order; scatter_px : (C,) the frames' pooled sample
    standard deviation per camera (n - 1 weighting; NaN where no station has two frames).
    """

    station: np.ndarray
    camera: np.ndarray
    led: np.ndarray
    uv: np.ndarray
    sigma: np.ndarray
    n: np.ndarray
    stations: list
    scatter_px: np.ndarray


def station_observations(detections: pd.DataFrame, rig: Rig, field: ControlField, stations: pd.DataFrame,
                         sigma_px: float | None = None) -> StationObservations:
    """Average the labelled spots of each station (``stations``: ``station, first_frame, last_frame``).

    The uncertainty of a mean is the camera's pooled frame scatter over sqrt(n), with the camera model's
    residual (``model_sigma_px`` of the rig file, not averaged by more frames) added in quadrature; with one
    frame per station, ``sigma_px`` (or 1 px, the variance factor then estimated) stands for the scatter.
    """
    if "led_id" not in detections:
        detections = detections.assign(led_id=np.nan)
    det = detections[detections["led_id"].notna()]
    frame = det["frame"].to_numpy()
    which = np.full(len(det), -1)
    for i, st in enumerate(stations.itertuples()):
        which[(frame >= st.first_frame) & (frame <= st.last_frame)] = i
    det = det.assign(station=which, cam=det["camera"].map({n: k for k, n in enumerate(rig.names)}),
                     led=field.indices(det["led_id"].to_numpy()))[which >= 0]
    if det.empty:                                        # nothing labelled at a station: nothing to adjust
        none = np.zeros(0, int)
        return StationObservations(none, none, none, np.zeros((0, 2)), np.zeros(0), none,
                                   list(stations["station"].astype(str)), np.full(rig.n_cameras, np.nan))
    g = det.groupby(["station", "cam", "led"], sort=True)
    mean = g[["u_px", "v_px"]].mean()
    n = g.size().to_numpy()
    var = g[["u_px", "v_px"]].var(ddof=1).to_numpy()                      # NaN for one frame
    keys = mean.index.to_frame(index=False)
    cam = keys["cam"].to_numpy()
    scatter = np.full(rig.n_cameras, np.nan)
    for c in range(rig.n_cameras):
        ok = (cam == c) & (n > 1)
        if ok.any():                                     # pooled over both axes: (n - 1) weighted
            scatter[c] = np.sqrt(np.sum((n[ok, None] - 1) * var[ok]) / (2 * np.sum(n[ok] - 1)))
    fallback = float(sigma_px) if sigma_px is not None else 1.0
    s = np.where(np.isfinite(scatter[cam]), scatter[cam], fallback) / np.sqrt(n)
    model = np.array([c.model_sigma_px or 0.0 for c in rig.cameras])[cam]
    return StationObservations(keys["station"].to_numpy(), cam, keys["led"].to_numpy(), mean.to_numpy(),
                               np.hypot(s, model), n, list(stations["station"].astype(str)), scatter)


@dataclass
class ExtrinsicAdjustment:
    """Result of :func:`adjust_extrinsics`.

    T_world_rig : (S, 4, 4) station poses; delta : (C, 6) each camera's change (deg, mm; zero where held);
    covariance : (6 k, 6 k) of the freed cameras' changes in ``free`` order (deg, mm), scaled by the
    variance factor unless the sigmas are known; free : the cameras freed; chi2, dof : the weighted
    residuals' sum of squares and redundancy; variance_factor : chi2 / dof; residuals_px : (m, 2).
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

    def camera_covariance(self, camera: int) -> np.ndarray:
        """(6, 6) covariance of one freed camera's change (deg, mm)."""
        k = list(self.free).index(camera)
        return self.covariance[6 * k:6 * k + 6, 6 * k:6 * k + 6]

    def T_rig_cam(self, rig: Rig) -> np.ndarray:
        """(C, 4, 4) the extrinsics with the changes applied."""
        return apply_changes(rig.T_rig_cam, self.delta)


def apply_changes(T_rig_cam: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """(C, 4, 4) extrinsics ``T_rig_cam`` changed by ``delta`` (C, 6): rotation (deg, rig axes, on the left)
    and camera-centre shift (mm, rig axes)."""
    T = np.array(T_rig_cam, float, copy=True)
    d = np.asarray(delta, float).reshape(-1, 6)
    T[:, :3, :3] = rotvec_to_matrix(d[:, :3] * DEG) @ T[:, :3, :3]
    T[:, :3, 3] += d[:, 3:]
    return T


def resect_stations(rig: Rig, field: ControlField, obs: StationObservations) -> np.ndarray:
    """(S, 4, 4) each station's pose resected from its mean spots with the rig as calibrated (the start of
    :func:`adjust_extrinsics`); NaN for a station with fewer than 4 spots or no solution."""
    out = np.full((len(obs.stations), 4, 4), np.nan)
    for s in range(len(obs.stations)):
        sel = obs.station == s
        if sel.sum() >= 4:
            out[s] = resect(rig, obs.camera[sel], obs.uv[sel], field.xyz[obs.led[sel]]).T_world_rig
    return out


def _project(rig: Rig, X: np.ndarray, obs: StationObservations, T_world_rig: np.ndarray, T_rig_cam: np.ndarray):
    """(m, 2) px predicted for every observation, and the Jacobians: d uv / d (station rotation rad, station
    translation mm) (m, 2, 6) and d uv / d (camera rotation deg, camera centre mm) (m, 2, 6)."""
    R_wr, t_wr = T_world_rig[obs.station, :3, :3], T_world_rig[obs.station, :3, 3]
    R_rc, t_rc = T_rig_cam[obs.camera, :3, :3], T_rig_cam[obs.camera, :3, 3]
    v = X[obs.led] - t_wr
    X_rig = np.einsum("mji,mj->mi", R_wr, v)                            # R_wr' (X - t_wr)
    u = X_rig - t_rc
    X_cam = np.einsum("mji,mj->mi", R_rc, u)                            # R_rc' (X_rig - t_rc)
    f, c, d = rig.per_camera_arrays()
    uv, J_proj = project_camera_points(X_cam, f[obs.camera], c[obs.camera], d[obs.camera], jacobian=True)
    A = np.einsum("mij,mjk->mik", J_proj, np.transpose(R_rc, (0, 2, 1)))   # d uv / d X_rig
    # a rotation rho on the left of R_wr: d X_rig = R_wr' [v]x rho; a translation: d X_rig = -R_wr' d t
    R_wr_T = np.transpose(R_wr, (0, 2, 1))
    J_station = np.concatenate([np.einsum("mij,mjk->mik", A, R_wr_T @ skew(v)),
                                -np.einsum("mij,mjk->mik", A, R_wr_T)], axis=2)
    # the camera turned by omega (deg) on the left of R_rc: d X_cam = R_rc' [u]x omega; its centre moved: -R_rc' dc
    J_camera = np.concatenate([np.einsum("mij,mjk->mik", A, skew(u)) * DEG, -A], axis=2)
    return uv, J_station, J_camera


def adjust_extrinsics(rig: Rig, field: ControlField, obs: StationObservations, T_world_rig0: np.ndarray,
                      free=(), sigma_known: bool = False, max_iterations: int = 30) -> ExtrinsicAdjustment:
    """Least-squares adjustment (Gauss-Newton) of the station poses and the ``free`` cameras' extrinsics.

    Parameters
    ----------
    rig : the rig as calibrated (the held cameras' extrinsics define the rig frame).
    field : the control field (world frame, mm), its coordinates taken as known.
    obs : the stations' mean spot centres (:func:`station_observations`).
    T_world_rig0 : (S, 4, 4) initial station poses (e.g. each station's resection).
    free : indices of the cameras whose extrinsics are estimated; at least one camera stays held.
    sigma_known : the observations' sigmas are absolute (the covariance is not scaled by the variance
        factor).

    Returns
    -------
    ExtrinsicAdjustment
    """
    free = tuple(int(c) for c in free)
    if len(set(free)) == rig.n_cameras:
        raise ValueError("at least one camera must stay held: the held cameras define the rig frame")
    S, k, m = T_world_rig0.shape[0], len(free), obs.uv.shape[0]
    slot = np.full(rig.n_cameras, -1)
    slot[list(free)] = np.arange(k)
    col_cam = slot[obs.camera]
    T = np.array(T_world_rig0, float, copy=True)
    delta = np.zeros((rig.n_cameras, 6))
    w = 1.0 / obs.sigma
    rows = np.arange(m)
    converged = False
    for _ in range(max_iterations):
        uv, Js, Jc = _project(rig, field.xyz, obs, T, apply_changes(rig.T_rig_cam, delta))
        r = ((obs.uv - uv) * w[:, None]).reshape(-1)
        J = np.zeros((m, 2, 6 * S + 6 * k))
        for j in range(6):
            J[rows, :, 6 * obs.station + j] = Js[:, :, j]
        on = col_cam >= 0
        for j in range(6):
            J[rows[on], :, 6 * S + 6 * col_cam[on] + j] = Jc[on, :, j]
        J = (J * w[:, None, None]).reshape(2 * m, -1)
        N = J.T @ J
        step = np.linalg.solve(N, J.T @ r)
        xs = step[:6 * S].reshape(S, 6)
        T[:, :3, :3] = rotvec_to_matrix(xs[:, :3]) @ T[:, :3, :3]
        T[:, :3, 3] += xs[:, 3:]
        if k:
            delta[list(free)] += step[6 * S:].reshape(k, 6)
        if np.abs(xs[:, :3]).max() < 1e-10 and np.abs(xs[:, 3:]).max() < 1e-7 and \
                (not k or np.abs(step[6 * S:]).max() < 1e-8):
            converged = True
            break
    uv, _, _ = _project(rig, field.xyz, obs, T, apply_changes(rig.T_rig_cam, delta))
    res = obs.uv - uv
    chi2 = float(np.sum((res * w[:, None]) ** 2))
    dof = 2 * m - (6 * S + 6 * k)
    s2 = chi2 / dof if dof > 0 else np.nan
    Q = np.linalg.inv(N)
    Q_cam = Q[6 * S:, 6 * S:] * (1.0 if sigma_known else s2)           # the changes' parameters: deg, mm
    return ExtrinsicAdjustment(T, delta, Q_cam, free, chi2, int(dof), float(s2), bool(sigma_known), res,
                               converged)


def recalibrated(rig: Rig, adjustment: ExtrinsicAdjustment, calibration_id: str, method: str, date: str) -> Rig:
    """The rig with ``adjustment``'s changes applied: a new calibration (``calibration_id``, ``date``,
    ``method``) whose parent is ``rig``'s, with the freed cameras' extrinsic covariance (deg, mm) recorded."""
    meta = {k: v for k, v in rig.metadata.items() if k not in ("orthonormalised", "opencv_files")}
    meta.update(parent_calibration_id=rig.calibration_id or None, method=method, date=date,
                extrinsic_covariance={rig.names[c]: [[float(x) for x in row] for row in adjustment.camera_covariance(c)]
                                      for c in adjustment.free})
    return Rig(rig.cameras, adjustment.T_rig_cam(rig), rig.serial, calibration_id, meta)
