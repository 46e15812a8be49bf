"""Which camera moved, on scenes projected with OpenCV alone (cv2.projectPoints of the default rig and LED
layout, normal spot noise): the extrinsic adjustment against the truth and the per-camera test's verdicts."""

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from rigval.estimator.calibration.extrinsics import adjust_extrinsics, apply_changes, resect_stations, station_observations
from rigval.estimator.pose.resection import resect
from rigval.metrology.camera_check import CONSISTENT, MOVED, NOT_CHECKED, check_cameras

from opencv_stations import opencv_capture, swap_labels

TURNED = {1: [0.05, 0.0, 0.0, 0.0, 0.0, 0.0]}          # cam1 turned 0.05 deg about the rig's x axis
SHIFTED = {3: [0.0, 0.0, 0.0, 0.5, 0.0, 0.0]}          # cam3's centre moved 0.5 mm along x


def _observed(rig, field, det, stations):
    """The stations' mean spots and each station resected with the rig as stated (the start values)."""
    obs = station_observations(det, rig, field, stations)
    return obs, resect_stations(rig, field, obs)


def test_a_turned_and_a_shifted_camera_are_named_and_no_other_and_a_nominal_rig_names_none():
    """cam1 really turned 0.05 deg and cam3 moved 0.5 mm (the rig file nominal): over 10 seeds the check names
    exactly those two, with the changes' U covering the truth at its 95 %; a nominal rig names no camera in at
    least 9 of 10 seeds (1 % family-wise per round)."""
    outside = checked = 0
    nominal_alarms = 0
    for seed in range(10):
        rig, field, det, stations, truth = opencv_capture(300 + seed, {**TURNED, **SHIFTED})
        check = check_cameras(rig, field, *_observed(rig, field, det, stations))
        assert sorted(check.moved) == ["cam1", "cam3"], (seed, check.table)
        table = check.table.set_index("camera")
        assert list(table["outcome"]) == [CONSISTENT, MOVED, CONSISTENT, MOVED]
        for name, col in (("cam1", "rx_deg"), ("cam3", "dx_mm")):
            k = int(name[-1])
            for j, c in enumerate(("rx_deg", "ry_deg", "rz_deg", "dx_mm", "dy_mm", "dz_mm")):
                checked += 1
                outside += abs(table.loc[name, c] - truth[k, j]) > table.loc[name, f"U_{c}"]
            assert table.loc[name, col] == pytest.approx(truth[k, 0 if col == "rx_deg" else 3],
                                                         abs=table.loc[name, f"U_{col}"] * 1.5)
        rig, field, det, stations, _ = opencv_capture(500 + seed, {})
        nominal_alarms += bool(check_cameras(rig, field, *_observed(rig, field, det, stations)).moved)
    assert outside <= stats.binom.isf(0.001, checked, 0.05), (outside, checked)
    assert nominal_alarms <= 1, nominal_alarms


@pytest.mark.slow
def test_the_changes_covariance_is_right_over_50_seeds():
    """The adjustment with the two changed cameras freed, on 50 seeds of 5 frames per station: the 95 %
    intervals of the 12 changed parameters cover the truth at 95 % within the binomial's 99.9 % limits, and
    the NEES summed over the seeds lies in its chi-square band (99 %): the covariance is neither optimistic
    nor pessimistic."""
    nees, covered, n = 0.0, 0, 0
    for seed in range(50):
        rig, field, det, stations, truth = opencv_capture(100 + seed, {**TURNED, **SHIFTED}, n_frames=5)
        obs, T0 = _observed(rig, field, det, stations)
        adj = adjust_extrinsics(rig, field, obs, T0, free=[1, 3])
        assert adj.converged
        k = stats.t.ppf(0.975, adj.dof)
        for c in (1, 3):
            e = adj.delta[c] - truth[c]
            Q = adj.camera_covariance(c)
            nees += float(e @ np.linalg.solve(Q, e))
            covered += int(np.sum(np.abs(e) <= k * np.sqrt(np.diag(Q))))
            n += 6
    lo, hi = stats.binom.ppf(0.0005, n, 0.95), stats.binom.isf(0.0005, n, 0.95)
    assert lo <= covered <= hi, (covered, n, lo, hi)
    band = stats.chi2.ppf([0.005, 0.995], n)
    assert band[0] <= nees <= band[1], (nees, band)


