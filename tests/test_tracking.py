import tracemalloc
from dataclasses import dataclass

import numpy as np
import pytest

from rigval.estimator.tracking.correspondence import match_mutual_nearest
from rigval.estimator.tracking.prediction import predict_pose
from rigval.estimator.tracking.tracker import (STATUS_LOST, TrackerConfig, covariance_from_row, frames_from_detections,
                                        group_frames, track)
from rigval.geometry import pose_difference
from rigval.io.point_files import frame_to_poses, iter_detection_frames, write_detections
from rigval.simulate.capture import CaptureConfig, simulate_motion, simulate_static
from rigval.simulate.motion import FreeHand, RotaryTable
from rigval.simulate.scene import default_pose

SPEED_SWEEP = dict(frame_rate_hz=5.0, pixel_sigma_px=0.3, time_jitter_s=0.001)


def truth_frames(session):
    """Tracker input with the synthetic truth attached (for mismatch accounting)."""
    det = session.ground_truth.detections.copy()
    if "led_id" in session.detections:
        det["led_id"] = session.detections["led_id"].to_numpy()
    return list(frames_from_detections(group_frames(det), session.rig))


def brute_force_mutual(obs, pred, ratio):
    pairs = set()
    for i, o in enumerate(obs):
        d = np.linalg.norm(pred - o, axis=1)
        j = int(np.argmin(d))
        d_sorted = np.sort(d)
        if len(d) > 1 and not d_sorted[0] < ratio * d_sorted[1]:
            continue
        e = np.linalg.norm(obs - pred[j], axis=1)
        e_sorted = np.sort(e)
        if int(np.argmin(e)) != i or (len(e) > 1 and not e_sorted[0] < ratio * e_sorted[1]):
            continue
        pairs.add((i, j))
    return pairs


def test_mutual_matching_equals_a_brute_force_reading_of_the_rule(rng):
    for _ in range(50):
        pred = rng.uniform(0, 500, (rng.integers(1, 25), 2))
        obs = np.concatenate([pred[rng.random(len(pred)) < 0.8] + rng.normal(0, 15, (1, 2)),
                              rng.uniform(0, 500, (rng.integers(0, 5), 2))])
        m = match_mutual_nearest(obs, pred, 0.5)
        assert set(zip(m.observed.tolist(), m.predicted.tolist())) == brute_force_mutual(obs, pred, 0.5)


def test_ambiguous_spot_between_two_predictions_is_rejected():
    pred = np.array([[0.0, 0.0], [10.0, 0.0]])
    m = match_mutual_nearest(np.array([[4.8, 0.0]]), pred, 0.5)
    assert len(m) == 0
    m = match_mutual_nearest(np.array([[1.0, 0.0]]), pred, 0.5)
    assert m.observed.tolist() == [0] and m.predicted.tolist() == [0]


def test_constant_velocity_prediction_is_exact_for_a_rotary_table():
    motion = RotaryTable(default_pose(), omega_deg_s=40.0, axis_point_mm=(600.0, 0.0, 0.0),
                         acceleration_deg_s2=0.0)
    t = np.array([0.0, 0.1, 0.2])
    T = motion(t)
    pred = predict_pose(t[:2], T[:2], 0.2, "constant_velocity")
    assert np.abs(pose_difference(pred, T[2])).max() < 1e-9
    none = predict_pose(t[:2], T[:2], 0.2, "none")
    assert np.abs(pose_difference(none, T[2])).max() > 1.0


def sweep(omega):
    motion = RotaryTable(default_pose(), omega_deg_s=omega, acceleration_deg_s2=100.0,
                         axis_point_mm=(default_pose()[0, 3] + 300.0, default_pose()[1, 3], 0.0))
    session = simulate_motion(motion, 6.0, cfg=CaptureConfig(**SPEED_SWEEP))
    frames = truth_frames(session)
    with_pred = track(session.rig, session.control_field, frames, TrackerConfig("constant_velocity"))
    without = track(session.rig, session.control_field, frames, TrackerConfig("none"))
    return with_pred, without


@pytest.mark.parametrize("omega", [5, 10, 20])
def test_no_mismatch_at_low_speed_with_prediction(omega):
    with_pred, _ = sweep(omega)
    assert with_pred.mismatched_frames == 0 and with_pred.lost_frames == 0


@pytest.mark.parametrize("omega", [40, 50])
def test_prediction_reduces_mismatches_at_high_speed(omega):
    with_pred, without = sweep(omega)
    assert without.mismatched_frames > 0
    assert with_pred.mismatched_frames < without.mismatched_frames
    assert with_pred.wrong_pose_frames == 0


