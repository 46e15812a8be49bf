"""A prediction from the lab's own statements, set beside its measurement (issue: a statement of conformity
from measurements). Still stations projected by OpenCV alone (tests/opencv_stations.py), not the simulator."""

import dataclasses

import numpy as np
import pytest

from opencv_stations import opencv_capture
from rigval.geometry.rig import Rig
from rigval.io.session import Session
from rigval.metrology.error_sources import ASSUMED, MEASURED, STATED
from rigval.metrology.prediction_check import AGREES, MEASURED_LARGER, compare_prediction
from rigval.protocols.builtin import error_simulation, static_repeatability
from rigval.protocols import load_spec
from rigval.protocols.acceptance import Acceptance
from rigval.protocols.base import derive_spec

NOISE_PX = 0.5
TRIALS = 300


def _still_session(stated_sigma_px=None, model_sigma_px=None, metadata=None, seed=5):
    """200 still frames at one station, spot noise NOISE_PX; the detections state ``stated_sigma_px`` per spot
    (None: no sigma) and the rig file each camera's ``model_sigma_px`` (None: not stated)."""
    rig, field, det, _, _ = opencv_capture(seed, {}, n_stations=1, n_frames=200, sigma_px=NOISE_PX)
    if stated_sigma_px is not None:
        det = det.assign(sigma_u_px=stated_sigma_px, sigma_v_px=stated_sigma_px)
        rig = Rig([dataclasses.replace(c, model_sigma_px=model_sigma_px) for c in rig.cameras], rig.T_rig_cam,
                  rig.serial, rig.calibration_id, dict(rig.metadata))
    if metadata:
        rig = Rig(rig.cameras, rig.T_rig_cam, rig.serial, rig.calibration_id, {**rig.metadata, **metadata})
    return Session({"session_id": f"STILL-{seed}"}, rig, field, det)


def _predict(session):
    spec = derive_spec(load_spec("error_simulation"), parameters={"trials": TRIALS})
    return error_simulation.run(spec, session)


def _accept(session):
    static = static_repeatability.run(load_spec("static_repeatability"), session)
    return Acceptance({"predictions": "report"}, [static, _predict(session)])


def _basis(result, source, camera="all"):
    t = result.tables["statements"]
    row = t[(t["source"] == source) & (t["camera"] == camera)]
    return row["basis"].iloc[0], row["provenance"].iloc[0]


@pytest.mark.slow
def test_stated_spot_sigma_that_is_right_agrees_with_the_measured_repeatability():
    acc = _accept(_still_session(stated_sigma_px=NOISE_PX, model_sigma_px=0.0))
    pred = next(r for r in acc.results if r.protocol == "error_simulation")
    basis, provenance = _basis(pred, "image noise")
    assert basis == STATED and "sigma_u_px" in provenance and "with each camera's model_sigma_px" in provenance
    # the capture's own scatter is reported beside the statement: 0.5 px
    measured = float(provenance.split("measured scatter is ")[1].split(" px")[0])
    assert abs(measured - NOISE_PX) < 0.02
    check = acc.prediction_check
    assert len(check) == 6 and (check["outcome"] == AGREES).all(), check
    from rigval.report.content import _add_prediction_check
    assert _add_prediction_check(acc, [{"name": "error_simulation", "predicted": True, "tables": [],
                                        "annex": "A7"}]) == []
    # the prediction's interval (Monte Carlo, TRIALS trials) meets the measured std's interval in every DOF; the
    # ratio test above is the decision, since either std alone misses its interval 5 % of the time per DOF
    assert ((check["predicted_low"] <= check["measured_high"]) & (check["predicted_high"] >= check["measured_low"])).all()
    assert np.allclose(check["ratio"], 1.0, atol=0.15)
    # the control points' and the cameras' sources: the field's stated sigma; nothing stated in the rig file
    assert _basis(pred, "control points")[0] == STATED
    assert _basis(pred, "extrinsics", "cam0") == (ASSUMED, _basis(pred, "extrinsics", "cam0")[1])
    assert "not stated in rig.yaml" in _basis(pred, "extrinsics", "cam0")[1]
    assert any("extrinsics (cam0)" in s for s in pred.summary["sources_assumed"])


