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


def test_a_rig_of_both_lens_models_gives_each_observation_its_cameras_projection_in_the_resection_and_tracking():
    """The resection's collinearity rows and the tracker's predicted image run one pass per lens model: on a
    rig of a fisheye, a radial-tangential and a plain pinhole camera with observations in random order, each
    residual is that of OpenCV's projection for its own camera (cv2.fisheye or cv2.projectPoints), and each
    Jacobian that of central differences."""
    from rigval.estimator.pose.collinearity import ObservationProblem
    from rigval.estimator.tracking.correspondence import predicted_image
    from rigval.geometry.transforms import rotvec_to_matrix, transform_from_rotvec
    rng = np.random.default_rng(11)
    cams = [fisheye(), Camera("cam1", 1280, 1024, 900.0, 901.0, 640.0, 512.0, np.array([-0.12, 0.06, 1e-3, -2e-3,
                                                                                       0.01])),
            Camera("cam2", 800, 600, 700.0, 700.0, 400.0, 300.0, np.zeros(5))]
    T_rig_cam = np.stack([transform_from_rotvec(rng.normal(0, 1, 3), rng.normal(0, 80, 3)) for _ in cams])
    rig = Rig(cams, T_rig_cam)
    idx = rng.permutation(np.repeat([0, 1, 2], 40))
    X_cam = np.column_stack([rng.uniform(-0.6, 0.6, (idx.size, 2)), np.ones(idx.size)]) * rng.uniform(300, 4000,
                                                                                                     (idx.size, 1))
    T_world_rig = transform_from_rotvec([0.2, -0.1, 0.3], [100.0, -50.0, 20.0])
    T_world_cam = T_world_rig @ T_rig_cam[idx]
    X = np.einsum("nij,nj->ni", T_world_cam[:, :3, :3], X_cam) + T_world_cam[:, :3, 3]
    uv = rng.uniform(0, 600, (idx.size, 2))
    problem = ObservationProblem(rig, idx, uv, X)
    R, t = T_world_rig[:3, :3], T_world_rig[:3, 3]
    r, J, front = problem.evaluate(R, t)
    assert front.all()
    for k, cam in enumerate(cams):
        sel = idx == k
        project = cv2.fisheye.projectPoints if cam.lens_model == "equidistant" else cv2.projectPoints
        ref, _ = project(X_cam[sel].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K, cam.distortion)
        assert np.abs(uv[sel] - r[sel] - ref.reshape(-1, 2)).max() < 1e-8
    for i, step in enumerate(np.eye(6)):
        h = 1e-6 if i < 3 else 1e-3                     # rad, mm

        def projected(s):
            return uv - problem.evaluate(rotvec_to_matrix(s * step[:3]) @ R, t + s * step[3:])[0]
        numeric = (projected(h) - projected(-h)) / (2 * h)
        assert np.abs(J[:, :, i] - numeric).max() < 1e-5 * np.abs(J[:, :, i]).max()
    pc, pl, puv = predicted_image(rig, X, T_world_rig, margin_px=-1e6, min_depth_mm=1.0)
    mine = pc == idx[pl]
    assert mine.sum() == idx.size                       # every LED projected into its own camera
    assert np.abs(puv[mine][np.argsort(pl[mine])] - (uv - r)).max() < 1e-8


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


# A wide-angle fisheye on the default rig: 1100 px of focal length on 2448 x 2048 px sees about 130 deg across.
FISHEYE_SCENE = {"lens_model": "equidistant", "distortion": [0.021, -0.0042, 0.0007, -0.00005], "focal_px": 1100.0}


@pytest.fixture(scope="module")
def fish_scene():
    from rigval.simulate.scene import SceneConfig, make_scene
    return make_scene(SceneConfig.from_dict(FISHEYE_SCENE))


def _opencv_fisheye_frame(scene, T):
    """Which LEDs the scene shows at ``T`` (camera, LED), projected by cv2.fisheye alone."""
    from rigval.geometry import invert_transform
    from rigval.simulate.scene import visible_leds
    cam, led, _ = visible_leds(scene, T)
    uv = np.empty((len(led), 2))
    for k, camera in enumerate(scene.rig.cameras):
        sel = cam == k
        Tcw = scene.rig.T_cam_rig[k] @ invert_transform(T)
        p, _ = cv2.fisheye.projectPoints(scene.control_field.xyz[led[sel]].reshape(-1, 1, 3),
                                         cv2.Rodrigues(Tcw[:3, :3])[0], Tcw[:3, 3], camera.K, camera.distortion)
        uv[sel] = p.reshape(-1, 2)
    return cam, led, uv


