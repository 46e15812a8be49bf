import cv2
import numpy as np
import pytest

from rigval.geometry import Camera
from rigval.geometry.camera import pad_distortion

FORMS = {
    4: [-0.21, 0.08, 0.0011, -0.0007],
    5: [-0.21, 0.08, 0.0011, -0.0007, -0.012],
    8: [0.31, -0.12, 0.0011, -0.0007, 0.02, 0.52, -0.09, 0.03],
}


def image_grid(cam, n=25):
    u, v = np.meshgrid(np.linspace(-0.5, cam.width - 0.5, n), np.linspace(-0.5, cam.height - 0.5, n))
    return np.stack([u.ravel(), v.ravel()], 1)       # includes the four corners


@pytest.mark.parametrize("n", sorted(FORMS))
def test_projection_matches_opencv_over_whole_image(n):
    cam = Camera("c", 2448, 2048, 2000.0, 2003.0, 1226.6, 1021.2, FORMS[n])
    xy = cam.undistort_points(image_grid(cam))
    rng = np.random.default_rng(n)
    X = np.c_[xy, np.ones(len(xy))] * rng.uniform(500, 9000, (len(xy), 1))
    ours = cam.project(X)
    ref, _ = cv2.projectPoints(X, np.zeros(3), np.zeros(3), cam.K, np.array(FORMS[n]))
    assert np.abs(ours - ref[:, 0]).max() < 1e-6


@pytest.mark.parametrize("n", sorted(FORMS))
def test_projection_jacobian_matches_finite_differences(n):
    cam = Camera("c", 2448, 2048, 2000.0, 2003.0, 1226.6, 1021.2, FORMS[n])
    xy = cam.undistort_points(image_grid(cam, 9))
    X = np.c_[xy, np.ones(len(xy))] * 3000.0
    _, J = cam.project(X, jacobian=True)
    h = 1e-3
    Jn = np.stack([(cam.project(X + h * e) - cam.project(X - h * e)) / (2 * h) for e in np.eye(3)], -1)
    assert np.abs(J - Jn).max() < 1e-6 * np.abs(J).max()


@pytest.mark.parametrize("n", sorted(FORMS))
def test_undistortion_round_trips(n):
    cam = Camera("c", 2448, 2048, 2000.0, 2003.0, 1226.6, 1021.2, FORMS[n])
    uv = image_grid(cam)
    xy = cam.undistort_points(uv)
    back = cam.project(np.c_[xy, np.ones(len(xy))])
    assert np.abs(back - uv).max() < 1e-9
    # and agrees with OpenCV's own (iterative, less exact) undistortion to its accuracy
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    ref = cv2.undistortPoints(uv.reshape(-1, 1, 2), cam.K, np.array(FORMS[n]), criteria=crit)
    assert np.abs(ref[:, 0] - xy).max() < 1e-6


def test_points_behind_camera_give_nan():
    cam = Camera("c", 100, 100, 100.0, 100.0, 50.0, 50.0)
    uv = cam.project(np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]))
    assert np.isnan(uv[0]).all() and np.isfinite(uv[1]).all()


@pytest.mark.parametrize("bad", [[0.1, 0.2], [0.0] * 12, [0.1, np.nan, 0, 0]])
def test_unsupported_distortion_is_refused(bad):
    with pytest.raises(ValueError, match="distortion|finite"):
        pad_distortion(bad)
