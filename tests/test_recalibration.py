"""The recalibration's bundle adjustment on still stations projected with OpenCV alone: intrinsics on request
against the truth, the capture that cannot determine a parameter refused by name, data snooping of wrong
labels, the control field's coordinates as observations (NEES over seeds), several sessions at once, and the
intrinsic Jacobian against cv2.projectPoints'."""

import dataclasses
import re

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from rigval.estimator.calibration.extrinsics import observation_jacobians, adjust_calibration, resect_stations, station_observations
from rigval.geometry.rig import ControlField
from rigval.geometry.transforms import matrix_to_rotvec

from opencv_stations import opencv_capture, swap_labels

TURNED = {1: [0.05, 0.0, 0.0, 0.0, 0.0, 0.0]}          # cam1 turned 0.05 deg about the rig's x axis
SHIFTED = {3: [0.0, 0.0, 0.0, 0.5, 0.0, 0.0]}          # cam3's centre moved 0.5 mm along x
INTRINSIC_CHANGE = {"fx": 4.0, "fy": 3.0, "cx": 3.0, "cy": -2.0}     # cam2's real intrinsics, px off its file's


def _really(rig, camera, change):
    cam = rig.cameras[camera]
    return {camera: dataclasses.replace(cam, **{n: getattr(cam, n) + v for n, v in change.items()})}


def _folder(path, rig, field, det, stations, session_id):
    from rigval.io.session import Session, write_session
    meta = {"session_id": session_id, "stations": stations.to_dict(orient="records")}
    return write_session(path, Session(meta, rig, field, det))


def _observed(rig, field, det, stations):
    obs = station_observations(det, rig, field, stations)
    return obs, resect_stations(rig, field, obs)


def test_the_intrinsic_jacobian_is_opencvs():
    """d uv / d (fx, fy, cx, cy, k1, k2, p1, p2) and d uv / d X of the adjustment equal cv2.projectPoints'
    Jacobian (dpdf, dpdc, dpddist, dpdt) at points in front of a distorted camera."""
    import cv2
    from rigval.estimator.calibration.extrinsics import StationObservations
    from rigval.simulate.scene import make_scene
    rig = make_scene().rig
    cam = rig.cameras[0]
    rng = np.random.default_rng(3)
    X = np.c_[rng.uniform(-1500, 1500, (40, 2)), rng.uniform(2500, 6000, 40)]
    n = len(X)
    obs = StationObservations(np.zeros(n, int), np.zeros(n, int), np.arange(n), np.zeros((n, 2)), np.ones(n),
                              np.ones(n, int), ["S"], np.ones(rig.n_cameras))
    f, c, d = (np.array(a) for a in rig.per_camera_arrays())
    eye = np.repeat(np.eye(4)[None], rig.n_cameras, axis=0)
    uv, _, _, J_point, J_intr = observation_jacobians(X, obs, np.eye(4)[None], eye, f, c, d)
    ref, jac = cv2.projectPoints(X, np.zeros(3), np.zeros(3), cam.K, cam.dist8)
    jac = jac.reshape(n, 2, -1)                      # rvec 3, tvec 3, f 2, c 2, distortion (k1 k2 p1 p2 k3 ...)
    assert np.allclose(uv, ref.reshape(-1, 2), rtol=0, atol=1e-9)
    assert np.allclose(J_intr[:, :, :2], jac[:, :, 6:8], rtol=1e-9, atol=1e-9)
    assert np.allclose(J_intr[:, :, 2:4], jac[:, :, 8:10], rtol=1e-9, atol=1e-9)
    assert np.allclose(J_intr[:, :, 4:8], jac[:, :, 10:14], rtol=1e-7, atol=1e-7)
    assert np.allclose(J_point, jac[:, :, 3:6], rtol=1e-9, atol=1e-9)


