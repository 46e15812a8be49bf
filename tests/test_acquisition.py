"""Acquisition with no prior, on a lab the suite's simulator did not make (tests/independent_lab.py)."""

import cv2
import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from independent_lab import as_rigval, lab_field, lab_rig, observe, random_rig_pose, spots
from rigval.estimator.image.detection import label_spots
from rigval.estimator.pose.p3p import WORK_SIZE, p3p
from rigval.estimator.tracking.tracker import STATUS_LOST, STATUSES, FrameInput, Tracker


@pytest.fixture(scope="module")
def lab():
    cams = lab_rig()
    ids, xyz, normals = lab_field()
    rig, field = as_rigval(cams, ids, xyz)
    return cams, xyz, normals, rig, field


def test_p3p_finds_the_true_pose_and_opencvs_solutions():
    """Every true pose is among the solutions (to 1e-9), and every solution OpenCV's solveP3P (Kneip) finds
    with positive depths is one of ours."""
    rng = np.random.default_rng(4)
    R_out, t_out, work = np.empty((4, 3, 3)), np.empty((4, 3)), np.empty(WORK_SIZE)
    K = np.array([[1000.0, 0, 0], [0, 1000.0, 0], [0, 0, 1]])
    n_cv = 0
    for trial in range(300):
        R = Rotation.random(random_state=trial).as_matrix()
        t = rng.normal(0, 500, 3)
        X_cam = np.column_stack([rng.uniform(-1, 1, (3, 2)) * rng.uniform(300, 3000, (3, 1)),
                                 rng.uniform(500, 9000, 3)])
        X = (X_cam - t) @ R                           # world points: X_cam = R X + t
        rays = X_cam / np.linalg.norm(X_cam, axis=1, keepdims=True)
        n = p3p(rays, X, R_out, t_out, work)
        err = [np.abs(R_out[i] - R).max() + np.abs(t_out[i] - t).max() / 1e3 for i in range(n)]
        assert n >= 1 and min(err) < 1e-9, trial
        uv = X_cam[:, :2] / X_cam[:, 2:] * 1000.0
        _, rvecs, tvecs = cv2.solveP3P(X.reshape(-1, 1, 3), uv.reshape(-1, 1, 2), K, None, cv2.SOLVEPNP_P3P)
        for rv, tv in zip(rvecs, tvecs):
            Rc = cv2.Rodrigues(rv)[0]
            if np.all((X @ Rc.T + tv.ravel())[:, 2] > 0):
                n_cv += 1
                assert min(np.abs(R_out[i] - Rc).max() for i in range(n)) < 1e-5, trial
    assert n_cv >= 300


def test_the_quartic_solver_finds_every_positive_real_root_and_no_other():
    """Quartics built from their roots (a closed form): four real roots of both signs, close pairs and a
    complex pair, with leading coefficients down to 1e-6; every positive root is found to 1e-9 relative,
    in ascending order, and nothing else (P3P needs the positive depth ratios only)."""
    from rigval.estimator.pose.p3p import _quartic_positive_roots
    rng = np.random.default_rng(8)
    out, crit = np.empty(4), np.empty(5)
    for trial in range(2000):
        kind = trial % 3
        if kind == 0:
            roots = rng.uniform(-5, 5, 4)
        elif kind == 1:
            r = rng.uniform(0.05, 3.0)
            roots = np.array([r, r * (1 + 1e-4), -rng.uniform(0.1, 3.0), rng.uniform(0.1, 40.0)])
        else:
            roots = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), complex(rng.uniform(-2, 2), rng.uniform(0.1, 2)), 0])
            roots[3] = np.conj(roots[2])
        coeffs = np.real(np.poly(roots)) * 10.0 ** rng.uniform(-6, 2)
        n = _quartic_positive_roots(*coeffs, out, crit)
        want = np.sort(np.real(roots[(np.abs(np.imag(roots)) < 1e-12) & (np.real(roots) > 0)]))
        assert n == want.size, (trial, roots, out[:n])
        np.testing.assert_allclose(out[:n], want, rtol=1e-9, atol=1e-12, err_msg=str(trial))


