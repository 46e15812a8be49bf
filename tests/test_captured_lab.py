"""A lab's own captures, images only, written without the suite's simulator (tests/independent_lab.py): one
session per protocol (a still rig; ten stations with a laser tracker; a rotary-table sweep with its encoder; a
hand-carried rig with a 6-DOF probe; five still stations with the probe and its mounting), no prior pose
anywhere, accepted end to end, then checked."""

import json

import pytest

from independent_lab import write_lab
from rigval.cli import main
from rigval.history.store import History
from rigval.metrology.decision import CONFORMS, DOES_NOT_CONFORM
from rigval.protocols.acceptance import Acceptance

PROTOCOLS = ["static_repeatability", "distance", "operating_speed", "dynamic", "error_simulation"]


def _sessions(lab):
    return [a for name, folder in lab.items() for a in ("--session", f"{name}={folder}")]


def _accept(lab, out, db, capsys):
    capsys.readouterr()
    code = main(["acceptance", *_sessions(lab), "--out", str(out), "--history", str(db), "--json"])
    return code, json.loads(capsys.readouterr().out)


@pytest.mark.slow
def test_the_nominal_lab_conforms_becomes_the_baseline_and_passes_its_next_check(tmp_path, capsys):
    lab = write_lab(tmp_path / "lab")
    db = tmp_path / "h.sqlite"
    code, summary = _accept(lab, tmp_path / "acc", db, capsys)
    assert code == 0 and summary["outcome"] == CONFORMS
    assert summary["protocols"] == {name: CONFORMS for name in PROTOCOLS}
    # every protocol measured on the lab's rig (the error simulation a prediction for its own files): a baseline
    assert summary["not_performed"] == [] and summary["simulated"] == [] and summary["baseline"] is True
    acc = Acceptance.load(tmp_path / "acc")
    assert all(r.provenance["session"]["rig_serial"] == "LAB-RIG-0007" for r in acc.results
               if "session" in r.provenance)
    distance = next(r for r in acc.results if r.protocol == "distance")
    labelling = distance.provenance["session"]["derived"]["detections"]["labelling"]
    assert len(labelling["segment"]) == 10                              # every station, each on its own
    assert labelling["frames_identified"] == labelling["frames"]
    assert labelling["spots_labelled"] == labelling["spots"]
    # ISO/IEC 17025 7.8.2.2: what the customer supplied is named; one date of test, the capture's
    from pypdf import PdfReader
    first = " ".join(PdfReader(str(tmp_path / "acc" / "report.pdf")).pages[0].extract_text().split())
    assert "rig calibration LAB7-CAL-2026-11; supplied by the customer (ISO/IEC 17025 7.8.2.2): the rig " \
           "calibration (rig.yaml) and the control field survey (control_field.csv)" in first
    assert "Date of test 2026-12-10 (the date of the capture)" in first and acc.info["test_date"] == "2026-12-10"
    prediction = next(r for r in acc.results if r.protocol == "error_simulation")
    assert prediction.provenance["session"]["session_id"] == "LAB7-STATIC"
    # made from the lab's statements: the spot fit's sigmas, the field's survey sigma; the calibration's
    # uncertainty, which rig.yaml does not state, assumed and said so; set beside the static repeatability
    statements = prediction.tables["statements"].set_index(["source", "camera"])["basis"]
    assert statements[("image noise", "all")] == "stated" and statements[("control points", "all")] == "stated"
    assert statements[("extrinsics", "left")] == "assumed"
    # the spot fit's stated sigmas are right here (about 0.01 px, as the spots scatter): prediction and
    # measurement agree in every DOF
    assert summary["prediction_check"] == {d: "agrees" for d in ("rx_deg", "ry_deg", "rz_deg", "x_mm", "y_mm", "z_mm")}
    speed = next(r for r in acc.results if r.protocol == "operating_speed").tables["speed_sweep"]
    assert speed["lost_with_prediction"].tolist() == [0, 0] and speed["off_table_with_prediction"].tolist() == [0, 0]
    dynamic = next(r for r in acc.results if r.protocol == "dynamic")
    assert abs(dynamic.summary["clock_offset_s"] - 0.02) < 0.005       # the probe's clock, found

    # a month later: a new capture of the same rig (its images now TIFF files), checked against that baseline
    later = write_lab(tmp_path / "later", seed=23, protocols=("static_repeatability", "distance"), image_format=".tif")
    capsys.readouterr()
    code = main(["check", *_sessions(later), "--history", str(db), "--json"])
    check = json.loads(capsys.readouterr().out)
    assert (code, check["outcome"], check["recommendation"]) == (0, CONFORMS, "within limits")
    assert check["cameras_to_recalibrate"] == []
    # the check's record hashes both parts' sessions (each under its part), not only the first
    inputs = json.loads(History(db, create=False).runs(kind="check").iloc[-1]["inputs_sha256"])
    for part, session_id in (("static_repeatability", "LAB7-STATIC"), ("distance", "LAB7-DIST")):
        assert any(k.startswith(f"interim_check/{part}/{session_id}/rig.yaml") for k in inputs), (part, inputs)
    # a captured check with a part missing is refused, never completed by a simulation
    assert main(["check", "--session", f"static_repeatability={later['static_repeatability']}",
                 "--history", str(db)]) == 2
    assert len(History(db, create=False).runs()) == 2