@pytest.mark.slow
def test_tracked_poses_agree_with_truth_within_their_covariance():
    motion = FreeHand(default_pose(), seed=3)
    session = simulate_motion(motion, 20.0, cfg=CaptureConfig(frame_rate_hz=20.0, pixel_sigma_px=0.5))
    res = track(session.rig, session.control_field, truth_frames(session),
                TrackerConfig(sigma_px=0.5, loss="linear"))
    ok = res.frames[res.frames["status"] != STATUS_LOST]
    assert len(ok) == len(res.frames) == 400
    truth = frame_to_poses(session.ground_truth.poses.iloc[ok.index])
    err = pose_difference(frame_to_poses(ok), truth)
    nees = np.array([e @ np.linalg.solve(covariance_from_row(r), e) for e, (_, r) in zip(err, ok.iterrows())])
    # mean of n chi-square(6) values: 6 +- 3 standard errors
    assert abs(nees.mean() - 6.0) < 3.0 * np.sqrt(12.0 / len(nees)), nees.mean()


def test_total_occlusion_is_reported_as_lost_and_recovered():
    motion = FreeHand(default_pose(), seed=5, amplitude_deg=5.0, amplitude_mm=150.0)
    cfg = CaptureConfig(frame_rate_hz=20.0, pixel_sigma_px=0.3,
                        occlusions=[{"camera": "all", "first_frame": 30, "n_frames": 10}])
    session = simulate_motion(motion, 4.0, cfg=cfg)
    frames = truth_frames(session)
    for fi in frames:                      # unlabelled after the first frame: recovery must match
        if fi.frame > 0:
            fi.led_id = None
    res = track(session.rig, session.control_field, frames, TrackerConfig())
    st = res.frames["status"].astype(str).to_numpy()
    assert np.all(st[30:40] == STATUS_LOST)
    assert np.isnan(res.frames.loc[30:39, ["x_mm", "qw"]].to_numpy()).all()
    assert st[40:43].tolist().count("reinitialized") == 1 and np.all(st[43:] == "tracked")
    assert res.wrong_pose_frames == 0


def test_spurious_spots_never_give_an_accepted_wrong_match_when_static():
    session = simulate_static(cfg=CaptureConfig(n_frames=200, spurious_per_camera=1.8, pixel_sigma_px=0.5,
                                                dropout_probability=0.1))
    n_spots = session.detections.groupby("frame").size().mean()
    assert session.detections["led_id"].isna().mean() > 0.09        # about 10 % of the spots are spurious
    res = track(session.rig, session.control_field, truth_frames(session), TrackerConfig())
    assert res.lost_frames == 0 and res.wrong_pose_frames == 0 and n_spots > 50


def test_labelled_mode_uses_the_ids():
    session = simulate_static(cfg=CaptureConfig(n_frames=20, spurious_per_camera=2.0))
    res = track(session.rig, session.control_field, truth_frames(session), TrackerConfig(use_labels=True))
    assert res.lost_frames == 0 and res.mismatched_frames == 0


@pytest.mark.slow
def test_memory_stays_bounded_when_streaming_a_long_detection_file(tmp_path):
    motion = FreeHand(default_pose(), seed=1, amplitude_deg=4.0, amplitude_mm=100.0)
    session = simulate_motion(motion, 125.0, cfg=CaptureConfig(frame_rate_hz=20.0, pixel_sigma_px=0.3))
    path = tmp_path / "detections.csv"
    write_detections(path, session.detections)
    n_rows = len(session.detections)
    del session

    def peak(max_frames):
        tracemalloc.start()
        chunks = iter_detection_frames(path, chunksize=5000)
        frames = (f for f in frames_from_detections(chunks, rig) if f.frame < max_frames)
        res = track(rig, field, frames, TrackerConfig())
        p = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        return p, res

    from rigval.simulate.scene import make_scene
    scene = make_scene()
    rig, field = scene.rig, scene.control_field
    p1, r1 = peak(500)
    p5, r5 = peak(2500)
    assert len(r5.frames) == 2500 and r5.lost_frames == 0 and n_rows > 150_000
    # 2000 more frames add their records (about 0.5 kB each) and nothing that scales with the file
    assert p5 - p1 < 2000 * 1500, (p1, p5)
    assert p5 < 40e6, p5