@pytest.mark.slow
def test_every_frame_is_identified_from_anywhere_with_no_prior_and_no_label_is_wrong(lab):
    """200 random rig poses over the hall (any heading, tilted up to 20 deg), 5 % dropouts, a spurious
    spot per camera: at least 99 % identified, every accepted label right."""
    cams, xyz, normals, rig, field = lab
    rng = np.random.default_rng(2027)
    identified, wrong = 0, 0
    for i in range(200):
        T = random_rig_pose(rng)
        ci, uv, truth = spots(cams, xyz, normals, T, rng)
        tracker = Tracker(rig, field)
        rec = tracker.step(FrameInput(0, 0.0, ci, uv))
        rows, leds = tracker.accepted_pairs
        if STATUSES[rec["status"]] == STATUS_LOST:
            continue
        identified += 1
        wrong += int(np.sum(truth[rows] != leds))
        assert rows.size >= 0.8 * np.sum(truth >= 0), i       # most of the frame's LEDs are labelled
    assert wrong == 0
    assert identified >= 198


def test_spots_that_are_no_leds_are_never_identified(lab):
    """Frames of spots scattered at random (as many as a real frame has): every one reported lost."""
    cams, xyz, normals, rig, field = lab
    rng = np.random.default_rng(5)
    for i in range(3):
        n = rng.integers(8, 20, len(cams))
        ci = np.repeat(np.arange(len(cams)), n)
        uv = np.vstack([rng.uniform([0, 0], c.size, (k, 2)) for c, k in zip(cams, n)])
        tracker = Tracker(rig, field)
        assert STATUSES[tracker.step(FrameInput(0, 0.0, ci, uv))["status"]] == STATUS_LOST


def _station_table(cams, xyz, normals, poses, frames_per_station, rng):
    rows, frame = [], 0
    names = [c.name for c in cams]
    for T in poses:
        for _ in range(frames_per_station):
            ci, uv, truth = spots(cams, xyz, normals, T, rng, spurious=0)
            rows.append(pd.DataFrame({"frame": frame, "time_s": frame / 10.0, "camera": np.array(names)[ci],
                                      "u_px": uv[:, 0], "v_px": uv[:, 1], "truth": truth}))
            frame += 1
    return pd.concat(rows, ignore_index=True)


def test_every_station_of_a_still_rig_is_labelled_with_no_prior(lab):
    """Four stations far apart, five frames each, no prior anywhere: every station identified in every
    frame and every spot labelled with its own LED."""
    cams, xyz, normals, rig, field = lab
    rng = np.random.default_rng(8)
    poses = [random_rig_pose(rng) for _ in range(4)]
    det = _station_table(cams, xyz, normals, poses, 5, rng)
    segs = [{"segment": f"S{i}", "first_frame": 5 * i, "last_frame": 5 * i + 4, "prior": None,
             "tolerance_deg": 5.0, "tolerance_mm": 100.0} for i in range(4)]
    labelled, report = label_spots(rig, field, det.drop(columns="truth"), segments=segs)
    assert report["frames_identified"].tolist() == [5, 5, 5, 5]
    assert report["spots_labelled"].sum() == len(det)
    assert (labelled["led_id"].to_numpy() == field.ids[det["truth"].to_numpy()]).all()