def test_the_adjustment_starts_away_from_the_truth_and_converges_to_the_cameras_own_resection():
    """One station, every camera but cam0 held: cam0's estimated extrinsic equals what its own
    single-camera view gives (OpenCV's solvePnP, refined with LM, composed with the station pose that
    cam1..cam3 alone resect), to 1e-3 deg and 0.05 mm; the start was the stated extrinsic, 0.2 deg off."""
    import cv2
    from rigval.geometry.transforms import invert_transform, matrix_to_rotvec
    changed = {0: [0.2, -0.1, 0.05, 1.0, -2.0, 0.5]}
    rig, field, det, stations, truth = opencv_capture(7, changed, n_stations=1, n_frames=20, sigma_px=0.05)
    obs, T0 = _observed(rig, field, det, stations)
    adj = adjust_extrinsics(rig, field, obs, T0, free=[0], sigma_known=False)
    others = obs.camera != 0
    T_world_rig = resect(rig, obs.camera[others], obs.uv[others], field.xyz[obs.led[others]]).T_world_rig
    mine = obs.camera == 0
    cam = rig.cameras[0]
    ok, rvec, tvec = cv2.solvePnP(field.xyz[obs.led[mine]], obs.uv[mine], cam.K, cam.dist8,
                                  flags=cv2.SOLVEPNP_ITERATIVE)
    rvec, tvec = cv2.solvePnPRefineLM(field.xyz[obs.led[mine]], obs.uv[mine], cam.K, cam.dist8, rvec, tvec)
    T_cam_world = np.eye(4)
    T_cam_world[:3, :3], T_cam_world[:3, 3] = cv2.Rodrigues(rvec)[0], tvec.ravel()
    T_rig_cam_pnp = invert_transform(T_world_rig) @ invert_transform(T_cam_world)
    T_adj = adj.T_rig_cam(rig)[0]
    assert np.degrees(np.linalg.norm(matrix_to_rotvec(T_adj[:3, :3] @ T_rig_cam_pnp[:3, :3].T))) < 1e-3
    assert np.linalg.norm(T_adj[:3, 3] - T_rig_cam_pnp[:3, 3]) < 0.05
    assert np.abs(adj.delta[0] - truth[0]).max() < 0.5            # it moved from the stated towards the truth


def test_a_camera_with_too_few_spots_is_not_checked():
    """A camera that saw 5 spot centres over the capture (fewer than 8) is stated as not checked, never as
    consistent or moved."""
    rig, field, det, stations, _ = opencv_capture(9, {}, n_frames=1)
    cam2 = np.flatnonzero((det["camera"] == "cam2").to_numpy())
    det = det.drop(index=det.index[cam2[5:]])
    check = check_cameras(rig, field, *_observed(rig, field, det, stations))
    assert check.table.set_index("camera").loc["cam2", "outcome"] == NOT_CHECKED
    assert "cam2" not in check.moved and set(check.table["outcome"]) <= {CONSISTENT, NOT_CHECKED}
    # a capture without labels gives nothing to adjust: every camera is not checked, nothing raised
    unlabelled = check_cameras(rig, field, station_observations(det.drop(columns=["led_id"]), rig, field, stations),
                               np.tile(np.eye(4), (len(stations), 1, 1)))
    assert set(unlabelled.table["outcome"]) == {NOT_CHECKED} and unlabelled.moved == []


def _session_folder(folder, rig, field, det, stations, session_id):
    from rigval.io.session import Session, write_session
    meta = {"session_id": session_id, "stations": stations.to_dict(orient="records")}
    return write_session(folder, Session(meta, rig, field, det))


