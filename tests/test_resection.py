import cv2
import numpy as np

from rigval.estimator.resection import (STATUS_CONVERGED, STATUS_DEGENERATE, STATUS_TOO_FEW_POINTS,
                                          cramer_rao_std, resect, resect_single_camera)
from rigval.geometry import invert_transform, make_transform, perturb_pose, pose_difference

PRIOR_ERROR = np.r_[np.radians([1.5, -1.0, 2.0]), [60.0, -40.0, 30.0]]


def test_noise_free_recovers_truth_from_prior_and_from_pnp(scene, frame):
    cam, X, uv, T = frame
    for prior in (perturb_pose(T, PRIOR_ERROR), None):
        res = resect(scene.rig, cam, uv, X, prior)
        assert res.status == STATUS_CONVERGED
        err = pose_difference(res.T_world_rig, T)
        assert np.abs(err).max() < 1e-6, err      # deg and mm
        assert res.sigma0 < 1e-6


def test_monte_carlo_precision_reaches_cramer_rao_and_covariance_is_consistent(scene, frame):
    cam, X, uv, T = frame
    sigma = 0.1
    crb = cramer_rao_std(scene.rig, cam, X, T, sigma)
    rng = np.random.default_rng(7)
    n = 600
    errs, nees = np.empty((n, 6)), np.empty(n)
    for i in range(n):
        prior = perturb_pose(T, PRIOR_ERROR * rng.uniform(-1, 1, 6))
        res = resect(scene.rig, cam, uv + rng.normal(0, sigma, uv.shape), X, prior, sigma_px=sigma)
        assert res.status == STATUS_CONVERGED
        errs[i] = pose_difference(res.T_world_rig, T)
        nees[i] = errs[i] @ np.linalg.solve(res.covariance, errs[i])
    ratio = errs.std(axis=0, ddof=1) / crb
    assert np.all(np.abs(ratio - 1.0) < 0.10), ratio
    assert abs(nees.mean() / 6.0 - 1.0) < 0.10, nees.mean()


def test_sigma0_estimates_the_image_noise(scene, frame, rng):
    cam, X, uv, T = frame
    s0 = [resect(scene.rig, cam, uv + rng.normal(0, 0.3, uv.shape), X, T, sigma_px=0.3).sigma0
          for _ in range(50)]
    assert abs(np.mean(s0) - 1.0) < 0.05


def test_single_camera_mode_agrees_with_opencv_iterative(scene, frame, rng):
    """Single camera: OpenCV's iterative PnP refined by solvePnPRefineLM, and a tight SciPy least squares
    on OpenCV's projection, find the same minimum. The depth of one camera is weakly determined: poses that
    differ by 1e-6 mm differ in cost by 1e-13 px^2 (floating-point noise), so the poses are compared to 1e-5
    and the costs to 1e-11 px^2."""
    from scipy.optimize import least_squares
    cam, X, uv, T = frame
    noisy = uv + rng.normal(0, 0.2, uv.shape)
    for k, camera in enumerate(scene.rig.cameras):
        sel = cam == k
        res = resect_single_camera(scene.rig, k, cam, noisy, X, perturb_pose(T, PRIOR_ERROR * 0.2))
        assert res.ok and res.n_per_camera[k] == sel.sum() and res.n_per_camera.sum() == sel.sum()
        T_cam_world = scene.rig.T_cam_rig[k] @ invert_transform(T)
        rvec0 = cv2.Rodrigues(T_cam_world[:3, :3])[0]
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)
        ok, rvec, tvec = cv2.solvePnP(X[sel], noisy[sel], camera.K, camera.dist8, rvec0.copy(),
                                      T_cam_world[:3, 3].copy(), useExtrinsicGuess=True,
                                      flags=cv2.SOLVEPNP_ITERATIVE)
        rvec, tvec = cv2.solvePnPRefineLM(X[sel], noisy[sel], camera.K, camera.dist8, rvec, tvec, crit)
        T_cv = invert_transform(scene.rig.T_rig_cam[k] @ make_transform(cv2.Rodrigues(rvec)[0], tvec.ravel()))
        assert np.abs(pose_difference(res.T_world_rig, T_cv)).max() < 1e-5

        def residuals(x):
            p, _ = cv2.projectPoints(X[sel], x[:3], x[3:], camera.K, camera.dist8)
            return (p.reshape(-1, 2) - noisy[sel]).ravel()

        tight = least_squares(residuals, np.r_[rvec0.ravel(), T_cam_world[:3, 3]], method="lm", xtol=1e-15,
                              ftol=1e-15, gtol=1e-15)
        ours = scene.rig.T_cam_rig[k] @ invert_transform(res.T_world_rig)
        cost = 0.5 * np.sum(residuals(np.r_[cv2.Rodrigues(ours[:3, :3])[0].ravel(), ours[:3, 3]]) ** 2)
        assert abs(cost - tight.cost) < 1e-11, (k, cost - tight.cost)