def _spots_with_their_sigma(cams, xyz, normals, field, poses, frames_per_station, model_px, rng):
    """Labelled detections whose spots carry their own sigma (0.05 to 0.4 px, as a spot fit states it), each
    displaced by that noise plus a camera-model residual of ``model_px`` that the spot fit cannot know."""
    rows, frame = [], 0
    names = np.array([c.name for c in cams])
    for T in poses:
        for _ in range(frames_per_station):
            for k, leds, uv in observe(cams, xyz, normals, T):
                s = rng.uniform(0.05, 0.4, leds.size)
                noisy = uv + rng.normal(0, 1, uv.shape) * np.hypot(s, model_px)[:, None]
                rows.append(pd.DataFrame({"frame": frame, "time_s": frame / 10.0, "camera": names[k],
                                          "u_px": noisy[:, 0], "v_px": noisy[:, 1], "sigma_u_px": s,
                                          "sigma_v_px": s, "led_id": field.ids[leds]}))
            frame += 1
    return pd.concat(rows, ignore_index=True)


def test_a_rig_file_with_its_model_sigma_makes_every_frames_variance_tested(lab):
    """Rig file stating each camera's model_sigma_px (the calibration's residual beyond spot noise): each
    spot's sigma becomes absolute, sqrt(spot**2 + model**2), so the variance factor is tested. Right labels:
    every frame converges, mean variance factor within 10 % of 1 (the stated sigmas are the true ones). The
    test can fail: spots stating half their sigma with the model residual left out (0 px, truth 0.15 px)
    make >= 90 % of the frames not converge, and every label wrong makes none converge. Without the rig's
    statement, unit weights as before."""
    import dataclasses
    from rigval.estimator.pose.frames import resect_frames
    from rigval.geometry.rig import Rig
    cams, xyz, normals, rig, field = lab
    rng = np.random.default_rng(31)
    det = _spots_with_their_sigma(cams, xyz, normals, field, [random_rig_pose(rng) for _ in range(8)], 5, 0.15, rng)

    def stating(model_px):
        return Rig(tuple(dataclasses.replace(c, model_sigma_px=model_px) for c in rig.cameras), rig.T_rig_cam,
                   serial=rig.serial)
    right = resect_frames(stating(0.15), field, det)
    assert (right["status"] == "converged").all(), right["status"].value_counts()
    assert abs(np.mean(right["sigma0"] ** 2) - 1.0) < 0.1, np.mean(right["sigma0"] ** 2)
    half = det.assign(sigma_u_px=det["sigma_u_px"] / 2, sigma_v_px=det["sigma_v_px"] / 2)
    understated = resect_frames(stating(0.0), field, half)
    assert (understated["status"] != "converged").mean() >= 0.9, understated["status"].value_counts()
    wrong = det.copy()
    for _, g in wrong.groupby(["frame", "camera"]):
        wrong.loc[g.index, "led_id"] = np.roll(g["led_id"].to_numpy(), 1)
    assert (resect_frames(stating(0.15), field, wrong)["status"] != "converged").all()
    unit = resect_frames(rig, field, det)                    # no model sigma stated: unit weights
    assert np.allclose(unit["sigma0"], resect_frames(rig, field, det.drop(columns=["sigma_u_px", "sigma_v_px"]))
                       ["sigma0"])


def test_frames_whose_every_label_is_wrong_never_converge_without_a_stated_sigma(lab):
    """Unit weights (no sigma_px): every label shifted to another LED the camera sees. The variance
    factor is estimated, yet no frame is 'converged' (its image sigma is implausible)."""
    from rigval.estimator.pose.frames import resect_frames
    cams, xyz, normals, rig, field = lab
    rng = np.random.default_rng(12)
    det = _station_table(cams, xyz, normals, [random_rig_pose(rng) for _ in range(4)], 4, rng)
    wrong = det["truth"].to_numpy().copy()
    for (frame, cam), g in det.groupby(["frame", "camera"]):
        wrong[g.index] = np.roll(wrong[g.index], 1)          # each spot gets a neighbour's LED
    det["led_id"] = field.ids[wrong]
    poses = resect_frames(rig, field, det.drop(columns="truth"))
    assert len(poses) == 16 and (poses["status"] != "converged").all()
    det["led_id"] = field.ids[det["truth"].to_numpy()]          # the control: right labels converge
    assert (resect_frames(rig, field, det.drop(columns="truth"))["status"] == "converged").all()