@pytest.mark.slow
def test_tracking_from_images_goes_through_roi_spot_extraction():
    from rigval.estimator.tracking.tracker import FrameInput
    from rigval.geometry import perturb_pose
    motion = FreeHand(default_pose(), seed=4, amplitude_deg=3.0, amplitude_mm=80.0)
    cfg = CaptureConfig(frame_rate_hz=20.0, pixel_sigma_px=0.05, render_frames=6, exposure_s=0.004)
    session = simulate_motion(motion, 0.3, cfg=cfg)
    truth = frame_to_poses(session.ground_truth.poses)
    frames = [FrameInput(f, f / 20.0, images={k: session.images[(f, n)] for k, n in enumerate(session.rig.names)})
              for f in range(6)]
    prior = perturb_pose(truth[0], np.r_[np.radians([0.5, -0.5, 1.0]), [30.0, -20.0, 10.0]])
    res = track(session.rig, session.control_field, frames, TrackerConfig(), prior_pose=prior)
    assert res.lost_frames == 0
    err = pose_difference(frame_to_poses(res.frames), truth)
    std = res.frames[["std_rx_deg", "std_ry_deg", "std_rz_deg", "std_x_mm", "std_y_mm", "std_z_mm"]].to_numpy()
    assert np.all(np.abs(err) < 5 * std + 1e-3), (err, std)
    assert res.frames["n_matches"].min() > 50


@pytest.mark.slow
def test_track_command_counts_wrong_pairs_on_a_synthetic_session(tmp_path):
    """rigval track fills n_wrong / n_wrong_accepted from the session's ground truth (the paper's count)."""
    import json
    import subprocess
    import sys
    import pandas as pd
    run = lambda *a: subprocess.run([sys.executable, "-m", "rigval", *map(str, a)], capture_output=True, text=True)
    s = tmp_path / "rot"
    assert run("simulate", s, "--motion", "rotary_table", "--omega", 50, "--rate", 5, "--frames", 30,
               "--unlabelled").returncode == 0
    mismatched = []
    for flag in ([], ["--no-prediction"]):
        out = tmp_path / f"track{len(flag)}.csv"
        r = run("track", s, "--out", out, "--json", *flag)
        assert r.returncode == 0, r.stderr
        summary = json.loads(r.stdout)
        t = pd.read_csv(out)
        assert t["n_wrong"].notna().all() and t["n_wrong_accepted"].notna().all()
        assert summary["mismatched_frames"] == int((t["n_wrong"] > 0).sum())
        mismatched.append(summary["mismatched_frames"])
    assert mismatched[1] > mismatched[0] + 5, mismatched          # 50 deg/s at 5 Hz: the paper's Table 3 case


def _within(rng, tol_deg, tol_mm):
    """A left perturbation drawn uniformly inside the ball of tol_deg and the ball of tol_mm."""
    def ball(radius):
        d = rng.normal(size=3)
        return d / np.linalg.norm(d) * radius * rng.uniform() ** (1 / 3)
    return np.r_[ball(np.radians(tol_deg)), ball(tol_mm)]


@pytest.mark.slow
def test_acquisition_from_priors_within_the_documented_tolerance_never_accepts_a_wrong_pose():
    """1000 unlabelled frames (spurious spots, dropouts), each acquired from a prior drawn inside the documented
    tolerance (5 deg, 100 mm; docs/formats.md): >= 99 % acquire, none with a wrong pair or an error beyond 5 of its
    reported std. Labelled frames acquire with no prior at all."""
    from rigval.estimator.tracking.tracker import STATUS_INITIALIZED, STATUSES, Tracker
    from rigval.geometry import perturb_pose
    session = simulate_static(cfg=CaptureConfig(n_frames=1000, spurious_per_camera=1.5, pixel_sigma_px=1.2, seed=8))
    frames = truth_frames(session)
    truth = frame_to_poses(session.ground_truth.poses)
    rng = np.random.default_rng(9)
    acquired, wrong = 0, 0
    std_cols = [f"std_{p}" for p in ("rx_deg", "ry_deg", "rz_deg", "x_mm", "y_mm", "z_mm")]
    for i, fi in enumerate(frames):
        labels, fi.led_id = fi.led_id, None
        tracker = Tracker(session.rig, session.control_field, TrackerConfig(),
                          prior_pose=perturb_pose(truth[i], _within(rng, 5.0, 100.0)))
        rec = tracker.step(fi)
        if STATUSES[rec["status"]] == STATUS_LOST:
            continue
        acquired += 1
        err = pose_difference(tracker.poses[-1], truth[i])
        wrong += rec["n_wrong_accepted"] > 0 or np.any(np.abs(err) > 5 * np.array([rec[c] for c in std_cols]))
        if i < 20:                              # the same frame with its labels and no prior
            fi.led_id = labels
            rec = Tracker(session.rig, session.control_field, TrackerConfig()).step(fi)
            assert STATUSES[rec["status"]] == STATUS_INITIALIZED and rec["n_wrong_accepted"] == 0
    assert wrong == 0
    assert acquired >= 990, acquired