def test_intrinsics_on_request_are_recovered_within_U_and_the_new_file_holds_on_a_capture_it_was_not_computed_from(
        tmp_path, capsys):
    """cam2 really has focal lengths and principal point 2-4 px off its file's and cam1 is turned 0.05 deg:
    rigval recalibrate --free cam1 --intrinsics cam2 on two sessions at once recovers cam2's fx, fy, cx, cy
    (inside their 99 % ellipsoid; the 95 % intervals' coverage is tested over 50 seeds below) and cam1's
    rotation within their U, records their covariance in the new rig file and writes the calibration
    report (HTML, and PDF/A on request). On a held-out capture the camera check with the new file finds every
    camera consistent."""
    from rigval.cli import main
    from rigval.io.rig_file import read_rig
    from rigval.metrology.camera_check import check_cameras
    from rigval.estimator.calibration.extrinsics import apply_changes
    rig0 = opencv_capture(0, {}, n_stations=1, n_frames=1)[0]
    true_cams = _really(rig0, 2, INTRINSIC_CHANGE)
    rig, field, det, stations, truth = opencv_capture(51, TURNED, true_cameras=true_cams)
    _, _, det_b, stations_b, _ = opencv_capture(52, TURNED, n_stations=4, true_cameras=true_cams)
    a = _folder(tmp_path / "a", rig, field, det, stations, "CAL-A")
    b = _folder(tmp_path / "b", rig, field, det_b, stations_b, "CAL-B")
    out = tmp_path / "rig-new.yaml"
    assert main(["recalibrate", str(a), str(b), "--out", str(out), "--free", "cam1", "--intrinsics", "cam2",
                 "--pdf", str(tmp_path / "report.pdf")]) == 0
    text = capsys.readouterr().out
    assert "cam2: fx" in text and "calibration report" in text
    new = read_rig(out)
    cov = new.metadata["intrinsic_covariance"]["cam2"]
    assert cov["parameters"] == ["fx", "fy", "cx", "cy"]
    Q = np.asarray(cov["covariance"])
    U = 1.96 * np.sqrt(np.diag(Q))                                  # k: the redundancy is in the thousands
    e = np.array([getattr(new.cameras[2], n) - getattr(true_cams[2], n) for n in INTRINSIC_CHANGE])
    assert e @ np.linalg.solve(Q, e) <= stats.chi2.ppf(0.99, 4) and np.all(np.abs(e) <= 1.5 * U), (e, U)
    assert np.all(U < 0.1 * np.abs(list(INTRINSIC_CHANGE.values())))       # the changes are resolved
    T_true = apply_changes(rig.T_rig_cam, truth)
    rot = np.degrees(matrix_to_rotvec(new.T_rig_cam[1][:3, :3] @ T_true[1][:3, :3].T))
    U1 = 1.96 * np.sqrt(np.diag(new.metadata["extrinsic_covariance"]["cam1"]))
    assert np.all(np.abs(rot) <= 1.5 * U1[:3]), (rot, U1)
    for c in (0, 3):
        a, b = new.cameras[c], rig.cameras[c]
        assert (a.fx, a.fy, a.cx, a.cy) == (b.fx, b.fy, b.cx, b.cy) and np.array_equal(a.distortion, b.distortion)
        assert np.allclose(new.T_rig_cam[c], rig.T_rig_cam[c], rtol=0, atol=1e-12)
    report = (tmp_path / "rig-new-report.html").read_text()
    assert new.calibration_id in report and "12 still stations" in report and "fx" in report
    from pypdf import PdfReader
    pdf = PdfReader(str(tmp_path / "report.pdf"))
    text = " ".join(" ".join(p.extract_text() for p in pdf.pages).split())
    assert f"Calibration report {new.calibration_id}" in text and "Correlations above 0.9" in text
    xmp = pdf.xmp_metadata.stream.get_data().decode("utf-8")
    assert 'pdfaid:part="3"' in xmp and 'pdfaid:conformance="B"' in xmp                  # PDF/A-3b
    # judged on a capture it was not computed from
    _, _, det2, stations2, _ = opencv_capture(53, TURNED, true_cameras=true_cams)
    assert check_cameras(new, field, *_observed(new, field, det2, stations2)).moved == []
    assert "cam1" in check_cameras(rig, field, *_observed(rig, field, det2, stations2)).moved


def _ceiling_only(det, field, camera):
    """The spots of ``camera`` limited to the ceiling's LEDs: a plane."""
    on_ceiling = np.abs(field.xyz[field.indices(det["led_id"].to_numpy()), 2] - field.xyz[:, 2].max()) < 1.0
    return det[~((det["camera"] == camera).to_numpy() & ~on_ceiling)]


