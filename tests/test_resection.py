import cv2
import numpy as np
import pytest

from rigval.estimator.pose.resection import STATUS_CONVERGED, STATUS_DEGENERATE, STATUS_TOO_FEW_POINTS, resect, resect_single_camera

from rigval.estimator.pose.pose_covariance import TO_REPORTED, cramer_rao_std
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
    errs, nees, ok = np.empty((n, 6)), np.empty(n), np.zeros(n, bool)
    for i in range(n):
        prior = perturb_pose(T, PRIOR_ERROR * rng.uniform(-1, 1, 6))
        res = resect(scene.rig, cam, uv + rng.normal(0, sigma, uv.shape), X, prior, sigma_px=sigma)
        ok[i] = res.status == STATUS_CONVERGED
        errs[i] = pose_difference(res.T_world_rig, T)
        nees[i] = errs[i] @ np.linalg.solve(res.covariance, errs[i])
    # the variance-factor test rejects clean frames at its false-alarm rate, 1e-3: more than 4 of 600 is a defect
    assert (~ok).sum() <= 4, (~ok).sum()
    errs, nees = errs[ok], nees[ok]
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
    """Every tenth spot 40 px off, the rest with 0.05 px of noise (noise-free spots would leave the estimated
    variance at the rounding floor, where the tests judge rounding errors)."""
    cam, X, uv, T = frame
    bad = uv + rng.normal(0.0, 0.05, uv.shape)
    bad[::10] += 40.0
    wrong = list(range(0, len(uv), 10))
    good = np.setdiff1d(np.arange(len(uv)), wrong)
    plain = resect(scene.rig, cam, bad, X, T, loss="linear")
    huber = resect(scene.rig, cam, bad, X, T, loss="huber", sigma_px=0.1)
    default = resect(scene.rig, cam, bad, X, T)
    clean = resect(scene.rig, cam[good], bad[good], X[good], T, loss="linear")     # the fit without them
    assert np.abs(pose_difference(huber.T_world_rig, T)).max() < 0.1 * np.abs(
        pose_difference(plain.T_world_rig, T)).max()
    # the robust default removes the bad observations (at alpha 1e-3 a good one may fail its test: at most one
    # here) and is then the fit of the rest; the single-loss fits keep them, mark them, and are not 'converged'
    # when the sigma is stated
    removed = np.flatnonzero(default.outliers)
    assert default.ok and set(wrong) <= set(removed) and len(removed) <= len(wrong) + 1
    if len(removed) == len(wrong):
        assert np.abs(pose_difference(default.T_world_rig, clean.T_world_rig)).max() < 1e-6
    assert huber.status == "inconsistent" and np.flatnonzero(huber.outliers).tolist() == wrong


def test_no_false_max_iterations_over_a_thousand_rig_and_single_camera_frames(scene, frame):
    """Noisy frames from perturbed priors: every solve ends converged (the floating-point floor is judged
    relative to the problem), and agrees with a solve that ran 10x longer with tighter tolerances. At 0.05 and
    0.01 px the old absolute 1e-10 mm rule reported 33 and 164 of 1250 such solves as max_iterations."""
    from rigval.estimator.pose.resection import STATUS_MAX_ITERATIONS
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
    short = resect(scene.rig, cam, uv, X, perturb_pose(T, PRIOR_ERROR), max_iterations=1, loss="linear")
    assert short.status == STATUS_MAX_ITERATIONS and "1 iterations" in short.message


@pytest.mark.slow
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


def _opencv_frame(scene, T):
    """The default frame projected by OpenCV alone (cv2.projectPoints per camera), not by the suite."""
    from rigval.simulate.scene import visible_leds
    cam, led, _ = visible_leds(scene, T)
    uv = np.empty((len(cam), 2))
    for k, camera in enumerate(scene.rig.cameras):
        T_cam_world = scene.rig.T_cam_rig[k] @ invert_transform(T)
        sel = cam == k
        p, _ = cv2.projectPoints(scene.control_field.xyz[led[sel]], cv2.Rodrigues(T_cam_world[:3, :3])[0],
                                 T_cam_world[:3, 3], camera.K, camera.dist8)
        uv[sel] = p.reshape(-1, 2)
    return cam, led, uv


def _wrong_labels(rng, cam, led, n_leds, fraction, within_camera):
    """Labels with ``fraction`` of them wrong: swapped between LEDs of one camera, or any other LED of the field."""
    labels, wrong = led.copy(), np.zeros(len(led), bool)
    n_wrong = max(2, int(round(fraction * len(led))))
    while wrong.sum() < n_wrong:
        if within_camera:
            free = np.flatnonzero((cam == rng.integers(cam.max() + 1)) & ~wrong)
            if free.size < 2:
                continue
            a, b = rng.choice(free, 2, replace=False)
            labels[a], labels[b] = labels[b], labels[a]
            wrong[[a, b]] = True
        else:
            a = rng.choice(np.flatnonzero(~wrong))
            labels[a] = (led[a] + rng.integers(1, n_leds)) % n_leds
            wrong[a] = True
    return labels, wrong


