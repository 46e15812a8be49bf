"""A lab's own captures, images only, written without the suite's simulator (tests/independent_lab.py):
a still session and a distance session of ten stations, no prior pose anywhere, accepted end to end."""

import json

import pytest

from independent_lab import write_lab
from rigval.cli import main
from rigval.history.store import History
from rigval.metrology.decision import CONFORMS, DOES_NOT_CONFORM
from rigval.protocols.acceptance import Acceptance

NOT_CAPTURED = ["operating_speed", "dynamic", "error_simulation"]


def _accept(lab, out, db, capsys):
    capsys.readouterr()
    code = main(["acceptance", "--session", f"static_repeatability={lab['static_repeatability']}",
                 "--session", f"distance={lab['distance']}", "--out", str(out), "--history", str(db), "--json"])
    return code, json.loads(capsys.readouterr().out)


@pytest.mark.slow
def test_the_nominal_lab_conforms_with_every_station_identified(tmp_path, capsys):
    lab = write_lab(tmp_path / "lab")
    code, summary = _accept(lab, tmp_path / "acc", tmp_path / "h.sqlite", capsys)
    assert code == 0 and summary["outcome"] == CONFORMS
    assert summary["protocols"] == {"static_repeatability": CONFORMS, "distance": CONFORMS}
    assert summary["not_performed"] == NOT_CAPTURED and summary["baseline"] is False
    assert not History(tmp_path / "h.sqlite", create=False).runs()["is_baseline"].any()
    acc = Acceptance.load(tmp_path / "acc")
    distance = next(r for r in acc.results if r.protocol == "distance")
    labelling = distance.provenance["session"]["derived"]["detections"]["labelling"]
    assert len(labelling["segment"]) == 10                              # every station, each on its own
    assert labelling["frames_identified"] == labelling["frames"]
    assert labelling["spots_labelled"] == labelling["spots"]
    assert all(r.provenance["session"]["rig_serial"] == "LAB-RIG-0007" for r in acc.results)


@pytest.mark.slow
def test_a_lab_whose_field_is_500_ppm_larger_than_surveyed_fails_distance(tmp_path, capsys):
    lab = write_lab(tmp_path / "lab", field_scale_ppm=500.0)
    code, summary = _accept(lab, tmp_path / "acc", tmp_path / "h.sqlite", capsys)
    assert code == 1 and summary["outcome"] == DOES_NOT_CONFORM
    assert summary["protocols"] == {"static_repeatability": CONFORMS, "distance": DOES_NOT_CONFORM}


@pytest.mark.slow
def test_a_lab_with_one_camera_turned_off_its_calibration_does_not_conform(tmp_path, capsys):
    """The 'left' camera really turned 0.05 deg (the rig file nominal). The single-camera offsets share the
    error out below their 0.05 deg limit; the rig's resection rejects one camera's observations as outliers,
    which the static protocol judges: not conforming."""
    lab = write_lab(tmp_path / "lab", turned_camera="left", turn_deg=0.05)
    code, summary = _accept(lab, tmp_path / "acc", tmp_path / "h.sqlite", capsys)
    assert code == 1 and summary["outcome"] == DOES_NOT_CONFORM
    assert summary["protocols"]["static_repeatability"] == DOES_NOT_CONFORM
    acc = Acceptance.load(tmp_path / "acc")
    static = next(r for r in acc.results if r.protocol == "static_repeatability")
    failed = [v.criterion for v in static.verdicts if v.outcome == DOES_NOT_CONFORM]
    assert failed and all("rejects as outliers" in c for c in failed)