def test_a_single_station_that_shows_a_camera_one_plane_is_refused_naming_the_parameters_it_cannot_determine(
        tmp_path, capsys):
    """One still station where cam2 sees only ceiling LEDs (5, one plane): its extrinsics alone are determined
    and recalibrated, but with its intrinsics too the pose and focal length trade against each other
    (a single view of a plane), so the recalibration is refused naming cam2's parameters and nothing is
    written; eight stations at other orientations determine them all."""
    from rigval.cli import main
    rig, field, det, stations, _ = opencv_capture(61, {2: [0.05, 0, 0, 0, 0, 0]}, n_stations=1)
    single = _folder(tmp_path / "one", rig, field, _ceiling_only(det, field, "cam2"), stations, "ONE")
    refused = tmp_path / "refused.yaml"
    assert main(["recalibrate", str(single), "--out", str(refused), "--free", "cam2", "--intrinsics", "cam2"]) == 2
    err = capsys.readouterr().err
    assert "does not determine" in err and re.search(r"cam2's f[xy] ", err) and re.search(r"cam2's d[xyz]_mm", err), err
    assert not re.search(r"cam[013]'s", err), err
    assert "Traceback" not in err and not refused.exists() and not (tmp_path / "refused-report.html").exists()
    assert main(["recalibrate", str(single), "--out", str(tmp_path / "ext.yaml"), "--free", "cam2"]) == 0
    rig8, field8, det8, stations8, _ = opencv_capture(62, {2: [0.05, 0, 0, 0, 0, 0]}, n_stations=8)
    eight = _folder(tmp_path / "eight", rig8, field8, _ceiling_only(det8, field8, "cam2"), stations8, "EIGHT")
    assert main(["recalibrate", str(eight), "--out", str(tmp_path / "all.yaml"), "--free", "cam2",
                 "--intrinsics", "cam2"]) == 0


def test_wrong_labels_at_a_station_are_removed_by_snooping_and_the_fit_is_the_one_without_them():
    """Two LEDs' labels swapped in cam1's spots at one station: without snooping cam1's change is pulled by
    tens of mm; with it exactly those two spot centres are removed and the change equals, well within its U,
    the fit on the capture without them."""
    rig, field, det, stations, truth = opencv_capture(41, TURNED)
    swapped, (a, b), swapped_rows = swap_labels(det, stations, "cam1", 2)
    obs, T0 = _observed(rig, field, swapped, stations)
    plain = adjust_calibration(rig, field, obs, T0, [1], field_observed=True)
    robust = adjust_calibration(rig, field, obs, T0, [1], field_observed=True, robust=True)
    clean = adjust_calibration(rig, field, *_observed(rig, field, det[~swapped_rows], stations), [1],
                               field_observed=True)
    U = 1.96 * robust.standard_uncertainty()
    assert np.abs(plain.delta[1] - truth[1])[3:].max() > 10.0
    removed = {(robust_st, field.ids[led]) for robust_st, led in zip(obs.station[robust.outliers], obs.led[robust.outliers])}
    assert removed == {(2, a), (2, b)}
    assert np.all(np.abs(robust.delta[1] - clean.delta[1]) <= 0.1 * U)
    assert np.all(np.abs(robust.delta[1] - truth[1]) <= 1.5 * U)


@pytest.mark.slow
def test_the_control_fields_survey_error_enters_the_covariance_when_its_coordinates_are_observations():
    """LEDs really off their surveyed coordinates by their stated sigma (0.5 mm): over 50 seeds the NEES of
    cam1's and cam3's extrinsic changes (12 dof) is within its chi-square band with the field's coordinates as
    observations, and far beyond it with them taken as exact."""
    from rigval.simulate.scene import make_scene
    surveyed = make_scene().control_field
    field = ControlField(surveyed.ids, surveyed.xyz, np.full(surveyed.xyz.shape, 0.5))
    nees = {True: [], False: []}
    for seed in range(50):
        true_xyz = surveyed.xyz + np.random.default_rng(1000 + seed).normal(0.0, 0.5, surveyed.xyz.shape)
        rig, _, det, stations, truth = opencv_capture(seed, {**TURNED, **SHIFTED}, true_xyz=true_xyz)
        obs, T0 = _observed(rig, field, det, stations)
        for observed in (True, False):
            adj = adjust_calibration(rig, field, obs, T0, [1, 3], field_observed=observed, sigma_known=True)
            e = np.r_[adj.delta[1] - truth[1], adj.delta[3] - truth[3]]
            nees[observed].append(float(e @ np.linalg.solve(adj.covariance, e)))
    lo, hi = stats.chi2.ppf([0.005, 0.995], 12 * 50) / 50
    assert lo <= np.mean(nees[True]) <= hi, np.mean(nees[True])
    assert np.mean(nees[False]) > 3 * hi, np.mean(nees[False])


