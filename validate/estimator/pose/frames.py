"""Resection of every frame of a labelled detection table."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ...geometry.rig import ControlField, Rig
from ...io.point_files import pose_fields, uncertainty_fields
from .resection import resect
from .pose_covariance import spot_observation_sigma


def resect_frames(rig: Rig, field: ControlField, detections: pd.DataFrame, *, sigma_px=None,
                  camera: str | None = None, prior: np.ndarray | None = None, progress=None,
                  spot_weights: bool | None = None, **resect_kwargs) -> pd.DataFrame:
    """Solve ``T_world_rig`` for each frame of labelled detections.

    Parameters
    ----------
    rig, field : the session's (nominal) geometry.
    detections : DataFrame with ``frame, time_s, camera, u_px, v_px, led_id``; rows
        without an LED id are ignored.
    sigma_px : image sigma for the weights (see :func:`rigval.estimator.pose.resection.resect`).
    spot_weights : with no ``sigma_px``, how each spot's own uncertainty ``sigma_u_px, sigma_v_px``
        (``rigval detect``) is used (:func:`rigval.estimator.pose.resection.spot_observation_sigma`). By default
        (None) only where the rig file states every camera's ``model_sigma_px``: the fit's uncertainty is
        the image noise alone, and where other errors dominate (calibration residuals; the simulator's
        spot jitter) it would over-weigh bright spots. Then the sigma is absolute and each frame's
        variance factor is tested. True: relative weights without it (covariance scaled by
        ``sigma0**2``); False: unit weights.
    camera : name of one camera for the single-camera mode, or None for the whole rig.
    prior : (4, 4) starting pose of the first frame; each next frame starts from the
        previous solution (a still rig). A frame that the warm start does not solve (the rig was
        moved to a far station) is solved again from the data alone (PnP, then consensus).
    progress : optional callable ``progress(n)`` called after each frame.

    Returns
    -------
    DataFrame, one row per frame: ``frame, time_s, x_mm .. z_mm, qx .. qw`` (as the pose
    files), ``status, iterations, sigma0, n_points`` and the standard deviations
    ``std_rx_deg .. std_z_mm`` from the pose covariance, ``n_outliers`` (observations removed by
    their test) and ``n_dropped`` (not usable: not finite, or behind their camera); per camera
    ``rms_<camera>_px``, ``n_<camera>`` (its labelled observations) and ``n_outliers_<camera>``.
    """
    det = detections.dropna(subset=["led_id"])
    if camera is not None:
        det = det[det["camera"] == camera]
    cam_idx_all = det["camera"].map({n: i for i, n in enumerate(rig.names)}).to_numpy()
    led_idx_all = field.indices(det["led_id"].to_numpy())
    uv_all = det[["u_px", "v_px"]].to_numpy(dtype=float)
    spot_sigma, known = None, None
    if sigma_px is None and {"sigma_u_px", "sigma_v_px"} <= set(det.columns):
        spot_sigma, known = spot_observation_sigma(
            rig, cam_idx_all,
            np.sqrt(0.5 * (det["sigma_u_px"].to_numpy(float) ** 2 + det["sigma_v_px"].to_numpy(float) ** 2)),
            spot_weights)
    frames = det["frame"].to_numpy()
    times = det["time_s"].to_numpy()
    bounds = np.flatnonzero(np.r_[True, frames[1:] != frames[:-1], True]) if len(frames) else np.zeros(1, int)
    out = []
    T_prev = prior
    for a, b in zip(bounds[:-1], bounds[1:]):
        ci, li = cam_idx_all[a:b], led_idx_all[a:b]
        weights = dict(sigma_px=sigma_px) if spot_sigma is None else \
            dict(sigma_px=spot_sigma[a:b], variance_known=known)
        res = resect(rig, ci, uv_all[a:b], field.xyz[li], T_prev, point_sigma_mm=None, **weights, **resect_kwargs)
        if not res.ok and T_prev is not None:
            res = resect(rig, ci, uv_all[a:b], field.xyz[li], None, point_sigma_mm=None, **weights, **resect_kwargs)
        if res.ok:
            T_prev = res.T_world_rig
        else:
            T_prev = None
        row = {"frame": int(frames[a]), "time_s": float(times[a]), **pose_fields(res.T_world_rig if res.ok else None),
               "status": res.status, "iterations": res.iterations, "sigma0": res.sigma0, "n_points": int(b - a),
               "n_outliers": res.n_outliers, "n_dropped": int(res.dropped.sum()), **uncertainty_fields(res.std)}
        row.update({f"rms_{name}_px": r for name, r in zip(rig.names, res.rms_per_camera_px)})
        out_cam = np.bincount(ci[res.outliers], minlength=rig.n_cameras) if res.outliers is not None else \
            np.zeros(rig.n_cameras, int)
        seen = np.bincount(ci, minlength=rig.n_cameras)
        row.update({f"n_{name}": int(n) for name, n in zip(rig.names, seen)})
        row.update({f"n_outliers_{name}": int(n) for name, n in zip(rig.names, out_cam)})
        out.append(row)
        if progress is not None:
            progress(1)
    return pd.DataFrame(out, columns=_columns(rig))      # no labelled spot at all: no row, the columns still there


def _columns(rig) -> list[str]:
    """The columns of :func:`resect_frames`' table, in the order its rows give them."""
    return ["frame", "time_s", *pose_fields(None), "status", "iterations", "sigma0", "n_points", "n_outliers",
            "n_dropped", *uncertainty_fields(np.full(6, np.nan)),
            *(f"{kind}_{name}{unit}" for kind, unit in (("rms", "_px"), ("n", ""), ("n_outliers", ""))
              for name in rig.names)]