@pytest.mark.parametrize("fraction", [0.05, 0.20])
@pytest.mark.parametrize("within_camera", [True, False])
@pytest.mark.parametrize("sigma_px", [None, 1.2])
def test_wrong_labels_are_found_and_never_give_a_converged_wrong_pose(scene, fraction, within_camera, sigma_px):
    """Labels swapped inside a camera or drawn from the whole field, on a scene projected by OpenCV: every
    'converged' frame is within 5 of its reported std of the truth, the wrong observations are flagged
    (removed or dropped; recall >= 95 %), good ones rarely (<= 1 %). Half the frames start from a perturbed
    prior, half from no prior at all."""
    from rigval.simulate.scene import default_pose
    T = default_pose()
    cam, led, uv = _opencv_frame(scene, T)
    X_field = scene.control_field.xyz
    rng = np.random.default_rng(int(fraction * 100) + 7 * within_camera + (sigma_px is None))
    n, converged, far, hit, missed, false, good = 100, 0, 0, 0, 0, 0, 0
    for i in range(n):
        labels, wrong = _wrong_labels(rng, cam, led, len(X_field), fraction, within_camera)
        noisy = uv + rng.normal(0, 1.2, uv.shape)
        prior = perturb_pose(T, PRIOR_ERROR * rng.uniform(-1, 1, 6)) if i % 2 else None
        res = resect(scene.rig, cam, noisy, X_field[labels], prior, sigma_px=sigma_px)
        flagged = res.outliers | res.dropped
        hit, missed = hit + (flagged & wrong).sum(), missed + (~flagged & wrong).sum()
        false, good = false + (flagged & ~wrong).sum(), good + (~wrong).sum()
        if res.ok:
            converged += 1
            far += np.any(np.abs(pose_difference(res.T_world_rig, T)) > 5 * res.std)
    assert far == 0
    assert converged >= 0.97 * n, converged
    assert hit / (hit + missed) >= 0.95, (hit, missed)
    assert false / good <= 0.01, (false, good)