@dataclass
class _ChangingTable(RotaryTable):
    """A rotary table at constant speed from t = 0 that keeps on, stops or turns back at ``change_s``."""
    change_s: float = 1e9
    after: str = "steady"

    def angle_deg(self, t):
        t = np.asarray(t, float)
        a, a_change = self.omega_deg_s * t, self.omega_deg_s * self.change_s
        if self.after == "stop":
            return np.where(t < self.change_s, a, a_change)
        if self.after == "reverse":
            return np.where(t < self.change_s, a, 2 * a_change - a)
        return a


@pytest.mark.slow
@pytest.mark.parametrize("omega", [20.0, 50.0])
@pytest.mark.parametrize("after", ["steady", "stop", "reverse"])
def test_reacquisition_after_dark_frames_at_the_operating_speeds(omega, after):
    """The table turns at 20 or 50 deg/s from the first frame, at the operating-speed protocol's 5 Hz, and all
    cameras go dark for 2, 5 or 10 frames (the table keeps on, stops, or turns back half-way through). Spots are
    unlabelled after frame 0. Steady motion is reacquired within 3 frames of the light returning; a stop or a
    reversal is reacquired or reported lost; no frame ever gets a wrong pose."""
    for dark in (2, 5, 10):
        first = 15
        centre = (default_pose()[0, 3] + 300.0, default_pose()[1, 3], 0.0)
        motion = _ChangingTable(default_pose(), omega_deg_s=omega, acceleration_deg_s2=0.0, axis_point_mm=centre,
                                change_s=(first + dark / 2) / 5.0, after=after)
        cfg = CaptureConfig(frame_rate_hz=5.0, pixel_sigma_px=0.3, time_jitter_s=0.001, seed=int(omega) + dark,
                            occlusions=[{"camera": "all", "first_frame": first, "n_frames": dark}])
        session = simulate_motion(motion, 8.0, cfg=cfg)
        frames = truth_frames(session)
        for fi in frames[1:]:
            fi.led_id = None
        res = track(session.rig, session.control_field, frames, TrackerConfig())
        status = res.frames["status"].astype(str).to_numpy()
        assert res.wrong_pose_frames == 0, (dark, res.wrong_pose_frames)
        assert np.all(status[first:first + dark] == STATUS_LOST)
        ok = res.frames[res.frames["status"] != STATUS_LOST]
        err = pose_difference(frame_to_poses(ok), frame_to_poses(session.ground_truth.poses.iloc[ok.index]))
        std = ok[[f"std_{p}" for p in ("rx_deg", "ry_deg", "rz_deg", "x_mm", "y_mm", "z_mm")]].to_numpy()
        assert np.all(np.abs(err) <= 5 * std), dark
        if after == "steady":
            back = status[first + dark:]
            assert "lost" not in back[3:].tolist() and (back[:3] != STATUS_LOST).any(), (dark, back)
            assert np.all(status[:first] != STATUS_LOST), status[:first]


def test_spot_weights_carry_each_spots_uncertainty_into_the_pose():
    """Spots of two qualities (0.05 and 0.8 px, stated per spot, as the spot fit states them) on noise-free
    detections: weighing each spot by its stated uncertainty (``spot_weights``) gives a position error well
    below unit weights, and its reported std matches the actual error spread (within 30 %, 60 frames)."""
    from rigval.estimator.tracking.tracker import FrameInput
    session = simulate_static(cfg=CaptureConfig(n_frames=60, pixel_sigma_px=1e-6, seed=13))
    truth = frame_to_poses(session.ground_truth.poses)
    rng = np.random.default_rng(14)
    frames = []
    for fi in truth_frames(session):
        sig = np.where(rng.random(len(fi.uv)) < 0.5, 0.05, 0.8)
        frames.append(FrameInput(fi.frame, fi.time_s, fi.camera_index, fi.uv + rng.normal(size=fi.uv.shape)
                                 * sig[:, None], fi.led_id, fi.true_led_id, uv_sigma=sig))
    errors, stds = {}, {}
    for weights in (False, True):
        res = track(session.rig, session.control_field, frames,
                    TrackerConfig(spot_weights=weights, use_labels=True, loss="linear"))
        ok = res.frames["status"] != STATUS_LOST
        assert ok.all()
        errors[weights] = pose_difference(frame_to_poses(res.frames), truth)[:, 3:]
        stds[weights] = res.frames[["std_x_mm", "std_y_mm", "std_z_mm"]].to_numpy()
    rms = {w: np.sqrt(np.mean(e ** 2, axis=0)) for w, e in errors.items()}
    assert np.all(rms[True] < 0.6 * rms[False]), (rms[True], rms[False])
    ratio = np.sqrt(np.mean(stds[True] ** 2, axis=0)) / rms[True]
    assert np.all(np.abs(ratio - 1.0) < 0.3), ratio