@pytest.mark.slow
def test_a_spot_sigma_stated_five_times_too_small_is_flagged():
    """The detector states 0.1 px for spots that scatter by 0.5 px (no model sigma: the protocols weigh
    uniformly, so the capture is measured as it is, and only the prediction believes the statement)."""
    acc = _accept(_still_session(stated_sigma_px=NOISE_PX / 5))
    pred = next(r for r in acc.results if r.protocol == "error_simulation")
    assert _basis(pred, "image noise")[0] == STATED and "alone" in _basis(pred, "image noise")[1]
    check = acc.prediction_check
    assert (check["outcome"] == MEASURED_LARGER).all(), check
    assert np.allclose(check["ratio"], 5.0, rtol=0.15)
    # the report's prediction annex carries the table, and page 1 says it in a sentence
    from rigval.report.content import _add_prediction_check
    sections = [{"name": "error_simulation", "predicted": True, "tables": [], "annex": "A7"}]
    said = _add_prediction_check(acc, sections)
    assert len(sections[0]["tables"]) == 1 and "Disagreement" in sections[0]["tables"][0]["notes"][0]
    assert said and "disagrees" in said[0] and "(Annex A7)" in said[0]
    # a prediction never decides the statement: the static protocol's measurement does
    assert acc.outcome == next(r for r in acc.results if r.protocol == "static_repeatability").outcome


@pytest.mark.slow
def test_without_a_stated_sigma_the_still_capture_measures_it():
    pred = _predict(_still_session())
    basis, provenance = _basis(pred, "image noise")
    assert basis == MEASURED and "scatter" in provenance
    pooled = float(provenance.split("pooled ")[1].split(" px")[0])
    assert abs(pooled - NOISE_PX) < 0.02


@pytest.mark.slow
def test_a_rig_file_stating_covariances_ten_times_smaller_predicts_accordingly():
    session = _still_session()
    names = session.rig.names
    small = {"extrinsic_covariance": {n: np.diag([0.0005**2] * 3 + [0.01**2] * 3).tolist() for n in names},
             "intrinsic_covariance": {n: {"parameters": ["fx", "fy", "cx", "cy"],
                                          "covariance": np.diag([0.05**2] * 4).tolist()} for n in names}}
    default, stated = _predict(session), _predict(_still_session(metadata=small))
    a, b = (r.tables["sources"].set_index(["source", "camera", "dof"])["std"] for r in (default, stated))
    ext = (b / a).loc["extrinsics"]
    assert ext.between(0.09, 0.11).all(), ext            # the protocol's 0.005 deg, 0.1 mm: ten times larger
    intr = (b / a).loc["intrinsics"]
    assert intr.between(0.03, 0.2).all(), intr
    for n in names:
        assert _basis(stated, "extrinsics", n)[0] == STATED and _basis(stated, "intrinsics", n)[0] == STATED
    assert stated.summary["sources_assumed"] == []


def test_the_ratio_test_against_a_closed_form():
    """F test of two sample variances: SciPy's F distribution at the two tails, Bonferroni over the DOFs."""
    import pandas as pd
    from scipy import stats
    pred = pd.DataFrame({"dof": ["a", "b"], "unit": "mm", "n": 400, "std": [1.0, 1.0], "std_low": 0.9, "std_high": 1.1})
    meas = pd.DataFrame({"dof": ["a", "b"], "unit": "mm", "n": 200, "std": [1.05, 1.4], "std_low": 0.9, "std_high": 1.6})
    t = compare_prediction(pred, meas, alpha=0.01).set_index("dof")
    assert t.loc["a", "p_value"] == pytest.approx(2 * stats.f.sf(1.05**2, 199, 399))
    assert t.loc["b", "p_value"] == pytest.approx(2 * stats.f.sf(1.4**2, 199, 399))
    assert t.loc["a", "outcome"] == AGREES and t.loc["b", "outcome"] == MEASURED_LARGER
    assert t.loc["a", "level"] == pytest.approx(0.005)


def test_a_distance_protocol_file_without_camera_limits_still_reads_and_judges_no_camera(tmp_path):
    from rigval.protocols.base import read_spec
    from rigval.protocols.builtin.distance import SCHEMA
    from rigval.resources import protocol_dir
    text = (protocol_dir() / "distance.yaml").read_text()
    old = "\n".join(line for line in text.splitlines() if not line.strip().startswith("camera_"))
    (tmp_path / "distance.yaml").write_text(old)
    spec = read_spec(str(tmp_path / "distance.yaml"), {"distance": SCHEMA})
    assert "camera_turn_deg" not in spec.limits and spec.limits["scale_ppm"] == 150
