"""Reference motions fitted to the rig's own poses, for dynamic tests without a 6-DOF reference.

A rotary table turns the rig about one fixed axis; a linear rail carries it along a
straight line at a fixed orientation. Fitting that model to the tracked poses leaves,
per frame, the part of the motion the mechanism cannot make: the rig's measurement
error plus the mechanism's own wobble. These residuals come from a model fitted to the
same poses, so they flatter the rig a little (the fit absorbs what looks like the model);
reports say so.
"""

from __future__ import annotations

import numpy as np

from ..geometry.transforms import make_transform, matrix_to_rotvec, mean_pose, rotvec_to_matrix


def fit_rotary_table(T_world_rig: np.ndarray, encoder_deg: np.ndarray | None = None):
    """Fit ``T_i = Rot(n, theta_i) about point p, applied to T_0``: the poses of a rig on a rotary table.

    Without an encoder each frame's table angle ``theta_i`` is fitted too, so the rotation
    about the axis is absorbed; with the table's encoder angles (deg, at the rig's frame
    times) ``theta_i`` is the encoder's, and that rotation is checked as well.

    Parameters
    ----------
    T_world_rig : (n, 4, 4) array, mm, the measured poses.
    encoder_deg : (n,) array, optional, deg, the table's angle at each pose.

    Returns
    -------
    model : (n, 4, 4) array, mm, the fitted poses.
    info : dict, ``axis`` (3,) the unit axis in the world frame, ``axis_point_mm`` (3,) a point on it (the
        one of least norm), ``angle_range_deg`` the range of the table's angle.
    """
    R = T_world_rig[:, :3, :3]
    t = T_world_rig[:, :3, 3]
    rel = matrix_to_rotvec(R @ R[0].T)                            # rotations since the first frame
    n = np.linalg.svd(rel, full_matrices=False)[2][0]             # the dominant rotation direction
    if n @ rel[np.argmax(np.linalg.norm(rel, axis=1))] < 0:
        n = -n
    theta = rel @ n
    if encoder_deg is not None:
        enc = np.radians(np.asarray(encoder_deg, float))
        sign = 1.0 if np.dot(theta - theta.mean(), enc - enc.mean()) >= 0 else -1.0
        theta = sign * (enc - enc[0])              # the encoder's angle, counted from the first frame
    Rn = rotvec_to_matrix(theta[:, None] * n)
    R0 = mean_pose(make_transform(np.swapaxes(Rn, 1, 2) @ R, t))[:3, :3]
    # t_i = (I - Rn_i) p + Rn_i t0: linear in (p, t0); p along n is not determined (min-norm)
    A = np.concatenate([np.eye(3)[None] - Rn, Rn], axis=2).reshape(-1, 6)
    x = np.linalg.lstsq(A, t.reshape(-1), rcond=None)[0]
    p, t0 = x[:3], x[3:]
    model = make_transform(Rn @ R0, np.einsum("nij,j->ni", np.eye(3)[None] - Rn, p) + np.einsum("nij,j->ni", Rn, t0))
    return model, {"axis": n.tolist(), "axis_point_mm": p.tolist(), "angle_range_deg": float(np.degrees(np.ptp(theta)))}


def fit_linear_rail(T_world_rig: np.ndarray):
    """Fit a straight line for the positions and one orientation: the poses of a rig on a linear rail.

    Parameters
    ----------
    T_world_rig : (n, 4, 4) array, mm, the measured poses.

    Returns
    -------
    model : (n, 4, 4) array, mm, the fitted poses: each position projected on the line, the mean orientation.
    info : dict, ``direction`` (3,) the line's unit direction in the world frame, ``travel_mm`` the range
        along it.
    """
    t = T_world_rig[:, :3, 3]
    c = t.mean(axis=0)
    d = np.linalg.svd(t - c, full_matrices=False)[2][0]
    s = (t - c) @ d
    R0 = mean_pose(T_world_rig)[:3, :3]
    model = make_transform(np.broadcast_to(R0, (len(t), 3, 3)), c + s[:, None] * d)
    return model, {"direction": d.tolist(), "travel_mm": float(np.ptp(s))}


FITS = {"rotary_table": fit_rotary_table, "linear_rail": fit_linear_rail}
