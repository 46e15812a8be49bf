"""A start for the resection from the data alone: generalized absolute pose inside a consensus loop.

A rig of several cameras is a *generalized* camera: its viewing rays do not pass through one
centre. :func:`generalized_pose_linear` solves ``T_world_rig`` linearly from six or more rays of
any cameras (a direct linear transform on the ray constraints, see below); a sample from one
camera alone is solved by OpenCV's SQPnP instead, for one centre leaves the linear system a
second, spurious solution. :func:`consensus_pose` draws such samples (RANSAC, seeded, so the
same inputs give the same answer), scores each pose by its reprojection errors over all
observations and refines the best on its inliers.

Ray constraint: a world point ``X`` seen along the ray ``c + lambda d`` (camera centre ``c``
and direction ``d`` in the rig frame) satisfies ``d x (R X + t - c) = 0`` with
``T_rig_world = [R | t]``: two independent linear equations in the 12 entries of ``R, t``.
"""

from __future__ import annotations

import cv2
import numpy as np

from ...geometry.rig import Rig
from ...geometry.transforms import invert_transform, make_transform, skew

#: Observations per sample of the linear generalized solver (12 unknowns, 2 equations each).
SAMPLE_SIZE = 6


def rig_rays(rig: Rig, camera_index, uv) -> tuple[np.ndarray, np.ndarray]:
    """Viewing rays of image points in the rig frame.

    Parameters
    ----------
    camera_index : (m,) int; uv : (m, 2) distorted pixel coordinates, px.

    Returns
    -------
    centres : (m, 3) camera centre of each ray, rig frame, mm.
    directions : (m, 3) unit ray directions, rig frame.
    """
    idx = np.asarray(camera_index, dtype=int)
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    directions = np.empty((idx.size, 3))
    for k in np.unique(idx):
        sel = idx == k
        directions[sel] = camera_rays(rig.cameras[k], uv[sel]) @ rig.T_rig_cam[k, :3, :3].T
    return rig.T_rig_cam[idx, :3, 3], directions


def camera_rays(camera, uv) -> np.ndarray:
    """Unit viewing rays of measured pixels.

    Parameters
    ----------
    camera : Camera
    uv : (m, 2) array, px, distorted (as measured) image coordinates of ``camera``.

    Returns
    -------
    (m, 3) array, unit rays, camera frame.
    """
    xy = camera.undistort_points(np.asarray(uv, float).reshape(-1, 2))
    b = np.column_stack([xy, np.ones(len(xy))])
    return b / np.linalg.norm(b, axis=1, keepdims=True)


def generalized_pose_linear(centres, directions, points_world) -> np.ndarray | None:
    """``T_world_rig`` (4, 4) from m >= 6 rays of two or more camera centres, or None if degenerate.

    Parameters
    ----------
    centres, directions : (m, 3) rays in the rig frame (see :func:`rig_rays`).
    points_world : (m, 3) mm.

    Returns
    -------
    (4, 4) array, mm, ``T_world_rig``; None where the rays do not determine it.

    Unknowns ``(vec R, t, s)`` of ``d x (R X' + t - s c') = 0`` with the points and centres
    normalized (centroid, mean distance); the null vector of the (3m, 13) system gives ``R`` up
    to scale (made a rotation by SVD), then ``t`` is re-solved by least squares with ``R`` fixed.
    """
    X = np.asarray(points_world, dtype=float)
    mu = X.mean(axis=0)
    scale = np.mean(np.linalg.norm(X - mu, axis=1))
    if not scale > 0:
        return None
    Xn, cn = (X - mu) / scale, np.asarray(centres, dtype=float) / scale
    D = skew(np.asarray(directions, dtype=float))                      # (m, 3, 3)
    m = X.shape[0]
    A = np.empty((m, 3, 13))
    A[:, :, :9] = np.einsum("nij,nk->nijk", D, Xn).reshape(m, 3, 9)    # d x (R X'), R row-major
    A[:, :, 9:12] = D
    A[:, :, 12] = -np.einsum("nij,nj->ni", D, cn)
    _, sv, Vt = np.linalg.svd(A.reshape(-1, 13), full_matrices=False)
    if sv[-2] <= 1e-9 * sv[0]:
        return None
    M = Vt[-1, :9].reshape(3, 3)
    U, S, Wt = np.linalg.svd(M)
    if not S[0] > 0:
        return None
    R = U @ Wt
    if np.linalg.det(R) < 0:                  # the null vector's sign is arbitrary
        R = -R
        if np.linalg.det(R) < 0:
            return None
    # t given R: d x (R X + t - c) = 0, least squares (3m, 3)
    rhs = np.einsum("nij,nj->ni", D, np.asarray(centres, float) - X @ R.T).reshape(-1)
    t, *_ = np.linalg.lstsq(D.reshape(-1, 3), rhs, rcond=None)
    return invert_transform(make_transform(R, t))


