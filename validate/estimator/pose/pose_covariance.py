"""The uncertainty of a rig pose from its observations: each observation's image sigma (stated noise, plus the
control points' survey uncertainty projected into the image), the pose's Fisher information and Cramér-Rao
bound, and the part of a pose's covariance that the control field alone gives.

Pose covariance convention (used everywhere in the suite): the 6-vector
``(d_theta_x, d_theta_y, d_theta_z, d_x, d_y, d_z)`` with ``R_true = exp(d_theta) R_est``
about world axes, in degrees, and ``t_true = t_est + d_t`` in mm, world frame,
where ``t`` is the rig origin in the world.
"""

from __future__ import annotations

import numpy as np

from ...geometry.rig import Rig
from .collinearity import ObservationProblem


#: Unit conversion from the internal (rad, mm) parameter order to the reported (deg, mm).
TO_REPORTED = np.array([180.0 / np.pi] * 3 + [1.0] * 3)


def observation_sigma(sigma_px, point_sigma_mm, problem: ObservationProblem, R_wr, t_wr) -> np.ndarray:
    """Each observation's image standard deviation: the image noise, with the control points' own
    uncertainty projected into the image where it is given.

    Parameters
    ----------
    sigma_px : float, (m,) array or None (1 px), the image noise, px.
    point_sigma_mm : (m,) or (m, 3) array or None, each control point's standard uncertainty, mm.
    problem : ObservationProblem, the observations.
    R_wr, t_wr : (3, 3) and (3,) arrays, mm, the rig pose (``T_world_rig``) the projection is taken at.

    Returns
    -------
    (m,) array, px.
    """
    m = problem.X.shape[0]
    if sigma_px is None or np.ndim(sigma_px) == 0:
        s = np.full(m, 1.0 if sigma_px is None else float(sigma_px))
    else:
        s = np.broadcast_to(np.asarray(sigma_px, dtype=float), (m,)).copy()
    if point_sigma_mm is not None:
        _, J, _ = problem.evaluate(R_wr, t_wr)
        A = -J[:, :, 3:]                                  # d uv / d X_world
        ps = np.broadcast_to(np.asarray(point_sigma_mm, dtype=float).reshape(m, -1), (m, 3))
        var = np.einsum("nij,nj->ni", A**2, ps**2).mean(axis=1)
        s = np.sqrt(s**2 + var)
    return s


def spot_observation_sigma(rig: Rig, camera_index, spot_sigma_px, spot_weights: bool | None = None):
    """``(sigma_px, variance_known)`` for :func:`resect` from spots that carry their fitted uncertainty.

    Parameters
    ----------
    rig : Rig; its cameras' ``model_sigma_px`` (the calibration's residual beyond spot noise), px.
    camera_index : (m,) int array, camera of each spot.
    spot_sigma_px : (m,) array or None, each spot's fitted standard uncertainty, px.
    spot_weights : None (the default): the spots' sigmas are used where the rig states every camera's
        model sigma; True: also without it, as relative weights; False: never.

    Returns
    -------
    sigma_px : (m,) array or None. With every ``model_sigma_px`` stated,
        ``sqrt(spot_sigma**2 + model_sigma**2)`` and ``variance_known`` True, so the frame's variance
        factor is tested; without, the spots' own sigmas as relative weights (``variance_known``
        False); None (unit weights) when the spots carry no usable sigma or ``spot_weights`` is False.
    variance_known : bool or None.
    """
    if spot_weights is False or spot_sigma_px is None:
        return None, None
    s = np.asarray(spot_sigma_px, dtype=float)
    if not np.all(np.isfinite(s) & (s > 0)):
        return None, None
    model = [c.model_sigma_px for c in rig.cameras]
    if all(v is not None for v in model):
        return np.hypot(s, np.asarray(model, float)[np.asarray(camera_index, int)]), True
    return (s, False) if spot_weights else (None, None)


def pose_information(rig: Rig, camera_index, points_world, T_world_rig, sigma_px) -> np.ndarray:
    """The Fisher information of the rig pose from its observations.

    For Gaussian image noise of ``sigma_px`` the inverse is the Cramér-Rao bound of any unbiased pose
    estimator from these observations.

    Parameters
    ----------
    rig : Rig
    camera_index : (m,) int array, the camera of each observation.
    points_world : (m, 3) array, mm, world frame.
    T_world_rig : (4, 4) array, mm, the pose it is taken at.
    sigma_px : float or (m,) array, px, the image noise.

    Returns
    -------
    (6, 6) array, internal units (left rotation about world axes in rad, position in mm); NaN where an
    observation is behind its camera.
    """
    problem = ObservationProblem(rig, camera_index, np.zeros((len(camera_index), 2)), points_world)
    _, J, front = problem.evaluate(T_world_rig[:3, :3], T_world_rig[:3, 3])
    J[~front] = np.nan
    w = 1.0 / np.broadcast_to(np.asarray(sigma_px, dtype=float), (J.shape[0],)) ** 2
    Jf = J.reshape(-1, 6)
    return Jf.T @ (np.repeat(w, 2)[:, None] * Jf)


def cramer_rao_std(rig: Rig, camera_index, points_world, T_world_rig, sigma_px) -> np.ndarray:
    """The Cramér-Rao standard deviations of the rig pose (:func:`pose_information` inverted).

    Parameters
    ----------
    rig, camera_index, points_world, T_world_rig, sigma_px : as :func:`pose_information`.

    Returns
    -------
    (6,) array, reported units and order: rx, ry, rz in deg about world axes, x, y, z in mm.
    """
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

    Returns
    -------
    (6, 6) array, the covariance in those units.
    """
    problem = ObservationProblem(rig, camera_index, np.zeros((len(camera_index), 2)), points_world)
    sigma = observation_sigma(0.0, point_sigma_mm, problem, T_world_rig[:3, :3], T_world_rig[:3, 3])
    cov = np.linalg.inv(pose_information(rig, camera_index, points_world, T_world_rig, sigma))
    return cov * np.outer(TO_REPORTED, TO_REPORTED)