def test_fisheye_resection_reaches_the_cramer_rao_bound_on_opencvs_projection(fish_scene):
    """Spots projected by cv2.fisheye, noise 0.5 px, priors 1.5 deg / 60 mm off: the std of 1500 solves is within
    6 % of the bound per DOF, the mean NEES inside its 99 % band, and each of the first solves is SciPy's minimum
    of the same cost (cv2.fisheye residuals, run to its tightest tolerances)."""
    from scipy.optimize import least_squares
    from scipy.stats import chi2
    from rigval.estimator.pose.resection import resect
    from rigval.estimator.pose.pose_covariance import TO_REPORTED, cramer_rao_std
    from rigval.geometry import invert_transform, perturb_pose, pose_difference
    from rigval.simulate.scene import default_pose
    T = default_pose()
    cam, led, uv = _opencv_fisheye_frame(fish_scene, T)
    X = fish_scene.control_field.xyz[led]
    assert len(led) > 60 and np.bincount(cam).min() >= 8
    sigma, n = 0.5, 1500
    crb = cramer_rao_std(fish_scene.rig, cam, X, T, sigma)
    rng = np.random.default_rng(38)
    prior_error = np.r_[np.radians([1.5, -1.0, 1.0]), [60.0, -40.0, 30.0]]
    errs, nees = np.empty((n, 6)), np.empty(n)
    for i in range(n):
        noisy = uv + rng.normal(0, sigma, uv.shape)
        res = resect(fish_scene.rig, cam, noisy, X, perturb_pose(T, prior_error * rng.uniform(-1, 1, 6)),
                     sigma_px=sigma, loss="linear")
        errs[i] = pose_difference(res.T_world_rig, T)
        nees[i] = errs[i] @ np.linalg.solve(res.covariance, errs[i])
        if i < 5:
            def residuals(x):
                out = []
                for k, camera in enumerate(fish_scene.rig.cameras):
                    sel = cam == k
                    Tcw = fish_scene.rig.T_cam_rig[k] @ invert_transform(perturb_pose(T, x))
                    p, _ = cv2.fisheye.projectPoints(X[sel].reshape(-1, 1, 3), cv2.Rodrigues(Tcw[:3, :3])[0],
                                                     Tcw[:3, 3], camera.K, camera.distortion)
                    out.append((p.reshape(-1, 2) - noisy[sel]).ravel())
                return np.concatenate(out)
            tight = least_squares(residuals, np.zeros(6), method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
            ours = 0.5 * np.sum(residuals(pose_difference(res.T_world_rig, T) / TO_REPORTED) ** 2)
            assert ours <= tight.cost + 1e-9, (ours, tight.cost)
    ratio = errs.std(axis=0, ddof=1) / crb
    assert np.all(np.abs(ratio - 1.0) < 0.06), ratio
    lo, hi = chi2.ppf([0.005, 0.995], 6 * n) / n
    assert lo < nees.mean() < hi, (lo, nees.mean(), hi)


def test_fisheye_acquisition_with_no_prior_identifies_the_leds(fish_scene):
    """Unlabelled spots of cv2.fisheye's projection, shuffled, no prior pose: every spot gets its true LED."""
    import pandas as pd
    from rigval.estimator.image.detection import label_spots
    from rigval.simulate.scene import default_pose
    cam, led, uv = _opencv_fisheye_frame(fish_scene, default_pose())
    rng = np.random.default_rng(5)
    order = rng.permutation(len(led))
    noisy = uv[order] + rng.normal(0, 0.2, uv.shape)
    det = pd.DataFrame({"frame": 0, "time_s": 0.0, "camera": np.array(fish_scene.rig.names)[cam[order]],
                        "u_px": noisy[:, 0], "v_px": noisy[:, 1]})
    labelled, report = label_spots(fish_scene.rig, fish_scene.control_field, det)
    assert report["frames_identified"].tolist() == [1]
    assert (labelled["led_id"].to_numpy() == fish_scene.control_field.ids[led[order]]).all()


@pytest.mark.slow
def test_a_fisheye_rig_conforms_in_every_protocol_of_the_acceptance_plan():
    from rigval.metrology.decision import CONFORMS
    from rigval.protocols import load_spec, run_protocol
    from rigval.protocols.acceptance import load_plan
    from rigval.protocols.spec import derive_spec
    for name in load_plan("acceptance_plan").protocols:
        spec = load_spec(name)
        spec = derive_spec(spec, scenario={"scene": {**(spec.scenario.get("scene") or {}), **FISHEYE_SCENE}})
        res = run_protocol(spec)
        assert res.outcome == CONFORMS, (name, [(v.criterion, v.outcome) for v in res.verdicts])


@pytest.mark.slow
def test_a_fisheye_session_rendered_is_detected_and_labelled_from_its_images(tmp_path):
    """Images rendered through the fisheye lens, spots extracted and labelled with no prior (rigval detect
    --label): every labelled spot is its true LED, its centre within 0.08 px RMS (0.25 px at most) of its true
    projection, as on the pinhole rig's images."""
    import pandas as pd
    from rigval.io.session import write_session
    from rigval.simulate.capture import CaptureConfig, simulate_static
    from rigval.simulate.scene import SceneConfig, make_scene
    from rigval.cli import main
    scene = make_scene(SceneConfig.from_dict(FISHEYE_SCENE))
    session = simulate_static(scene, cfg=CaptureConfig(n_frames=4, render_frames=4, labelled=False, seed=11,
                                                       pixel_sigma_px=0.0))
    write_session(tmp_path / "s", session)
    (tmp_path / "s" / "detections.csv").unlink()
    assert main(["detect", str(tmp_path / "s"), "--label", "--workers", "1"]) == 0
    got = pd.read_csv(tmp_path / "s" / "detections.csv")
    truth = pd.read_csv(tmp_path / "s" / "ground_truth" / "detections.csv")
    got = got[got["led_id"].notna() & (got["led_id"].astype(str) != "")]
    truth = truth.rename(columns={"true_led_id": "led_id"})
    both = got.merge(truth[["frame", "camera", "led_id", "true_u_px", "true_v_px"]], on=["frame", "camera", "led_id"])
    assert len(both) == len(got) and len(got) > 0.95 * len(truth)
    err = np.hypot(both["u_px"] - both["true_u_px"], both["v_px"] - both["true_v_px"])
    assert np.sqrt(np.mean(err ** 2)) < 0.08 and err.max() < 0.25, (np.sqrt(np.mean(err ** 2)), err.max())


@pytest.mark.slow
def test_a_fisheye_cameras_lens_and_turn_are_recalibrated_within_U(tmp_path, fish_scene):
    """cam2 of a fisheye rig really has fx, fy, cx, cy 2-4 px and its k1..k4 off its file's, cam1 is turned
    0.05 deg; stations projected by cv2.fisheye alone. rigval recalibrate --free cam1 --intrinsics cam2
    --distortion cam2 recovers cam2's eight intrinsics inside their 99 % ellipsoid, in the new rig file with
    their covariance and the fisheye lens kept."""
    import dataclasses
    from scipy import stats
    from opencv_stations import opencv_capture
    from rigval.cli import main
    from rigval.io.rig_file import read_rig
    from rigval.io.session import Session, write_session
    cam = fish_scene.rig.cameras[2]
    true = dataclasses.replace(cam, fx=cam.fx + 4.0, fy=cam.fy + 3.0, cx=cam.cx + 3.0, cy=cam.cy - 2.0,
                               distortion=cam.distortion + np.array([0.004, -0.002, 0.0008, -0.0002]))
    rig, field, det, stations, _ = opencv_capture(61, {1: [0.05, 0, 0, 0, 0, 0]}, true_cameras={2: true},
                                                  scene=fish_scene)
    write_session(tmp_path / "a", Session({"session_id": "FISH", "stations": stations.to_dict(orient="records")},
                                          rig, field, det))
    out = tmp_path / "rig-new.yaml"
    assert main(["recalibrate", str(tmp_path / "a"), "--out", str(out), "--free", "cam1", "--intrinsics", "cam2",
                 "--distortion", "cam2"]) == 0
    new = read_rig(out)
    assert new.cameras[2].lens_model == "equidistant"
    cov = new.metadata["intrinsic_covariance"]["cam2"]
    assert cov["parameters"] == ["fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"]
    got = np.r_[[getattr(new.cameras[2], n) for n in ("fx", "fy", "cx", "cy")], new.cameras[2].distortion]
    want = np.r_[[getattr(true, n) for n in ("fx", "fy", "cx", "cy")], true.distortion]
    e = got - want
    assert e @ np.linalg.solve(np.asarray(cov["covariance"]), e) <= stats.chi2.ppf(0.99, 8), e
