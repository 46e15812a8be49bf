"""Rotations and rigid transforms, vectorized over leading axes (the SE(3) exponential, logarithm and
screw motions are in :mod:`.se3`).

Conventions (see ``docs/conventions.md``):

* A transform ``T_a_b`` is a 4x4 homogeneous matrix mapping coordinates in frame
  ``b`` into frame ``a``: ``X_a = R_a_b @ X_b + t_a_b``. Lengths are in mm.
* Rotation vectors are axis * angle in radians inside the code.
* Quaternions are Hamilton, scalar last ``(qx, qy, qz, qw)`` as in the TUM / evo
  trajectory formats, with ``qw >= 0``.
"""

from __future__ import annotations

import numpy as np
from ..compiled import kernel


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices of vectors.

    Parameters
    ----------
    v : (..., 3) array

    Returns
    -------
    (..., 3, 3) array ``S`` with ``S @ w == cross(v, w)``.
    """
    v = np.asarray(v, dtype=float)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1] = -v[..., 2]
    S[..., 0, 2] = v[..., 1]
    S[..., 1, 0] = v[..., 2]
    S[..., 1, 2] = -v[..., 0]
    S[..., 2, 0] = -v[..., 1]
    S[..., 2, 1] = v[..., 0]
    return S


@kernel
def rodrigues(v, R):
    """Rotation matrix of one rotation vector, in place (compiled).

    Parameters
    ----------
    v : (3,) array, rad, rotation vector (axis times angle).
    R : (3, 3) array, written: ``exp([v]x)``.
    """
    theta = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if theta < 1e-8:
        a, b = 1.0 - theta * theta / 6.0, 0.5 - theta * theta / 24.0
    else:
        a, b = np.sin(theta) / theta, (1.0 - np.cos(theta)) / (theta * theta)
    x, y, z = v[0], v[1], v[2]
    # I + a K + b K^2 with K = [v]x
    R[0, 0] = 1.0 - b * (y * y + z * z)
    R[0, 1] = -a * z + b * x * y
    R[0, 2] = a * y + b * x * z
    R[1, 0] = a * z + b * x * y
    R[1, 1] = 1.0 - b * (x * x + z * z)
    R[1, 2] = -a * x + b * y * z
    R[2, 0] = -a * y + b * x * z
    R[2, 1] = a * x + b * y * z
    R[2, 2] = 1.0 - b * (x * x + y * y)


@kernel
def _rodrigues_many(v, R):
    for n in range(v.shape[0]):
        rodrigues(v[n], R[n])


def rotvec_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrices of rotation vectors (Rodrigues' formula).

    Parameters
    ----------
    rotvec : (..., 3) array, rad, axis times angle.

    Returns
    -------
    (..., 3, 3) array, rotation matrices.
    """
    rotvec = np.asarray(rotvec, dtype=float)
    v = np.ascontiguousarray(rotvec.reshape(-1, 3))
    R = np.empty((v.shape[0], 3, 3))
    _rodrigues_many(v, R)
    return R.reshape(rotvec.shape[:-1] + (3, 3))


def matrix_to_rotvec(R: np.ndarray) -> np.ndarray:
    """Rotation vectors of rotation matrices: the inverse of :func:`rotvec_to_matrix`.

    Goes through the quaternion, which is stable for every angle up to pi.

    Parameters
    ----------
    R : (..., 3, 3) array, rotation matrices.

    Returns
    -------
    (..., 3) array, rad, axis times angle, angle in [0, pi].
    """
    q = matrix_to_quaternion(R)
    xyz, w = q[..., :3], q[..., 3]
    s = np.linalg.norm(xyz, axis=-1)
    angle = 2.0 * np.arctan2(s, w)
    small = s < 1e-12
    scale = np.where(small, 2.0 / np.where(w == 0, 1.0, w), angle / np.where(small, 1.0, s))
    return xyz * scale[..., None]


