"""A plan with captured sessions is honest: what was not measured is not stated, not recorded, not a baseline."""

import json

import pytest

from rigval.cli import main
from rigval.history.store import History
from rigval.metrology.decision import CONFORMS, DOES_NOT_CONFORM, INCONCLUSIVE, Verdict
from rigval.protocols.acceptance import Acceptance
from rigval.protocols.base import ProtocolResult


def _result(name, *outcomes):
    verdicts = [Verdict(f"c{i}", 1.0, 0.1, "mm", None, 2.0, "guarded", 0.1, 1.0, o, 0.0)
                for i, o in enumerate(outcomes)]
    return ProtocolResult(name, "1", name, {}, verdicts=verdicts)


@pytest.mark.parametrize("outcomes, expected", [
    ([(CONFORMS,), (CONFORMS, CONFORMS)], CONFORMS),
    ([(CONFORMS,), ()], INCONCLUSIVE),                       # a protocol that judged nothing is not a pass
    ([(CONFORMS,), (CONFORMS, INCONCLUSIVE)], INCONCLUSIVE),
    ([(INCONCLUSIVE,), (DOES_NOT_CONFORM,)], DOES_NOT_CONFORM),
])
def test_the_overall_statement_is_over_protocols_performed(outcomes, expected):
    acc = Acceptance({}, [_result(f"p{i}", *o) for i, o in enumerate(outcomes)])
    assert acc.outcome == expected
    # a simulated protocol is left out of the statement, whatever it says
    acc = Acceptance({}, [_result("p0", CONFORMS), _result("sim", DOES_NOT_CONFORM)], simulated=["sim"])
    assert acc.outcome == CONFORMS and not acc.complete