def single_camera_pose(rig: Rig, camera: int, uv, points_world) -> np.ndarray | None:
    """The rig pose from one camera's points (OpenCV's SQPnP), through that camera's extrinsics.

    Parameters
    ----------
    rig : Rig
    camera : int, index of the camera in ``rig``.
    uv : (m, 2) array, px, distorted image coordinates, m >= 4.
    points_world : (m, 3) array, mm, world frame.

    Returns
    -------
    (4, 4) array, mm, ``T_world_rig``; None where OpenCV finds no pose.
    """
    cam = rig.cameras[camera]
    uv = np.asarray(uv, float).reshape(-1, 1, 2)
    if cam.lens_model == "radtan":
        K, D = cam.K, cam.dist8
    else:                                     # OpenCV's PnP knows OpenCV's pinhole lens only: ideal rays
        uv, K, D = cam.undistort_points(uv.reshape(-1, 2)).reshape(-1, 1, 2), np.eye(3), None
    try:
        ok, rvec, tvec = cv2.solvePnP(np.asarray(points_world, float).reshape(-1, 1, 3), uv, K, D,
                                      flags=cv2.SOLVEPNP_SQPNP)
    except cv2.error:                         # degenerate sample (e.g. coincident points)
        return None
    if not ok or not np.all(np.isfinite(tvec)):
        return None
    return invert_transform(rig.T_rig_cam[camera] @ make_transform(cv2.Rodrigues(rvec)[0], tvec.ravel()))


def reprojection_errors(rig: Rig, camera_index, uv, points_world, T_world_rig) -> np.ndarray:
    """The reprojection error of each observation at a rig pose.

    Parameters
    ----------
    rig : Rig
    camera_index : (m,) int array, the camera of each observation.
    uv : (m, 2) array, px, measured (distorted) image coordinates.
    points_world : (m, 3) array, mm, world frame.
    T_world_rig : (4, 4) array, mm.

    Returns
    -------
    (m,) array, px, the length of each reprojection error; inf behind its camera or where not finite.
    """
    idx = np.asarray(camera_index, dtype=int)
    T_cam_world = rig.T_cam_rig @ invert_transform(T_world_rig)             # (C, 4, 4), once per pose
    X_cam = np.einsum("nij,nj->ni", T_cam_world[idx, :3, :3], np.asarray(points_world, float)) \
        + T_cam_world[idx, :3, 3]
    err = np.full(idx.size, np.inf)
    front = X_cam[:, 2] > 0
    for k in np.unique(idx[front]):
        sel = front & (idx == k)
        err[sel] = np.linalg.norm(rig.cameras[k].project(X_cam[sel]) - np.asarray(uv, float)[sel], axis=1)
    err[~np.isfinite(err)] = np.inf
    return err


def consensus_pose(rig: Rig, camera_index, uv, points_world, *, threshold_px: float = 20.0,
                   confidence: float = 0.999, max_trials: int = 1000, seed: int = 0, refine=None):
    """Robust start from labelled observations: RANSAC over generalized-pose samples.

    Parameters
    ----------
    camera_index : (m,) int; uv : (m, 2) px; points_world : (m, 3) mm (finite).
    threshold_px : reprojection error below which an observation supports a pose.
    confidence : probability of drawing at least one clean sample; sets the number of trials
        adaptively from the best inlier ratio so far (at most ``max_trials``).
    seed : the sampler's seed (the result is a function of the inputs and the seed).
    refine : optional ``refine(T_world_rig, inliers) -> T_world_rig or None``, applied to each new
        best pose (local optimization: a six-point pose is a few px off at 1 px image noise, so
        its support is counted again after a least-squares fit on its inliers).

    Returns
    -------
    (T_world_rig (4, 4) or None, inliers (m,) bool)
    """
    idx = np.asarray(camera_index, dtype=int)
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    X = np.asarray(points_world, dtype=float).reshape(-1, 3)
    m = idx.size
    best, best_in = None, np.zeros(m, bool)
    if m < 4:
        return best, best_in
    centres, directions = rig_rays(rig, idx, uv)
    rng = np.random.default_rng(seed)
    size = min(SAMPLE_SIZE, m)
    needed, trial = max_trials, 0
    while trial < min(needed, max_trials):
        trial += 1
        s = rng.choice(m, size, replace=False)
        if not np.all(np.isfinite(directions[s])):          # a spot beyond its lens's range has no ray
            continue
        cams = np.unique(idx[s])
        if cams.size >= 2 and size >= SAMPLE_SIZE:
            T = generalized_pose_linear(centres[s], directions[s], X[s])
        else:
            T = single_camera_pose(rig, int(cams[0]), uv[s], X[s]) if cams.size == 1 else None
        if T is None or not np.all(np.isfinite(T)):
            continue
        inliers = reprojection_errors(rig, idx, uv, X, T) < threshold_px
        if inliers.sum() > best_in.sum() and refine is not None and inliers.sum() >= 4:
            T_ref = refine(T, inliers)
            if T_ref is not None and np.all(np.isfinite(T_ref)):
                in_ref = reprojection_errors(rig, idx, uv, X, T_ref) < threshold_px
                if in_ref.sum() >= inliers.sum():
                    T, inliers = T_ref, in_ref
        if inliers.sum() > best_in.sum():
            best, best_in = T, inliers
            w = inliers.mean()
            needed = int(np.ceil(np.log(1 - confidence) / np.log(max(1e-12, 1 - w**size)))) if w < 1 else 1
    return best, best_in