@pytest.mark.slow
def test_the_intrinsics_95_percent_intervals_cover_the_truth_over_50_seeds():
    """cam2's real fx, fy, cx, cy 2-4 px off its file's, recalibrated with cam1's extrinsics: over 50 seeds
    each 95 % interval covers the truth within the binomial limits (99 %), and the NEES of the four is within
    its chi-square band."""
    rig0 = opencv_capture(0, {}, n_stations=1, n_frames=1)[0]
    true_cams = _really(rig0, 2, INTRINSIC_CHANGE)
    want = np.array([getattr(true_cams[2], n) for n in INTRINSIC_CHANGE])
    covered, nees = np.zeros(4), []
    for seed in range(50):
        rig, field, det, stations, _ = opencv_capture(100 + seed, TURNED, true_cameras=true_cams)
        adj = adjust_calibration(rig, field, *_observed(rig, field, det, stations), [1],
                                 {2: ("focal", "principal_point")}, field_observed=True, robust=True)
        Q = adj.parameter_covariance(2, list(INTRINSIC_CHANGE))
        e = np.array([adj.intrinsics[2][n] for n in INTRINSIC_CHANGE]) - want
        covered += np.abs(e) <= stats.t.ppf(0.975, adj.dof) * np.sqrt(np.diag(Q))
        nees.append(float(e @ np.linalg.solve(Q, e)))
    lo, hi = stats.binom.ppf([0.005, 0.995], 50, 0.95)
    assert np.all((covered >= lo) & (covered <= hi)), covered
    band = stats.chi2.ppf([0.005, 0.995], 4 * 50) / 50
    assert band[0] <= np.mean(nees) <= band[1], np.mean(nees)


