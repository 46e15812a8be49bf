"""The stations' statistics: the SMR points the rig puts at each station, their covariance and sensitivity
to the field's scale, the joint covariance with the tracker and the nest, the held-out test, and what the
station design can find of a nest calibration error."""

from __future__ import annotations


import numpy as np
import pandas as pd

from ....estimator.pose.resection import resect
from ....estimator.pose.pose_covariance import TO_REPORTED, control_field_pose_covariance
from ....geometry.transforms import skew
from ....metrology.registration import NO_LENGTH_EFFECT, lever_arm_observability


def _smr_points(T_world_rig: np.ndarray, l: np.ndarray) -> np.ndarray:
    """SMR centres (n, 3) in the world frame for rig poses (n, 4, 4)."""
    return np.einsum("nij,j->ni", T_world_rig[:, :3, :3], l) + T_world_rig[:, :3, 3]


def _station_observations(session, frame: int):
    """Camera index (m,), pixels (m, 2) and LED index (m,) of the labelled detections of one frame."""
    det = session.detections
    rows = det[(det["frame"] == frame) & det["led_id"].notna()]
    cam = rows["camera"].map({n: i for i, n in enumerate(session.rig.names)}).to_numpy()
    return cam, rows[["u_px", "v_px"]].to_numpy(float), session.control_field.indices(rows["led_id"].to_numpy())


def _station_covariance(session, obs, T_frames, T_mean, l) -> np.ndarray:
    """Covariance (3, 3) mm^2 of a station's mean SMR position in the world frame: the frames' scatter
    over n, plus the control-field survey's part, which the same LEDs in every frame do not average."""
    P = _smr_points(T_frames, l)
    C = np.cov(P.T, ddof=1) / P.shape[0]
    cam, _, idx = obs
    C_pose = control_field_pose_covariance(session.rig, cam, session.control_field.xyz[idx],
                                           session.control_field.sigma[idx], T_mean)
    J = np.hstack([-skew(T_mean[:3, :3] @ l) / TO_REPORTED[:3], np.eye(3)])   # d p / d (rotation deg, t mm)
    return C + J @ C_pose @ J.T


SCALE_STEP = 1e-4          # field scale step for the sensitivity of the rig's SMR positions (100 ppm)


def _scale_sensitivity(session, obs, T_mean, l) -> np.ndarray:
    """d p / d s (3,) mm per unit scale: how the station's SMR position, as the rig resects it, moves when
    the control field is scaled by (1 + s) about its centroid (a rigid rig in a scaled room does not
    simply scale, so this is computed, not assumed to be s p)."""
    cam, uv, idx = obs
    X = session.control_field.xyz
    c = X.mean(axis=0)
    moved = []
    for step in (-SCALE_STEP, SCALE_STEP):
        Xs = c + (X[idx] - c) * (1.0 + step)
        res = resect(session.rig, cam, uv, Xs, T_mean)
        moved.append(_smr_points(res.T_world_rig[None], l)[0])
    return (moved[1] - moved[0]) / (2 * SCALE_STEP)


def _joint_covariance(C_points, R_smr, C_lever) -> np.ndarray:
    """(3m, 3m) covariance of m stations' residuals: each station's own (``C_points``, (m, 3, 3), each with its
    share of the stated nest calibration) and the nest calibration's error common to all (``R_smr`` (m, 3, 3)
    the SMR's rotation into the tracker frame per station, ``C_lever`` (3, 3)), which correlates them."""
    A = np.concatenate(list(R_smr), axis=0)                      # (3m, 3)
    C = A @ C_lever @ A.T
    for i in range(len(C_points)):                # the diagonal blocks hold the nest term already
        C[3 * i:3 * i + 3, 3 * i:3 * i + 3] = C_points[i]
    return C


def _held_out_chi2(r, C_points, C_prediction, R_smr, C_lever) -> float:
    """The held-out stations' residuals ``r`` (m, 3) tested jointly: chi-square with the full covariance,
    the stations' (:func:`_joint_covariance`) plus the registration's prediction (``C_prediction``, (3m, 3m))."""
    v = r.reshape(-1)
    return float(v @ np.linalg.solve(_joint_covariance(C_points, R_smr, C_lever) + C_prediction, v))


def _nest_observability(reg, T_mean, C_q, n_st, alpha, fit, dp_ds) -> tuple[pd.DataFrame, list[str]]:
    """What the station design lets the registration's test on its fitting stations ``fit`` find of an error
    in the stated SMR nest calibration, per principal direction (rig axes), and what an error it misses does
    to the lengths (the held-out test adds to it: these bounds are the conservative side)."""
    pairs = np.array([(i, i + 1) for i in range(0, n_st - 1, 2)])
    obs = lever_arm_observability(reg, T_mean, C_q, pairs, alpha, tested=fit, scale_sensitivity=dp_ds)
    missed = obs.undetected_length_error_mm()
    table = pd.DataFrame({"direction_rig": [f"[{d[0]:+.2f}, {d[1]:+.2f}, {d[2]:+.2f}]" for d in obs.directions_rig],
                          "detectable_mm": obs.detectable_mm, "length_mm_per_mm": obs.length_effect_mm_per_mm,
                          "largest_undetected_length_error_mm": missed})
    notes = []
    for row in table.itertuples():
        if not np.isfinite(row.detectable_mm):
            notes.append(f"An error of the SMR nest calibration along {row.direction_rig} (rig axes) cannot be tested "
                         "by this station design: " + ("it moves no test length (a shift common to every station)."
                                                       if row.length_mm_per_mm < NO_LENGTH_EFFECT else
                                                       f"it moves a test length by up to {row.length_mm_per_mm:.2g} mm "
                                                       "per mm; add stations turned about another axis."))
        else:
            notes.append(f"An error of the SMR nest calibration along {row.direction_rig} (rig axes) below "
                         f"{row.detectable_mm:.2g} mm may pass the registration's test on its fitting stations "
                         f"(found with {obs.power:.0%} "
                         f"probability at alpha = {obs.alpha:g}); it would move a test length by at most "
                         f"{row.largest_undetected_length_error_mm:.2g} mm.")
    return table, notes