@kernel
def _quaternion(r, q):
    """Shepperd's method for one rotation ``r`` (3, 3), written into ``q`` (4,) as (x, y, z, w), w >= 0: the
    largest of 4 candidate denominators."""
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    k = 0
    best = tr
    for i in range(3):
        if r[i, i] > best:
            best, k = r[i, i], i + 1
    if k == 0:
        s = np.sqrt(1.0 + tr) * 2.0
        q[0] = (r[2, 1] - r[1, 2]) / s
        q[1] = (r[0, 2] - r[2, 0]) / s
        q[2] = (r[1, 0] - r[0, 1]) / s
        q[3] = 0.25 * s
    else:
        i = k - 1
        j, l = (i + 1) % 3, (i + 2) % 3
        s = np.sqrt(1.0 + r[i, i] - r[j, j] - r[l, l]) * 2.0
        q[i] = 0.25 * s
        q[j] = (r[j, i] + r[i, j]) / s
        q[l] = (r[l, i] + r[i, l]) / s
        q[3] = (r[l, j] - r[j, l]) / s
    sign = -1.0 if q[3] < 0 else 1.0
    norm = np.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    for a in range(4):
        q[a] *= sign / norm


@kernel
def _quaternions(m, q):
    for n in range(m.shape[0]):
        _quaternion(m[n], q[n])


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternions of rotation matrices (Shepperd's method, compiled).

    Parameters
    ----------
    R : (..., 3, 3) array, rotation matrices.

    Returns
    -------
    (..., 4) array, unit quaternions as (x, y, z, w), w >= 0.
    """
    R = np.asarray(R, dtype=float)
    m = np.ascontiguousarray(R.reshape(-1, 3, 3))
    q = np.empty((m.shape[0], 4))
    _quaternions(m, q)
    return q.reshape(R.shape[:-2] + (4,))


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of quaternions.

    Parameters
    ----------
    q : (..., 4) array, quaternions as (x, y, z, w), of any non-zero norm (normalized first).

    Returns
    -------
    (..., 3, 3) array, rotation matrices.
    """
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Homogeneous rigid transforms from rotations and translations, broadcast over their stacks.

    Parameters
    ----------
    R : (..., 3, 3) array, rotations ``R_a_b``.
    t : (..., 3) array, mm, translations ``t_a_b`` (the origin of frame b in frame a).

    Returns
    -------
    (..., 4, 4) array, ``T_a_b``.
    """
    R = np.asarray(R, dtype=float)
    t = np.asarray(t, dtype=float)
    T = np.zeros(np.broadcast_shapes(R.shape[:-2], t.shape[:-1]) + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def transform_from_rotvec(rotvec: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Homogeneous rigid transforms from rotation vectors and translations.

    Parameters
    ----------
    rotvec : (..., 3) array, rad, rotation vectors of ``R_a_b``.
    t : (..., 3) array, mm, translations ``t_a_b``.

    Returns
    -------
    (..., 4, 4) array, ``T_a_b``.
    """
    return make_transform(rotvec_to_matrix(rotvec), t)


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse rigid transforms (the rotation transposed, not a general matrix inverse).

    Parameters
    ----------
    T : (..., 4, 4) array, ``T_a_b``.

    Returns
    -------
    (..., 4, 4) array, ``T_b_a``.
    """
    T = np.asarray(T, dtype=float)
    if T.ndim == 2:                             # one transform (the per-frame case): no einsum
        out = np.zeros((4, 4))
        out[:3, :3] = T[:3, :3].T
        out[:3, 3] = -(out[:3, :3] @ T[:3, 3])
        out[3, 3] = 1.0
        return out
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    return make_transform(Rt, -np.einsum("...ij,...j->...i", Rt, t))


def transform_points(T_a_b: np.ndarray, X_b: np.ndarray) -> np.ndarray:
    """Points of frame b in frame a.

    Parameters
    ----------
    T_a_b : (4, 4) array, one rigid transform, mm.
    X_b : (N, 3) array, mm, points in frame b.

    Returns
    -------
    (N, 3) array, mm, the points in frame a.
    """
    X_b = np.asarray(X_b, dtype=float)
    return X_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def is_rotation(R: np.ndarray, tol: float = 1e-6) -> bool:
    """Whether one matrix is a rotation.

    Parameters
    ----------
    R : array, the candidate; anything but (3, 3) is no rotation.
    tol : float, tolerance of ``R'R - I`` and of the determinant's distance from +1.

    Returns
    -------
    bool, as :func:`are_rotations`.
    """
    R = np.asarray(R, dtype=float)
    return R.shape == (3, 3) and bool(are_rotations(R, tol))


def are_rotations(R: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """Which matrices of a stack are rotations.

    Parameters
    ----------
    R : (..., 3, 3) array.
    tol : float, tolerance of ``R'R - I`` (plus 1e-5 on the diagonal, numpy.isclose's rule) and of the
        determinant's distance from +1.

    Returns
    -------
    (...) bool array, True where the matrix is finite, orthonormal and of determinant +1.
    """
    R = np.asarray(R, dtype=float)
    finite = np.isfinite(R).all(axis=(-2, -1))
    R = np.where(finite[..., None, None], R, np.eye(3))
    eye = np.eye(3)
    orthonormal = (np.abs(np.swapaxes(R, -1, -2) @ R - eye) <= tol + 1e-5 * eye).all(axis=(-2, -1))
    return finite & orthonormal & (np.abs(np.linalg.det(R) - 1.0) < tol)


#: The six pose parameters in the suite's order (covariances, errors, tables): rotations about the
#: world axes in degrees, then positions in mm; and the unit of each, the one units table.
POSE_PARAMETERS = ("rx_deg", "ry_deg", "rz_deg", "x_mm", "y_mm", "z_mm")
POSE_UNITS = {p: p.rsplit("_", 1)[1] for p in POSE_PARAMETERS}


def pose_difference(T_world_est: np.ndarray, T_world_true: np.ndarray) -> np.ndarray:
    """Pose errors in the suite's six parameters (:data:`POSE_PARAMETERS`), world axes.

    The rotation error is ``log(R_est @ R_true^T)``, the left (world-frame) perturbation used for every pose
    covariance in the suite; the position error is ``t_est - t_true``.

    Parameters
    ----------
    T_world_est, T_world_true : (..., 4, 4) arrays, mm, estimated and true poses (broadcast).

    Returns
    -------
    (..., 6) array: rotation vector, deg, then position, mm.
    """
    R_est = T_world_est[..., :3, :3]
    R_true = T_world_true[..., :3, :3]
    dR = R_est @ np.swapaxes(R_true, -1, -2)
    drot = np.degrees(matrix_to_rotvec(dR))
    dpos = T_world_est[..., :3, 3] - T_world_true[..., :3, 3]
    return np.concatenate([drot, dpos], axis=-1)


def perturb_pose(T_world_rig: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """A pose moved by a left (world-frame) perturbation.

    Parameters
    ----------
    T_world_rig : (4, 4) array, mm.
    delta : (6,) array: rotation vector, rad, then translation, mm, both in world axes.

    Returns
    -------
    (4, 4) array, ``exp([delta[:3]]x) R`` with ``t + delta[3:]``.
    """
    delta = np.asarray(delta, dtype=float)
    R = rotvec_to_matrix(delta[:3]) @ T_world_rig[:3, :3]
    return make_transform(R, T_world_rig[:3, 3] + delta[3:])


def look_at_rotation(forward: np.ndarray, up_hint: np.ndarray) -> np.ndarray:
    """The rotation of a camera that looks along ``forward``.

    Camera axes follow OpenCV: x right, y down, z forward.

    Parameters
    ----------
    forward : (3,) array, the camera's z axis in the parent frame (any length).
    up_hint : (3,) array, a direction of the parent frame that should appear "up" (towards -y) in the image;
        not parallel to ``forward`` (a ValueError).

    Returns
    -------
    (3, 3) array, ``R_parent_cam`` (its columns the camera's axes in the parent frame).
    """
    z = np.asarray(forward, dtype=float)
    z = z / np.linalg.norm(z)
    x = np.cross(z, np.asarray(up_hint, dtype=float))
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at_rotation: forward and up_hint are parallel")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def mean_pose(T_world_rig: np.ndarray) -> np.ndarray:
    """The mean pose: the chordal L2 mean rotation (the sum projected on SO(3) by SVD), the mean position.

    Parameters
    ----------
    T_world_rig : (n, 4, 4) array, mm, poses.

    Returns
    -------
    (4, 4) array, mm, their mean.
    """
    M = T_world_rig[:, :3, :3].sum(axis=0)
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return make_transform(U @ D @ Vt, T_world_rig[:, :3, 3].mean(axis=0))