def test_a_recalibration_is_recorded_as_a_calibration_event_the_trend_report_shows_and_restarts_the_drift_at(
        tmp_path, capsys):
    """Checks whose metric drifts 0.1 mm a month, then rigval recalibrate --history (a run of kind
    'calibration' naming the new calibration and the one it replaces, its parameter changes as metrics,
    chained like every run), then two steady checks: the trend report lists the event, marks it on the chart,
    fits the drift through the runs after it alone (no significant drift) and says when the last run is a
    recalibration not yet verified. A calibration row changed behind the history's back is found."""
    import sqlite3
    from rigval.cli import main
    from rigval.history.store import History, RunRecord
    from rigval.history.trend_report import trend_context
    h = History(tmp_path / "h.sqlite")

    def check(value, date, **kw):
        m = pd.DataFrame([{"name": "m", "value": value, "u": 0.01, "unit": "mm", "n": 10, "lower_limit": None,
                           "upper_limit": 2.0}])
        v = pd.DataFrame([{"criterion": "m", "value": value, "U": 0.02, "unit": "mm", "lower_limit": None,
                           "upper_limit": 2.0, "rule": "guarded", "outcome": "conforms"}])
        return h.record(RunRecord("SIM-RIG-0001", "check", "interim_check", "1.0", date, "conforms", m, v,
                                  calibration_id="synthetic", **kw))
    check(1.0, "2026-03-01", is_baseline=True)
    for i, month in enumerate(("04", "05", "06", "07")):
        check(1.0 + 0.1 * (i + 1), f"2026-{month}-01")
    rig, field, det, stations, _ = opencv_capture(41, TURNED)
    folder = _folder(tmp_path / "capture", rig, field, det, stations, "RECAL-H")
    assert main(["recalibrate", str(folder), "--out", str(tmp_path / "new.yaml"), "--history", str(h.path),
                 "--date", "2026-07-15", "--id", "CAL-2026-07", "--operator", "A. Tester"]) == 0
    assert "a calibration event of rig SIM-RIG-0001" in capsys.readouterr().out
    runs = h.runs("SIM-RIG-0001")
    event = runs[runs["kind"] == "calibration"].iloc[0]
    assert (event["calibration_id"], event["parent_calibration_id"], event["outcome"]) == \
        ("CAL-2026-07", "synthetic", "recalibrated")
    changes = h.metrics([event["run_id"]]).set_index("name")
    assert set(changes.loc[[f"cam1 r{a}_change" for a in "xyz"], "unit"]) == {"deg"}
    assert abs(changes.loc["cam1 rx_change", "value"] - 0.05) < 3 * changes.loc["cam1 rx_change", "u"]
    ctx = trend_context(h, "SIM-RIG-0001", None, None, issued="2026-07-20T00:00:00+00:00")
    assert "since recalibrated (CAL-2026-07" in ctx["recommendation"] and "not yet verified" in ctx["recommendation"]
    check(1.01, "2026-08-01")
    check(1.0, "2026-09-01")
    ctx = trend_context(h, "SIM-RIG-0001", None, None, issued="2026-10-01T00:00:00+00:00")
    rows = {r["kind"]: r for r in ctx["run_rows"]}
    assert rows["calibration"]["recommendation"] == "calibration event: CAL-2026-07 replaces synthetic"
    assert "not yet verified" not in ctx["recommendation"]
    assert ctx["calibration_events"] == ["2026-07-15 00:00 UTC: CAL-2026-07"]
    d = ctx["drift_table"].set_index("metric").loc["m"]
    assert d["runs"] == 2 and d["runs_since"] == "calibration CAL-2026-07" and not d["significant"]
    assert abs(d["drift_per_30_days"]) < 0.02              # the 0.1 mm a month before it is not the rig's now
    import base64
    svg = base64.b64decode(ctx["charts"][0]["svg"]).decode()
    assert "CAL-2026-07" in svg and "recalibration" in svg
    assert h.verify().ok
    con = sqlite3.connect(h.path)
    con.execute("DROP TRIGGER run_calibration_no_update")
    con.execute("UPDATE run_calibration SET parent_calibration_id = 'forged' WHERE run_id = ?", (int(event["run_id"]),))
    con.commit()
    con.close()
    found = History(h.path).verify()
    assert not found.ok and any(f"run {int(event['run_id'])} was changed" in p for p in found.problems)


@pytest.mark.slow
def test_a_recalibrated_cameras_stated_covariance_makes_the_next_checks_test_statistic_chi_square():
    """cam1's extrinsics and cam2's lens (really 2-4 px off) recalibrated on one capture, then checked on another
    of the same rig: over 40 seeds the check's statistic for cam1 (its change against the new file) has the mean
    of chi-square with 6 dof, and the lens test's for cam2 that of 4 dof, because the file's covariances add to
    the check's own; taken as exact, the new file would put both beyond their band (the extrinsic one about
    twice as large), and false alarms follow."""
    from rigval.geometry.rig import Rig
    from rigval.metrology.camera_check import check_cameras
    from rigval.metrology.recalibration import recalibrate
    rig0 = opencv_capture(0, {}, n_stations=1, n_frames=1)[0]
    true_cams = _really(rig0, 2, INTRINSIC_CHANGE)
    stat = {(kind, stated): [] for kind in ("extrinsic", "lens") for stated in (True, False)}
    for seed in range(40):
        rig, field, det, stations, _ = opencv_capture(200 + seed, TURNED, true_cameras=true_cams)
        new = recalibrate(rig, field, det, stations, free=["cam1"], intrinsics={"cam2": ("focal", "principal_point")},
                          calibration_id="new", method="test", date="2027-01-01").rig
        exact = Rig(new.cameras, new.T_rig_cam, new.serial, new.calibration_id,
                    {k: v for k, v in new.metadata.items() if k not in ("extrinsic_covariance", "intrinsic_covariance")})
        _, _, det2, stations2, _ = opencv_capture(700 + seed, TURNED, true_cameras=true_cams)
        for r, stated in ((new, True), (exact, False)):
            check = check_cameras(r, field, *_observed(r, field, det2, stations2))
            stat["extrinsic", stated].append(float(check.table.set_index("camera").loc["cam1", "statistic"]))
            stat["lens", stated].append(float(check.intrinsics.set_index("camera").loc["cam2", "statistic"]))
    for kind, dof in (("extrinsic", 6), ("lens", 4)):
        lo, hi = stats.chi2.ppf([0.005, 0.995], dof * 40) / 40
        assert lo <= np.mean(stat[kind, True]) <= hi, (kind, np.mean(stat[kind, True]))
        assert np.mean(stat[kind, False]) > hi, (kind, np.mean(stat[kind, False]))