@pytest.mark.slow
def test_a_lab_whose_field_is_500_ppm_larger_than_surveyed_fails_distance(tmp_path, capsys):
    """The field really 500 ppm larger: distance does not conform, static repeatability (which sees no
    scale) does. The lab's tracker was also due for calibration before the capture: the report states it
    as a deviation. (The nominal test above takes the lab through every protocol; these two faults only
    need the protocols that judge them.)"""
    import yaml
    lab = write_lab(tmp_path / "lab", field_scale_ppm=500.0, protocols=("static_repeatability", "distance"))
    meta_path = lab["distance"] / "session.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    meta["instruments"][0]["due_date"] = "2020-06-30"
    meta_path.write_text(yaml.safe_dump(meta, sort_keys=False))
    code, summary = _accept(lab, tmp_path / "acc", tmp_path / "h.sqlite", capsys)
    assert code == 1 and summary["outcome"] == DOES_NOT_CONFORM
    assert summary["protocols"]["distance"] == DOES_NOT_CONFORM
    assert summary["protocols"]["static_repeatability"] == CONFORMS and summary["baseline"] is False
    html = " ".join((tmp_path / "acc" / "report.html").read_text().split())
    assert ("was due on 2020-06-30, before the date of test 2026-12-10: its results rest on an instrument whose "
            "calibration had expired") in html