def test_recalibrate_recovers_the_moved_cameras_and_the_new_rig_file_holds_on_a_capture_it_was_not_computed_from(
        tmp_path, capsys):
    """rigval recalibrate on an OpenCV-projected capture (cam1 turned 0.05 deg, cam3 moved 0.5 mm, the rig file
    nominal) finds both by the camera check, recovers each change within its U and writes a new rig file (new
    calibration_id, its parent, the method, the covariance of both). On a held-out capture of the same rig
    (another seed and stations) the camera check with the new file finds every camera consistent, while with the
    old file it names cam1 and cam3. A nominal capture writes nothing; a camera named that does not exist,
    and one that saw too few spots, are refused by name."""
    from rigval.cli import main
    from rigval.io.rig_file import read_rig
    rig, field, det, stations, truth = opencv_capture(41, {**TURNED, **SHIFTED})
    folder = _session_folder(tmp_path / "capture", rig, field, det, stations, "RECAL-1")
    out = tmp_path / "rig-new.yaml"
    assert main(["recalibrate", str(folder), "--out", str(out)]) == 0
    assert "cam1: turned" in capsys.readouterr().out
    new = read_rig(out)
    assert new.metadata["parent_calibration_id"] == rig.calibration_id and new.calibration_id != rig.calibration_id
    assert "recalibrate" in new.metadata["method"] and sorted(new.metadata["extrinsic_covariance"]) == ["cam1", "cam3"]
    from rigval.estimator.calibration.extrinsics import apply_changes
    T_true = apply_changes(rig.T_rig_cam, truth)
    from rigval.geometry.transforms import matrix_to_rotvec
    for k in (1, 3):
        Q = np.asarray(new.metadata["extrinsic_covariance"][rig.names[k]])
        U = 1.96 * np.sqrt(np.diag(Q))
        rot = np.degrees(matrix_to_rotvec(new.T_rig_cam[k][:3, :3] @ T_true[k][:3, :3].T))
        shift = new.T_rig_cam[k][:3, 3] - T_true[k][:3, 3]
        assert np.all(np.abs(rot) <= 1.5 * U[:3]) and np.all(np.abs(shift) <= 1.5 * U[3:]), (k, rot, shift, U)
    for k in (0, 2):                                                 # the held cameras: untouched
        assert np.allclose(new.T_rig_cam[k], rig.T_rig_cam[k], rtol=0, atol=1e-12)
    # judged on a capture it was not computed from
    _, _, det2, stations2, _ = opencv_capture(42, {**TURNED, **SHIFTED})
    assert check_cameras(new, field, *_observed(new, field, det2, stations2)).moved == []
    assert sorted(check_cameras(rig, field, *_observed(rig, field, det2, stations2)).moved) == ["cam1", "cam3"]
    # a nominal capture: nothing to recalibrate, nothing written
    _, _, det3, stations3, _ = opencv_capture(43, {})
    nominal = _session_folder(tmp_path / "nominal", rig, field, det3, stations3, "RECAL-0")
    assert main(["recalibrate", str(nominal), "--out", str(tmp_path / "none.yaml")]) == 0
    assert not (tmp_path / "none.yaml").exists() and "nothing to recalibrate" in capsys.readouterr().out
    assert main(["recalibrate", str(nominal), "--out", str(tmp_path / "x.yaml"), "--free", "cam9"]) == 2
    assert "unknown camera 'cam9'" in capsys.readouterr().err and not (tmp_path / "x.yaml").exists()
    few = det3[~((det3["camera"] == "cam2") & (det3.groupby("camera").cumcount() >= 5))]
    sparse = _session_folder(tmp_path / "sparse", rig, field, few, stations3, "RECAL-2")
    assert main(["recalibrate", str(sparse), "--out", str(tmp_path / "y.yaml"), "--free", "cam2"]) == 2
    err = capsys.readouterr().err
    assert "camera 'cam2' saw 5 spot centres" in err and not (tmp_path / "y.yaml").exists()


def test_two_swapped_labels_hide_a_moved_camera_unless_the_check_snoops_them_out():
    """cam3 really moved 0.5 mm, and two LEDs' labels swapped in cam1's spots at one station: without snooping
    the inflated variance factor hides cam3 (no camera named); the check as run removes exactly those two
    station-mean spot centres, says so, and names cam3 alone. With the labels right it removes nothing."""
    from rigval.metrology.camera_check import check_notes
    rig, field, det, stations, _ = opencv_capture(41, SHIFTED)
    swapped, (a, b), _ = swap_labels(det, stations, "cam1", 2)
    obs, T0 = _observed(rig, field, swapped, stations)
    assert check_cameras(rig, field, obs, T0, robust=False).moved == []
    check = check_cameras(rig, field, obs, T0)
    assert check.moved == ["cam3"] and sorted(check.removed) == sorted([("S3", "cam1", a), ("S3", "cam1", b)])
    assert any("left out of the camera check" in n and f"cam1 LED {a} at station S3" in n for n in check_notes(check))
    clean = check_cameras(rig, field, *_observed(rig, field, det, stations))
    assert clean.moved == ["cam3"] and clean.removed == []
