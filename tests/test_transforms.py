"""SO(3)/SE(3) helpers against scipy.spatial.transform and closed forms, including angles near pi."""

import numpy as np
import pytest
from scipy.linalg import expm, logm
from scipy.spatial.transform import Rotation

from rigval.geometry.se3 import se3_exp, se3_log
from rigval.geometry.transforms import (invert_transform, make_transform, matrix_to_quaternion, matrix_to_rotvec,
                                        mean_pose, pose_difference, quaternion_to_matrix, rotvec_to_matrix, skew,
                                        transform_points)


def _rotvecs(rng, n):
    """Random axes at angles spread over [0, pi], with exact 0, tiny, near-pi and pi among them."""
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.r_[0.0, 1e-12, 1e-7, np.pi - 1e-9, np.pi - 1e-6, np.pi, rng.uniform(0, np.pi, n - 6)]
    return axes * angles[:, None]


def test_rotation_vectors_and_matrices_match_scipy():
    v = _rotvecs(np.random.default_rng(1), 400)
    R = rotvec_to_matrix(v)
    np.testing.assert_allclose(R, Rotation.from_rotvec(v).as_matrix(), atol=1e-14)
    back = matrix_to_rotvec(R)
    ref = Rotation.from_matrix(R).as_rotvec()
    # at pi, v and -v are the same rotation: compare the rotations, and the vectors where unambiguous
    np.testing.assert_allclose(rotvec_to_matrix(back), R, atol=1e-12)
    far = np.linalg.norm(v, axis=1) < np.pi - 1e-5
    np.testing.assert_allclose(back[far], ref[far], atol=1e-10)
    np.testing.assert_allclose(np.linalg.norm(back, axis=1), np.linalg.norm(v, axis=1), atol=1e-7)


def test_quaternions_match_scipy_with_w_non_negative():
    R = Rotation.random(500, random_state=2)
    q = matrix_to_quaternion(R.as_matrix())
    ref = R.as_quat()                                     # (x, y, z, w), scipy's order too
    ref *= np.where(ref[:, 3:] < 0, -1.0, 1.0)
    np.testing.assert_allclose(q, ref, atol=1e-12)
    assert (q[:, 3] >= 0).all()
    np.testing.assert_allclose(quaternion_to_matrix(q), R.as_matrix(), atol=1e-12)


def test_skew_is_the_cross_product():
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(2, 3))
    np.testing.assert_allclose(skew(a) @ b, np.cross(a, b), atol=1e-15)


def test_transforms_compose_invert_and_map_points():
    rng = np.random.default_rng(4)
    T = make_transform(Rotation.random(random_state=5).as_matrix(), rng.normal(size=3) * 1000)
    X = rng.normal(size=(20, 3)) * 500
    np.testing.assert_allclose(invert_transform(T) @ T, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(transform_points(T, X), X @ T[:3, :3].T + T[:3, 3], atol=1e-9)


def test_pose_difference_is_the_left_perturbation_in_world_axes():
    rng = np.random.default_rng(6)
    T_true = make_transform(Rotation.random(random_state=7).as_matrix(), rng.normal(size=3))
    d = np.r_[np.radians([0.3, -0.2, 0.5]), [1.0, -2.0, 3.0]]
    T_est = make_transform(Rotation.from_rotvec(d[:3]).as_matrix() @ T_true[:3, :3], T_true[:3, 3] + d[3:])
    np.testing.assert_allclose(pose_difference(T_est, T_true), np.r_[np.degrees(d[:3]), d[3:]], atol=1e-10)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 0.5, 3.0, np.pi - 1e-4])
def test_se3_exp_and_log_match_the_matrix_exponential(angle):
    rng = np.random.default_rng(8)
    axis = rng.normal(size=3)
    twist = np.r_[axis / np.linalg.norm(axis) * angle, rng.normal(size=3) * 100]
    xi = np.zeros((4, 4))
    xi[:3, :3], xi[:3, 3] = skew(twist[:3]), twist[3:]
    np.testing.assert_allclose(se3_exp(twist), expm(xi), atol=1e-9)
    np.testing.assert_allclose(se3_log(se3_exp(twist)), twist, atol=1e-7)
    if 0 < angle < 3.0:
        L = logm(se3_exp(twist)).real
        np.testing.assert_allclose(se3_log(se3_exp(twist))[3:], L[:3, 3], atol=1e-7)


@pytest.mark.parametrize("s", [0.0, 0.5, 1.0, 2.5, -1.0])
def test_screw_extrapolation_is_the_matrix_exponential_of_the_scaled_logarithm(s):
    """``screw_extrapolation(T0, T1, s) = expm(s logm(T1 T0^-1)) T1``, with SciPy's expm and logm, for
    increments from a frame's worth (0.01 rad) to a large one (2 rad)."""
    from rigval.geometry.se3 import screw_extrapolation
    rng = np.random.default_rng(3)
    for angle in (1e-9, 0.01, 0.3, 2.0):
        T0 = make_transform(Rotation.random(random_state=int(angle * 100) + 1).as_matrix(), rng.normal(size=3) * 500)
        axis = rng.normal(size=3)
        D = make_transform(Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix(), rng.normal(size=3) * 50)
        T1 = D @ T0
        want = expm(s * logm(T1 @ np.linalg.inv(T0)).real) @ T1
        np.testing.assert_allclose(screw_extrapolation(T0, T1, s), want, atol=1e-8, err_msg=str(angle))


def test_mean_pose_matches_scipy_mean_rotation_for_a_tight_cloud():
    rng = np.random.default_rng(9)
    base = Rotation.random(random_state=10)
    Rs = Rotation.from_rotvec(rng.normal(0, 0.01, (200, 3))) * base
    T = np.stack([make_transform(r, rng.normal(size=3)) for r in Rs.as_matrix()])
    m = mean_pose(T)
    # scipy's mean is the chordal L2 mean too (the quaternion eigenvector): the two agree closely
    np.testing.assert_allclose(m[:3, :3], Rs.mean().as_matrix(), atol=1e-9)
    np.testing.assert_allclose(m[:3, 3], T[:, :3, 3].mean(axis=0), atol=1e-12)