@pytest.mark.slow
def test_robust_default_keeps_clean_frames_at_the_cramer_rao_bound(scene):
    """Clean frames from OpenCV's projection, started from perturbed priors: the robust default's std over
    2000 frames is within 5 % of the Cramer-Rao bound per DOF, the mean NEES inside its 99 % chi-square band,
    and each solve agrees with SciPy's least squares started at the truth and run to its tightest tolerances
    (convergence, not an early stop)."""
    from scipy.optimize import least_squares
    from scipy.stats import chi2
    from rigval.simulate.scene import default_pose
    T = default_pose()
    cam, led, uv = _opencv_frame(scene, T)
    X = scene.control_field.xyz[led]
    sigma = 0.5
    crb = cramer_rao_std(scene.rig, cam, X, T, sigma)
    rng = np.random.default_rng(2024)
    n = 2000
    errs, nees = np.empty((n, 6)), np.empty(n)
    for i in range(n):
        noisy = uv + rng.normal(0, sigma, uv.shape)
        res = resect(scene.rig, cam, noisy, X, perturb_pose(T, PRIOR_ERROR * rng.uniform(-1, 1, 6)), sigma_px=sigma)
        errs[i] = pose_difference(res.T_world_rig, T)
        nees[i] = errs[i] @ np.linalg.solve(res.covariance, errs[i])
        if i < 10:
            used = ~res.outliers                    # data snooping may remove a good observation (alpha 1e-3)

            def residuals(x):
                Tx = perturb_pose(T, x)
                out = []
                for k, camera in enumerate(scene.rig.cameras):
                    sel = (cam == k) & used
                    Tcw = scene.rig.T_cam_rig[k] @ invert_transform(Tx)
                    p, _ = cv2.projectPoints(X[sel], cv2.Rodrigues(Tcw[:3, :3])[0], Tcw[:3, 3], camera.K, camera.dist8)
                    out.append((p.reshape(-1, 2) - noisy[sel]).ravel())
                return np.concatenate(out)
            tight = least_squares(residuals, np.zeros(6), method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
            ours = 0.5 * np.sum(residuals(pose_difference(res.T_world_rig, T) / TO_REPORTED) ** 2)
            assert ours <= tight.cost + 1e-9, (ours, tight.cost)
            assert np.abs(pose_difference(res.T_world_rig, perturb_pose(T, tight.x))).max() < 1e-4
    ratio = errs.std(axis=0, ddof=1) / crb
    assert np.all(np.abs(ratio - 1.0) < 0.05), ratio
    lo, hi = chi2.ppf([0.005, 0.995], 6 * n) / n
    assert lo < nees.mean() < hi, (lo, nees.mean(), hi)


def test_each_spots_own_uncertainty_weighs_it_and_the_covariance_stays_honest(scene):
    """Detections with sigma_u_px / sigma_v_px (as rigval detect writes them): half the spots 0.2 px, half 2 px.
    Weighted by their own sigma (spot_weights=True), the poses scatter less than with unit weights, and the covariance (scaled by
    the a-posteriori sigma0, the sigmas being relative) still matches the scatter: mean squared normalized
    error per DOF 1 +- 10 %."""
    import pandas as pd
    from rigval.estimator.pose.frames import resect_frames
    from rigval.simulate.scene import default_pose
    from rigval.io.point_files import frame_to_poses
    T = default_pose()
    cam, led, uv = _opencv_frame(scene, T)
    rng = np.random.default_rng(31)
    sigma = np.where(np.arange(len(cam)) % 2 == 0, 0.2, 2.0)
    rows = []
    for f in range(400):
        noisy = uv + rng.normal(0, 1, uv.shape) * sigma[:, None]
        rows.append(pd.DataFrame({"frame": f, "time_s": f / 30, "camera": np.asarray(scene.rig.names)[cam],
                                  "u_px": noisy[:, 0], "v_px": noisy[:, 1], "led_id": scene.control_field.ids[led],
                                  "sigma_u_px": sigma, "sigma_v_px": sigma}))
    det = pd.concat(rows, ignore_index=True)
    weighted = resect_frames(scene.rig, scene.control_field, det, spot_weights=True)
    unit = resect_frames(scene.rig, scene.control_field, det.drop(columns=["sigma_u_px", "sigma_v_px"]))
    assert (weighted["status"] == "converged").mean() > 0.99
    err_w = pose_difference(frame_to_poses(weighted), T[None])
    err_u = pose_difference(frame_to_poses(unit), T[None])
    assert np.all(err_w.std(axis=0) < 0.6 * err_u.std(axis=0)), err_w.std(axis=0) / err_u.std(axis=0)
    cov = np.stack([np.diag(r[[f"std_{p}" for p in ("rx_deg", "ry_deg", "rz_deg", "x_mm", "y_mm", "z_mm")]]
                            .to_numpy(float) ** 2) for _, r in weighted.iterrows()])
    # per-DOF normalized errors (the frame table keeps the std, not the full covariance)
    z2 = err_w**2 / np.einsum("nii->ni", cov)
    assert abs(z2.mean() - 1.0) < 0.1, z2.mean(axis=0)


def test_options_as_a_struct_or_as_keywords_solve_alike_and_an_unknown_one_is_refused(scene, frame, rng):
    from rigval.estimator.pose.resection import DEFAULT_OPTIONS, ResectionOptions
    cam, X, uv, T = frame
    noisy = uv + rng.normal(0.0, 0.1, uv.shape)
    start = perturb_pose(T, np.r_[np.radians([0.5, -0.3, 0.2]), [20.0, -15.0, 10.0]])
    options = ResectionOptions(loss="huber", max_iterations=7)
    by_struct = resect(scene.rig, cam, noisy, X, start, sigma_px=0.1, options=options)
    by_keywords = resect(scene.rig, cam, noisy, X, start, sigma_px=0.1, loss="huber", max_iterations=7)
    assert np.array_equal(by_struct.T_world_rig, by_keywords.T_world_rig) and by_struct.iterations <= 7
    # a keyword changes one field of the struct given, the rest stay
    changed = resect(scene.rig, cam, noisy, X, start, sigma_px=0.1, options=options, max_iterations=50)
    assert changed.iterations > by_struct.iterations or changed.status == STATUS_CONVERGED
    assert DEFAULT_OPTIONS == ResectionOptions() and DEFAULT_OPTIONS.loss == "robust"
    with pytest.raises(TypeError, match="max_iteration"):
        resect(scene.rig, cam, noisy, X, start, max_iteration=3)


def test_the_results_rms_is_numpys_to_the_last_bit_and_nan_when_an_observation_was_not_usable():
    """``ResectionResult.rms_px`` (the tracker's acceptance test and its record) equals
    ``np.sqrt(np.mean(np.sum(r ** 2, axis=1)))`` exactly, for sizes below and above NumPy's pairwise blocks."""
    from rigval.estimator.pose.resection import ResectionResult
    rng = np.random.default_rng(11)

    def result(r):
        return ResectionResult(np.eye(4), np.eye(6), 1.0, r, np.ones(len(r)), np.zeros(1), np.zeros(1, int), 1,
                               STATUS_CONVERGED)
    for m in (1, 7, 8, 9, 64, 129, 1000):
        r = rng.normal(0.0, 0.7, (m, 2))
        assert result(r).rms_px == float(np.sqrt(np.mean(np.sum(r ** 2, axis=1)))), m
    r[3, 1] = np.nan
    assert np.isnan(result(r).rms_px)
    assert np.isnan(result(np.zeros((0, 2))).rms_px)