def test_too_few_points_and_degenerate_geometry_are_reported(scene, frame):
    cam, X, uv, T = frame
    res = resect(scene.rig, cam[:3], uv[:3], X[:3], T)
    assert res.status == STATUS_TOO_FEW_POINTS and not res.ok and np.isnan(res.T_world_rig).all()
    # every observation of one single LED: the pose is not determined
    k = cam == 0
    one = np.repeat(X[k][:1], 8, axis=0)
    uv1 = np.repeat(uv[k][:1], 8, axis=0)
    res = resect(scene.rig, np.zeros(8, int), uv1, one, T)
    assert res.status == STATUS_DEGENERATE and not res.ok and np.isnan(res.T_world_rig).all()


def test_robust_loss_survives_gross_outliers(scene, frame, rng):
    cam, X, uv, T = frame
    bad = uv.copy()
    bad[::10] += 40.0
    plain = resect(scene.rig, cam, bad, X, T)
    robust = resect(scene.rig, cam, bad, X, T, loss="huber", sigma_px=0.1)
    assert np.abs(pose_difference(robust.T_world_rig, T)).max() < 0.1 * np.abs(
        pose_difference(plain.T_world_rig, T)).max()


def test_no_false_max_iterations_over_a_thousand_rig_and_single_camera_frames(scene, frame):
    """Noisy frames from perturbed priors: every solve ends converged (the floating-point floor is judged
    relative to the problem), and agrees with a solve that ran 10x longer with tighter tolerances. At 0.05 and
    0.01 px the old absolute 1e-10 mm rule reported 33 and 164 of 1250 such solves as max_iterations."""
    from rigval.estimator.resection import STATUS_MAX_ITERATIONS
    cam, X, uv, T = frame
    rng = np.random.default_rng(11)
    statuses = []
    for i in range(250):
        noisy = uv + rng.normal(0, (0.3, 0.05, 0.01)[i % 3], uv.shape)    # low noise: where 1e-10 mm was the floor
        prior = perturb_pose(T, PRIOR_ERROR * rng.uniform(-1, 1, 6))
        res = resect(scene.rig, cam, noisy, X, prior)
        statuses.append(res.status)
        if i % 25 == 0:
            long = resect(scene.rig, cam, noisy, X, prior, max_iterations=500, xtol_mm=1e-13, ftol_rel=0.0)
            assert np.abs(pose_difference(res.T_world_rig, long.T_world_rig)).max() < 1e-6
        for k in range(scene.rig.n_cameras):
            statuses.append(resect_single_camera(scene.rig, k, cam, noisy, X, perturb_pose(T, PRIOR_ERROR * 0.2)).status)
    assert len(statuses) == 1250 and set(statuses) == {STATUS_CONVERGED}, {s: statuses.count(s) for s in set(statuses)}
    short = resect(scene.rig, cam, uv, X, perturb_pose(T, PRIOR_ERROR), max_iterations=1)
    assert short.status == STATUS_MAX_ITERATIONS and "1 iterations" in short.message


def test_every_frame_of_a_still_session_is_used():
    from rigval.protocols import load_spec, run_protocol
    from rigval.protocols.base import derive_spec
    spec = derive_spec(load_spec("static_repeatability"),
                       scenario={"capture": {"n_frames": 300, "seed": 5, "pixel_sigma_px": 0.02}})
    r = run_protocol(spec)
    assert (r.tables["repeatability"]["n"] == 300).all(), r.tables["repeatability"][["mode", "n"]].drop_duplicates()


def test_unusable_observations_are_dropped_and_reported_not_fatal(scene, frame):
    """A NaN pixel and a label naming an LED behind its camera: both dropped, named in the message, the frame
    solved from the rest (the old code aborted the whole frame as 'degenerate' / 'behind its camera')."""
    cam, X, uv, T = frame
    noisy = uv + np.random.default_rng(2).normal(0, 0.2, uv.shape)
    bad_uv, bad_X = noisy.copy(), X.copy()
    bad_uv[3] = np.nan
    T_cam_world = scene.rig.T_cam_rig[cam[7]] @ invert_transform(T)
    behind = np.flatnonzero((scene.control_field.xyz @ T_cam_world[:3, :3].T + T_cam_world[:3, 3])[:, 2] < -500)[0]
    bad_X[7] = scene.control_field.xyz[behind]                      # a wrong label: that LED is behind cam[7]
    prior = perturb_pose(T, PRIOR_ERROR * 0.3)
    res = resect(scene.rig, cam, bad_uv, bad_X, prior)
    keep = np.ones(len(cam), bool)
    keep[[3, 7]] = False
    ref = resect(scene.rig, cam[keep], noisy[keep], X[keep], prior)
    assert res.status == STATUS_CONVERGED and res.dropped.tolist() == (~keep).tolist()
    assert "1 not finite" in res.message and "1 behind their camera" in res.message
    assert np.abs(pose_difference(res.T_world_rig, ref.T_world_rig)).max() < 1e-9
    assert np.isnan(res.residuals_px[[3, 7]]).all() and (res.weights[[3, 7]] == 0).all()
    assert res.n_per_camera.sum() == keep.sum()