@pytest.mark.slow
def test_a_mixed_plan_performs_only_its_captured_protocols_and_records_no_baseline(tmp_path, capsys):
    static = tmp_path / "static"
    assert main(["simulate", str(static), "--frames", "30", "--seed", "3"]) == 0
    db = tmp_path / "h.sqlite"
    capsys.readouterr()
    code = main(["acceptance", "--session", f"static_repeatability={static}", "--out", str(tmp_path / "acc"),
                 "--history", str(db), "--json"])
    summary = json.loads(capsys.readouterr().out)
    # the error simulation is a prediction made for the captured rig (its rig file, field and station)
    assert list(summary["protocols"]) == ["static_repeatability", "error_simulation"]
    # the statement is the performed protocols', not a pass borrowed from simulations of the rest
    assert summary["protocols"]["error_simulation"] == CONFORMS
    assert summary["outcome"] == summary["protocols"]["static_repeatability"]
    assert code == {CONFORMS: 0, DOES_NOT_CONFORM: 1, INCONCLUSIVE: 3}[summary["outcome"]]
    assert summary["not_performed"] == ["distance", "operating_speed", "dynamic"]
    assert summary["baseline"] is False
    runs = History(db, create=False).runs()
    assert len(runs) == 1 and not runs["is_baseline"].any()
    acc = Acceptance.load(tmp_path / "acc")
    assert [p["protocol"] for p in acc.not_performed] == summary["not_performed"]
    html = (tmp_path / "acc" / "report.html").read_text()
    assert html.count("not performed") >= 3
    # a simulation asked for by name runs, is marked, and does not make the run complete either
    code = main(["acceptance", "--session", f"static_repeatability={static}", "--simulate", "error_simulation",
                 "--out", str(tmp_path / "acc2"), "--history", str(db), "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert summary["simulated"] == ["error_simulation"] and "error_simulation" in summary["protocols"]
    simulated = Acceptance.load(tmp_path / "acc2").results[-1].provenance
    assert "scenario" in simulated and "session" not in simulated
    assert summary["baseline"] is False and "error_simulation" not in summary["not_performed"]
    # a name outside the plan is refused
    assert main(["acceptance", "--session", f"static_repeatability={static}", "--simulate", "nonsense",
                 "--out", str(tmp_path / "acc3"), "--history", str(db)]) == 2
    assert not (tmp_path / "acc3").exists()


def _plan_with(tmp_path, laboratory_change):
    import yaml
    from rigval.resources import protocol_dir
    plan = yaml.safe_load((protocol_dir() / "acceptance_plan.yaml").read_text())
    laboratory_change(plan.setdefault("laboratory", {}))
    path = tmp_path / "plan.yaml"
    path.write_text(yaml.safe_dump(plan, sort_keys=False))
    return path


def test_a_lab_that_refuses_expired_instruments_gets_no_run_on_one(tmp_path, capsys):
    """Under the plan's laboratory.expired_instruments: refuse, a session whose tracker was due before its
    date is refused by name (exit 2) before any work, and nothing is written; an unknown policy is refused too."""
    import shutil
    import yaml
    from rigval.resources import sample_session_dir
    session = tmp_path / "static"
    shutil.copytree(sample_session_dir(), session)
    meta = yaml.safe_load((session / "session.yaml").read_text())
    meta["date"] = "2026-12-10"
    meta["instruments"] = [{"role": "laser tracker", "serial": "LT-9", "due_date": "2026-11-30"}]
    (session / "session.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    plan = _plan_with(tmp_path, lambda lab: lab.__setitem__("expired_instruments", "refuse"))
    out = tmp_path / "acc"
    capsys.readouterr()
    code = main(["acceptance", "--plan", str(plan), "--session", f"static_repeatability={session}",
                 "--out", str(out), "--history", str(tmp_path / "h.sqlite")])
    err = capsys.readouterr().err
    assert code == 2 and not out.exists() and not (tmp_path / "h.sqlite").exists()
    for words in ("session.yaml", "instruments[0].due_date", "laser tracker (serial LT-9)", "2026-11-30",
                  "before the date of test 2026-12-10", "expired_instruments: refuse"):
        assert words in err, (words, err)
    # in calibration on the day: the same plan accepts the session (checked without running it)
    from rigval.io.session import read_session
    from rigval.protocols.acceptance import load_plan, refuse_expired_instruments
    meta["instruments"][0]["due_date"] = "2026-12-10"
    (session / "session.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    refuse_expired_instruments(load_plan(str(plan)), {"static_repeatability": read_session(session)})
    bad = _plan_with(tmp_path, lambda lab: lab.__setitem__("expired_instruments", "warn"))
    assert main(["acceptance", "--plan", str(bad), "--out", str(out)]) == 2
    assert "laboratory.expired_instruments" in capsys.readouterr().err and not out.exists()


@pytest.mark.slow
def test_the_acceptance_runs_its_protocols_side_by_side_with_the_same_results(tmp_path):
    """--workers reaches the main job: with 2 worker processes the plan's protocols run side by side, and give
    the tables of a run in this process to the last bit (the error simulation's Monte Carlo and the distance
    protocol's tests included: this process's BLAS runs one thread as the workers' do), except the processing
    rates the operating-speed protocol measures; it ran alone in both, as its provenance says; each result
    records what ran it. The report's figures, drawn as each result came, are those of a report of
    the saved run."""
    import pandas as pd
    import yaml
    from rigval.report.render import render_html
    plan = _plan_with(tmp_path, lambda lab: None)
    names = ["static_repeatability", "distance", "operating_speed", "error_simulation"]
    plan.write_text(yaml.safe_dump({**yaml.safe_load(plan.read_text()), "protocols": names}))
    tables = {}
    for workers in (1, 2):
        out = tmp_path / f"acc{workers}"
        assert main(["acceptance", "--plan", str(plan), "--workers", str(workers), "--out", str(out),
                     "--no-history"]) == 0
        results = Acceptance.load(out).results
        assert [r.protocol for r in results] == names
        for r in results:
            assert r.provenance["executor"] == ({"kind": "serial", "workers": 1} if workers == 1 else
                                                {"kind": "processes", "workers": 2})
            assert ("timing" in r.provenance) == (r.protocol == "operating_speed")
        tables[workers] = {(r.protocol, name): t for r in results for name, t in r.tables.items()}
        # the figures drawn as each result came are those a report of the saved run draws
        acc = Acceptance.load(out)
        assert render_html(acc, acc.info["issued"]) == (out / "report.html").read_text(encoding="utf-8")
    assert tables[1].keys() == tables[2].keys()
    for key, t in tables[1].items():
        rates = [c for c in t.columns if c.startswith("fps_")]
        pd.testing.assert_frame_equal(t.drop(columns=rates), tables[2][key].drop(columns=rates), check_exact=True)


@pytest.mark.parametrize("predictions, expected", [("report", CONFORMS), ("decide", DOES_NOT_CONFORM)])
def test_a_prediction_never_decides_the_statement_unless_the_plan_asks(predictions, expected):
    """The error simulation (a prediction) that does not conform leaves the measured protocols' CONFORMS standing,
    and says so on the report's first page; a plan with ``predictions: decide`` counts it, and says that."""
    from rigval.report.render import render_html
    acc = Acceptance({"predictions": predictions, "protocols": ["p0", "error_simulation"]},
                     [_result("p0", CONFORMS, CONFORMS), _result("error_simulation", DOES_NOT_CONFORM)])
    assert acc.outcome == expected
    assert [r.protocol for r in acc.deciding] == (["p0"] if predictions == "report" else ["p0", "error_simulation"])


@pytest.mark.slow
def test_the_report_states_how_its_predictions_were_counted(tmp_path):
    """The main plan's report says on page 1 that the prediction did not decide its statement; a plan with
    predictions: decide says it counted them."""
    import shutil
    from rigval.resources import protocol_dir
    import yaml
    plan = yaml.safe_load((protocol_dir() / "acceptance_plan.yaml").read_text())
    plan["protocols"] = ["static_repeatability", "error_simulation"]
    for predictions, words in (("report", "does not decide the statement"), ("decide", "predictions: decide")):
        plan["predictions"] = predictions
        path = tmp_path / f"plan-{predictions}.yaml"
        path.write_text(yaml.safe_dump(plan))
        out = tmp_path / predictions
        assert main(["acceptance", "--plan", str(path), "--out", str(out), "--no-history"]) == 0   # both conform
        html = next(out.rglob("report.html")).read_text()
        first = html[:html.index("summary-verdicts")]
        assert words in first, predictions
