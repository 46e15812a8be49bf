"""The equidistant (fisheye) lens against OpenCV's own cv2.fisheye, over the whole field of view."""

import cv2
import numpy as np
import pytest

from rigval.geometry.camera import Camera, pad_distortion
from rigval.geometry.rig import Rig
from rigval.io.rig_file import read_rig, write_rig

# Kalibr's own sample camchain (ethz-asl/kalibr, working_directory/camchain-camera.yaml; BSD-3-Clause)
KALIBR_EQUI = np.array([-0.005908650672531068, 0.01587953759563821, -0.024196671184075886, 0.015501252412920248])


def fisheye(d=KALIBR_EQUI, f=(277.95596230891084, 278.4167467580337), c=(315.5269754313737, 244.46893770533453)):
    return Camera("cam0", 640, 480, *f, *c, np.asarray(d), lens_model="equidistant")


def directions(n, max_deg, seed=3):
    rng = np.random.default_rng(seed)
    th = np.radians(rng.uniform(0.0, max_deg, n))
    ph = rng.uniform(0.0, 2 * np.pi, n)
    return np.column_stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)]) * rng.uniform(50, 8000, (n, 1))


@pytest.mark.parametrize("d", [KALIBR_EQUI, np.zeros(4), np.array([0.08, -0.02, 0.004, -0.0003])])
def test_projection_is_opencvs_to_1e9_px_up_to_85_degrees(d):
    cam = fisheye(d)
    X = np.r_[directions(3000, 85.0), [[0.0, 0.0, 1000.0], [1e-9, -1e-9, 1.0]]]
    uv = cam.project(X)
    ref, _ = cv2.fisheye.projectPoints(X.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K, d.astype(float))
    assert np.abs(uv - ref.reshape(-1, 2)).max() < 1e-9


def test_jacobian_matches_central_differences():
    cam = fisheye()
    X = directions(500, 80.0)
    _, J = cam.project(X, jacobian=True)
    h = 1e-3
    Jn = np.stack([(cam.project(X + h * e) - cam.project(X - h * e)) / (2 * h) for e in np.eye(3)], axis=2)
    assert np.abs(J - Jn).max() < 1e-6 * np.abs(J).max()


def test_undistortion_inverts_opencvs_projection_and_agrees_with_opencvs_undistortion_in_the_image():
    cam = fisheye()
    X = directions(4000, 85.0)
    ref, _ = cv2.fisheye.projectPoints(X.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K, KALIBR_EQUI)
    ref = ref.reshape(-1, 2)
    xy = cam.undistort_points(ref)
    assert np.abs((xy - X[:, :2] / X[:, 2:]) * cam.fx).max() < 1e-9          # px at the focal length
    inside = cam.in_image(ref)
    assert inside.sum() > 1000
    theirs = cv2.fisheye.undistortPoints(ref[inside].reshape(-1, 1, 2), cam.K, KALIBR_EQUI,
                                         criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15))
    assert np.abs((theirs.reshape(-1, 2) - xy[inside]) * cam.fx).max() < 1e-9


def test_lens_vectors_and_their_refusals():
    assert pad_distortion(KALIBR_EQUI, "equidistant")[8] == 1.0 and pad_distortion([0.1, 0, 0, 0])[8] == 0.0
    with pytest.raises(ValueError, match="k1, k2, k3, k4"):
        Camera("c", 640, 480, 300, 300, 320, 240, np.zeros(5), lens_model="equidistant")
    with pytest.raises(ValueError, match="not known"):
        Camera("c", 640, 480, 300, 300, 320, 240, np.zeros(4), lens_model="omni")
    with pytest.raises(ValueError, match="fisheye"):
        fisheye().dist8


def test_a_fisheye_rig_file_round_trips_as_version_2(tmp_path):
    rig = Rig((fisheye(), Camera("cam1", 640, 480, 400, 401, 320, 240, np.array([-0.1, 0.01, 0.0, 0.0]))),
              np.stack([np.eye(4), np.eye(4)]), serial="F1")
    write_rig(tmp_path / "rig.yaml", rig)
    text = (tmp_path / "rig.yaml").read_text()
    assert "format_version: 2" in text and "lens_model: equidistant" in text
    back = read_rig(tmp_path / "rig.yaml")
    assert [c.lens_model for c in back.cameras] == ["equidistant", "radtan"]
    assert np.array_equal(back.cameras[0].distortion, KALIBR_EQUI)