def test_bad_recalibration_requests_are_refused_by_name_and_write_nothing(tmp_path, capsys):
    """An unknown camera for --intrinsics, every camera freed, two captures of different rig calibrations,
    a capture without stations: exit 2, the option or file named, no traceback, no rig file or report."""
    from rigval.cli import main
    from rigval.io.session import read_session
    rig, field, det, stations, _ = opencv_capture(81, TURNED, n_stations=3)
    good = _folder(tmp_path / "good", rig, field, det, stations, "GOOD")
    other = dataclasses.replace(read_session(good).rig, calibration_id="ANOTHER")
    other_folder = _folder(tmp_path / "other", other, field, det, stations, "OTHER")
    bare = _folder(tmp_path / "bare", rig, field, det, stations.iloc[0:0], "BARE")
    out = tmp_path / "new.yaml"
    cases = [(["--intrinsics", "cam9"], good, "--intrinsics/--distortion: unknown camera 'cam9'"),
             ([a for c in rig.names for a in ("--free", c)], good, "--free: every camera would be freed"),
             ([str(other_folder)], good, "its rig calibration or control field differs from that of"),
             ([], bare, "no stations")]
    for extra, first, message in cases:
        assert main(["recalibrate", str(first), *extra, "--out", str(out), "--no-history"]) == 2, message
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, err
        assert not out.exists() and not (tmp_path / "new-report.html").exists()


def test_the_check_names_a_changed_lens_and_recalibrate_corrects_it_by_default(tmp_path, capsys):
    """cam2's lens really 2-4 px off in focal length and principal point: the camera check's intrinsic test
    (each camera's fx, fy, cx, cy adjusted with its extrinsics) names cam2 alone, with its changes within U;
    with the nominal lens it names none. rigval recalibrate with no option then recalibrates cam2's
    intrinsics too, and on a held-out capture the new file's check finds no lens and no camera changed."""
    from rigval.cli import main
    from rigval.io.rig_file import read_rig
    from rigval.metrology.camera_check import check_cameras
    rig0 = opencv_capture(0, {}, n_stations=1, n_frames=1)[0]
    true_cams = _really(rig0, 2, INTRINSIC_CHANGE)
    rig, field, det, stations, _ = opencv_capture(91, TURNED, true_cameras=true_cams)
    check = check_cameras(rig, field, *_observed(rig, field, det, stations))
    assert check.lens_changed == ["cam2"]
    row = check.intrinsics.set_index("camera").loc["cam2"]
    for n, change in INTRINSIC_CHANGE.items():
        assert abs(row[f"d{n}_px"] - change) <= 1.5 * row[f"U_d{n}_px"], (n, row[f"d{n}_px"], row[f"U_d{n}_px"])
    _, _, det_n, stations_n, _ = opencv_capture(92, TURNED)
    assert check_cameras(rig, field, *_observed(rig, field, det_n, stations_n)).lens_changed == []
    folder = _folder(tmp_path / "capture", rig, field, det, stations, "LENS")
    assert main(["recalibrate", str(folder), "--out", str(tmp_path / "new.yaml"), "--no-history"]) == 0
    assert "cam2: fx" in capsys.readouterr().out
    new = read_rig(tmp_path / "new.yaml")
    assert "cam2" in new.metadata["intrinsic_covariance"]
    _, _, det2, stations2, _ = opencv_capture(93, TURNED, true_cameras=true_cams)
    held_out = check_cameras(new, field, *_observed(new, field, det2, stations2))
    assert held_out.lens_changed == [] and held_out.moved == []