@pytest.mark.slow
def test_a_lab_with_one_camera_turned_off_its_calibration_does_not_conform(tmp_path, capsys):
    """The 'left' camera really turned 0.05 deg (the rig file nominal). The single-camera offsets share the
    error out below their 0.05 deg limit; the rig's resection rejects one camera's observations as outliers,
    which the static protocol judges: not conforming. The camera check of the distance stations names 'left'
    alone, turned 0.05 deg within its U. Recalibrated by rigval recalibrate from another capture of the rig,
    the new file makes the static and distance protocols conform on this capture."""
    lab = write_lab(tmp_path / "lab", turned_camera="left", turn_deg=0.05,
                    protocols=("static_repeatability", "distance"))
    code, summary = _accept(lab, tmp_path / "acc", tmp_path / "h.sqlite", capsys)
    assert code == 1 and summary["outcome"] == DOES_NOT_CONFORM
    assert summary["protocols"]["static_repeatability"] == DOES_NOT_CONFORM
    acc = Acceptance.load(tmp_path / "acc")
    static = next(r for r in acc.results if r.protocol == "static_repeatability")
    failed = [v.criterion for v in static.verdicts if v.outcome == DOES_NOT_CONFORM]
    assert failed and all("rejects as outliers" in c for c in failed)
    # the camera check on the lengths' stations names the camera that moved, and no other, with its turn: a
    # measured non-conformity of the distance protocol, whatever the registration's lengths are
    distance = next(r for r in acc.results if r.protocol == "distance")
    assert summary["protocols"]["distance"] == DOES_NOT_CONFORM
    failing = [v.criterion for v in distance.verdicts if v.outcome == DOES_NOT_CONFORM]
    assert failing and all(c.startswith("camera left: turn") for c in failing), failing
    assert "recalibrate it" in failing[0]
    assert distance.summary["cameras_not_consistent"] == ["left"]
    # the interim check of the same captures judges the camera too: recalibrate, naming it
    capsys.readouterr()
    assert main(["check", *_sessions(lab), "--history", str(tmp_path / "h.sqlite"), "--json"]) == 1
    check = json.loads(capsys.readouterr().out)
    assert check["outcome"] == DOES_NOT_CONFORM and check["cameras_to_recalibrate"] == ["left"]
    left = distance.tables["camera_check"].set_index("camera").loc["left"]
    assert abs(left["rotation_deg"] - 0.05) <= left["U_rotation_deg"] and left["shift_mm"] <= 3 * left["U_shift_mm"]
    # recalibrated from another capture of the same rig (its lengths' stations), the new rig file holds on this
    # one, which it was not computed from: the static and distance protocols conform with it
    import shutil
    other = write_lab(tmp_path / "other", seed=23, turned_camera="left", turn_deg=0.05, protocols=("distance",),
                      n_pairs=3, image_format=".tif")
    new = tmp_path / "rig-recalibrated.yaml"
    capsys.readouterr()
    assert main(["recalibrate", str(other["distance"]), "--out", str(new), "--history", str(tmp_path / "h.sqlite")]) == 0
    assert "left: turned 0.0" in capsys.readouterr().out
    from rigval.io.rig_file import read_rig
    recalibrated = read_rig(new)
    assert sorted(recalibrated.metadata["extrinsic_covariance"]) == ["left"]
    for name in ("static_repeatability", "distance"):
        shutil.copy(new, lab[name] / "rig.yaml")
        capsys.readouterr()
        assert main(["run", name, "--session", str(lab[name]), "--json"]) == 0, name
        result = json.loads(capsys.readouterr().out)
        assert result["outcome"] == CONFORMS, (name, result["outcome"])


@pytest.mark.slow
@pytest.mark.parametrize("field_scale_ppm, code", [(0.0, 0), (500.0, 1)])
def test_static_relative_pose_from_the_labs_images(tmp_path, capsys, field_scale_ppm, code):
    """Five still stations across the hall, images only, with the 6-DOF probe's pose at each and the probe's
    calibrated mounting: every station labelled with no prior; the nominal lab conforms, a field really
    500 ppm larger than surveyed (metres between stations) does not."""
    lab = write_lab(tmp_path / "lab", protocols=("static_relative_pose",), field_scale_ppm=field_scale_ppm)
    capsys.readouterr()
    out = tmp_path / "result"
    assert main(["run", "static_relative_pose", "--session", str(lab["static_relative_pose"]),
                 "--out", str(out), "--json"]) == code, capsys.readouterr().err[-2000:]
    result = json.loads((out / "result.json").read_text())
    labelling = result["provenance"]["session"]["derived"]["detections"]["labelling"]
    assert len(labelling["segment"]) == 5 and labelling["frames_identified"] == labelling["frames"]
    assert labelling["spots_labelled"] == labelling["spots"]
    assert result["outcome"] == (CONFORMS if code == 0 else DOES_NOT_CONFORM)
    assert all("mounting's stated u" in v["uncertainty"] for v in result["verdicts"])
