import sqlite3
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from helpers import open_in_browser

from rigval.history.metrics import result_metrics
from rigval.history.record import record_results
from rigval.history.store import History, RunRecord
from rigval.history.trend import RECALIBRATE, WATCH, WITHIN, compare_with_baseline, drift, recommendation
from rigval.history.trend_report import render_trend
from rigval.io import InputError
from rigval.protocols import load_spec, run_protocol
from rigval.protocols.base import derive_spec

ROOT = Path(__file__).resolve().parents[1]


def tiny_run(serial="RIG-1", value=1.0, date="2027-01-01", **kw):
    m = pd.DataFrame([{"name": "m", "value": value, "u": 0.1, "unit": "mm", "n": 10, "lower_limit": None,
                       "upper_limit": 2.0}])
    v = pd.DataFrame([{"criterion": "m", "value": value, "U": 0.2, "unit": "mm", "lower_limit": None,
                       "upper_limit": 2.0, "rule": "guarded", "outcome": "conforms"}])
    return RunRecord(serial, "check", "interim_check", "1.0", date, "conforms", m, v, **kw)


@pytest.mark.slow
def test_history_survives_across_processes_and_is_append_only(tmp_path):
    db = tmp_path / "h.sqlite"
    code = textwrap.dedent(f"""
        import sys; sys.path.insert(0, {str(ROOT / 'tests')!r})
        from test_history import tiny_run
        from rigval.history.store import History
        print(History({str(db)!r}).record(tiny_run(value=1.5)))
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    h = History(db)
    runs = h.runs("RIG-1")
    assert len(runs) == 1 and h.metrics(runs["run_id"])["value"].tolist() == [1.5]
    con = sqlite3.connect(db)
    for sql in ("UPDATE runs SET outcome='x'", "DELETE FROM runs", "UPDATE metrics SET value=0",
                "DELETE FROM verdicts"):
        with pytest.raises(sqlite3.DatabaseError, match="append-only"):
            con.execute(sql)
    con.close()
    fix = h.record(tiny_run(value=1.4, corrects=int(runs["run_id"].iloc[0]), note="typo in the tracker file"))
    runs = h.runs("RIG-1")
    assert len(runs) == 2 and runs.set_index("run_id").loc[fix, "corrects"] == runs["run_id"].iloc[0]


@pytest.mark.slow
def test_two_processes_writing_at_once_both_land(tmp_path):
    db = tmp_path / "h.sqlite"
    History(db)
    code = textwrap.dedent(f"""
        import sys; sys.path.insert(0, {str(ROOT / 'tests')!r})
        from test_history import tiny_run
        from rigval.history.store import History
        h = History({str(db)!r})
        for i in range(25):
            h.record(tiny_run(serial=sys.argv[1], value=float(i)))
    """)
    procs = [subprocess.Popen([sys.executable, "-c", code, s], stderr=subprocess.PIPE, text=True)
             for s in ("RIG-A", "RIG-B")]
    for p in procs:
        assert p.wait(timeout=120) == 0, p.stderr.read()
    h = History(db)
    assert len(h.runs("RIG-A")) == 25 and len(h.runs("RIG-B")) == 25
    assert len(h.metrics(h.runs()["run_id"])) == 50


def test_a_damaged_database_is_reported_and_left_as_it_is(tmp_path):
    db = tmp_path / "h.sqlite"
    History(db).record(tiny_run())
    data = bytearray(db.read_bytes())
    data[:16] = b"this is no db..."                     # header destroyed
    db.write_bytes(bytes(data))
    before = db.read_bytes()
    with pytest.raises(InputError) as e:
        History(db)
    assert "damaged or not an SQLite database" in str(e.value) and "h.sqlite" in str(e.value)
    assert db.read_bytes() == before
    r = subprocess.run([sys.executable, "-m", "rigval", "history", "list", "--history", str(db)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "damaged" in r.stderr
    assert db.read_bytes() == before
    other = tmp_path / "other.sqlite"
    sqlite3.connect(other).execute("CREATE TABLE x (a)").connection.close()
    with pytest.raises(InputError, match="not a rigval run history"):
        History(other)


def test_export_lists_runs_with_their_metrics(tmp_path):
    h = History(tmp_path / "h.sqlite")
    for i, d in enumerate(("2027-01-01", "2027-02-01", "2027-03-01")):
        h.record(tiny_run(value=1.0 + i, date=d))
    t = h.export_csv(tmp_path / "runs.csv", since="2027-02-01")
    back = pd.read_csv(tmp_path / "runs.csv")
    assert len(t) == len(back) == 2 and back["value"].tolist() == [2.0, 3.0]


def test_comparison_significance_drift_and_forecast():
    cur = pd.DataFrame({"name": ["a", "b"], "value": [1.0, 5.0], "u": [0.1, 0.1], "unit": ["mm"] * 2,
                        "lower_limit": [None, None], "upper_limit": [2.0, 4.0]})
    base = cur.assign(value=[0.95, 4.9])
    c = compare_with_baseline(cur, base, alpha=0.05)
    assert c.set_index("name").loc["b", "recommendation"] == "recalibrate"      # outside its limit
    assert not c["significant"].any() and recommendation(c) == "recalibrate"
    c2 = compare_with_baseline(cur.assign(value=[1.6, 3.0], upper_limit=[2.0, 4.0]), base, alpha=0.05)
    assert c2.set_index("name").loc["a", "recommendation"] == WATCH              # z = 0.65/0.141 = 4.6
    dates = pd.date_range("2027-01-01", periods=6, freq="30D")
    d = drift("a", dates, 1.0 + 0.1 * np.arange(6), np.full(6, 0.01), "mm", upper=2.0)
    assert d.slope_per_30d == pytest.approx(0.1) and d.crossing == (dates[0] + pd.Timedelta(days=300)).date().isoformat()


@pytest.mark.slow
def test_slow_extrinsic_drift_is_flagged_when_it_becomes_significant(tmp_path, capsys):
    """One camera's extrinsics creep by a known rotation every month; monthly interim checks are compared
    with the baseline. The drifting camera's metric is flagged at the month its change crosses the critical
    value (estimated from the series' own slope), not before and not much later, and nothing else is."""
    h = History(tmp_path / "h.sqlite")
    spec = load_spec("interim_check")
    rate = 0.004                                              # deg per month about cam1's y axis
    months = range(0, 11)
    comparisons, results = {}, {}
    base = None
    for k in months:
        s = derive_spec(spec, scenario={"capture": {"seed": 500 + k,
                                                    "extrinsic_error": {"cam1": [0.0, rate * k, 0.0, 0, 0, 0]}}})
        res = results[k] = run_protocol(s)
        date = (pd.Timestamp("2027-01-01") + pd.DateOffset(months=k)).date().isoformat()
        rid = record_results(h, [res], kind="check", protocol="interim_check", protocol_version="1.0",
                             outcome=res.outcome, run_date=date, rig_serial="SIM-RIG-0001", is_baseline=k == 0)
        if k == 0:
            base = rid
            continue
        comparisons[k] = compare_with_baseline(result_metrics(res), h.metrics([base]), spec.parameters["alpha"])
    last = comparisons[max(months)]
    name = last.loc[last["z"].abs().idxmax(), "name"]
    # the drifting camera's offset, or the lengths it now moves (with the SMR nest's stated calibration no
    # fitted lever arm absorbs the drift any more)
    assert name.startswith(("cam1 offset from the rig", "length ", "mean length error", "scale of the control")), name
    change = np.array([comparisons[k].set_index("name").loc[name, "change"] for k in comparisons])
    ks = np.array(list(comparisons))
    slope = np.sum(change * ks) / np.sum(ks**2)                   # change grows linearly from zero
    u = comparisons[1].set_index("name").loc[name, "u_change"]
    zc = comparisons[1]["z_critical"].iloc[0]
    expected = int(np.ceil(zc * u / abs(slope)))                 # first month whose expected |z| exceeds zc
    flagged = [k for k in comparisons if comparisons[k].set_index("name").loc[name, "significant"]]
    assert 2 <= expected <= 9, expected
    assert flagged and expected - 1 <= flagged[0] <= expected + 1, (flagged, expected)
    # before the drift can be seen, no metric at all raises a false alarm (the check's family-wise alpha);
    # later, the other cameras' offsets from the rig may follow, since the drifting camera pulls the rig pose
    for k in comparisons:
        if k < expected - 1:
            assert not comparisons[k]["significant"].any(), (k, comparisons[k][comparisons[k]["significant"]])
            assert recommendation(comparisons[k]) == WITHIN
    # the drifted rig also fails the distance registration's consistency test from that month on
    assert recommendation(comparisons[flagged[0]]) == RECALIBRATE
    # the camera check of the lengths' stations names cam1 once it has turned far enough, and rigval check says so
    assert results[0].summary["distance.cameras_not_consistent"] == []
    assert results[max(months)].summary["distance.cameras_not_consistent"] == ["cam1"]
    import json
    import yaml
    from rigval.cli import main
    from rigval.resources import protocol_dir
    doc = yaml.safe_load((protocol_dir() / "interim_check.yaml").read_text())
    doc["scenario"]["capture"].update(seed=600, extrinsic_error={"cam1": [0.0, rate * 10, 0.0, 0, 0, 0]})
    (tmp_path / "drifted.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    capsys.readouterr()
    main(["check", "--protocol", str(tmp_path / "drifted.yaml"), "--history", str(tmp_path / "h.sqlite"), "--json"])
    assert json.loads(capsys.readouterr().out)["cameras_to_recalibrate"] == ["cam1"]
    # the trend report renders in the real browser and as PDF
    html, pdf = render_trend(h, "SIM-RIG-0001", issued="2027-12-01T00:00:00+00:00")
    (tmp_path / "trend.html").write_text(html)
    page = open_in_browser(tmp_path / "trend.html", tmp_path)
    assert page["images"] >= 5 and page["broken"] == 0 and page["errors"] == [] and page["screen_std"] > 0.05
    from pypdf import PdfReader
    import io
    reader = PdfReader(io.BytesIO(pdf))
    assert all(f"Page {i} of {len(reader.pages)}" in p.extract_text() for i, p in enumerate(reader.pages, 1))
    assert name in html and "watch" in html


def test_dates_are_stored_in_utc_whatever_form_they_were_given_in_and_a_future_date_is_refused():
    import datetime as dt
    from rigval.io.dates import as_utc, parse_when
    assert parse_when("2026-01-15", "--date").isoformat() == "2026-01-15T00:00:00+00:00"
    assert parse_when("2026-01-15T09:30:00+01:00", "--date").isoformat() == "2026-01-15T08:30:00+00:00"
    assert parse_when("2026-01-15 09:30", "--date").isoformat() == "2026-01-15T09:30:00+00:00"
    with pytest.raises(InputError, match="not a date") as exc:
        parse_when("15/01/2026", "--date")
    assert exc.value.path == "--date" or "--date" in str(exc.value)
    with pytest.raises(InputError, match="after"):
        parse_when("2026-01-16", "--date", latest=dt.datetime(2026, 1, 15, tzinfo=dt.timezone.utc))
    # what older histories hold, mixed: read as the same instants
    t = as_utc(["2026-01-15", "2026-01-15T01:00:00+01:00", "2026-01-15T00:00:00"])
    assert (t == t.iloc[0]).all()


def test_a_check_dated_in_the_future_or_not_a_date_is_refused_before_anything_runs(tmp_path):
    for bad, says in (("2999-01-01", "after"), ("next monday", "not a date")):
        r = subprocess.run([sys.executable, "-m", "rigval", "check", "--date", bad, "--history",
                            str(tmp_path / "h.sqlite")], capture_output=True, text=True)
        assert r.returncode == 2 and says in r.stderr and "--date" in r.stderr, r.stderr
        assert "Traceback" not in r.stderr and not (tmp_path / "h.sqlite").exists()


def _mixed_history(tmp_path):
    """A baseline, then checks recorded with a date alone (as older versions stored --date), with an offset
    and in UTC, and one dated after the report is issued."""
    h = History(tmp_path / "h.sqlite")
    base = h.record(tiny_run(value=1.0, date="2026-06-01T10:00:00+00:00", is_baseline=True))
    ids = [h.record(tiny_run(value=v, date=d)) for v, d in ((1.05, "2026-07-15"), (1.02, "2026-08-15T09:00:00+02:00"),
                                                           (1.08, "2026-09-15T12:00:00+00:00"),
                                                           (1.9, "2026-12-20T12:00:00+00:00"))]
    return h, base, ids


def test_trend_compares_with_the_accepted_baseline_also_when_it_lies_before_the_period(tmp_path):
    from rigval.history.trend_report import trend_context
    h, base, ids = _mixed_history(tmp_path)
    ctx = trend_context(h, "RIG-1", since="2026-07-01", until=None, issued="2026-12-01T00:00:00+00:00")
    assert ctx["baseline"]["run_id"] == base
    recommendation = {r["run"]: r["recommendation"] for r in ctx["run_rows"]}
    assert recommendation[base] == "accepted baseline (before the period)"
    assert all(recommendation[i] != "accepted baseline" and "baseline" not in recommendation[i] for i in ids[:3])
    # without any baseline the runs are listed, not compared, and nothing is called the baseline
    h2 = History(tmp_path / "h2.sqlite")
    h2.record(tiny_run(value=1.0, date="2026-07-15"))
    h2.record(tiny_run(value=1.1, date="2026-08-15"))
    ctx2 = trend_context(h2, "RIG-1", since=None, until=None, issued="2026-12-01T00:00:00+00:00")
    assert ctx2["baseline"] is None and ctx2["recommendation"] == "no accepted baseline"


def test_runs_dated_after_the_issue_are_left_out_and_named(tmp_path):
    from rigval.history.trend_report import trend_context
    h, base, ids = _mixed_history(tmp_path)
    ctx = trend_context(h, "RIG-1", since=None, until=None, issued="2026-12-01T00:00:00+00:00")
    shown = {r["run"] for r in ctx["run_rows"]}
    assert shown == {base, *ids[:3]} and ctx["after_issue"] == [f"run {ids[3]} dated 2026-12-20T12:00:00+00:00"]
    # the history's own filter treats a date alone as its whole day
    assert set(h.runs("RIG-1", until="2026-07-15")["run_id"]) == {base, ids[0]}
    assert set(h.runs("RIG-1", since="2026-08-15", until="2026-08-15")["run_id"]) == {ids[1]}


def test_a_drift_that_cannot_be_told_from_zero_forecasts_nothing():
    """0.028 +- 0.018 mm per 30 days (t = 1.6 on 2 degrees of freedom) heads towards the limit but says nothing:
    no crossing date. The same line with a tenth of the scatter does."""
    dates = pd.date_range("2026-01-01", periods=4, freq="30D")
    noise = np.array([0.0, 0.02, -0.02, 0.0])
    d = drift("m", dates, 1.0 + 0.028 * np.arange(4) + noise, np.full(4, 0.015), "mm", upper=1.3)
    t = d.slope_per_30d / d.u_slope_per_30d
    from scipy import stats
    assert abs(t) < stats.t.ppf(0.975, 2) and not d.significant and d.crossing is None, (d, t)
    sharp = drift("m", dates, 1.0 + 0.028 * np.arange(4) + noise / 10, np.full(4, 0.0015), "mm", upper=1.3)
    assert sharp.significant and sharp.crossing is not None


def test_runs_minutes_apart_or_too_few_forecast_nothing_and_an_inconclusive_check_is_not_within_limits():
    """A steep, significant line through runs 10 minutes apart (the seen case: 433 mm per 30 days) and one
    through three monthly runs: no crossing date, and the reason stated."""
    from rigval.history.trend import FORECAST_MIN_RUNS, FORECAST_MIN_SPAN_DAYS, INCONCLUSIVE
    minutes = pd.date_range("2027-01-01 10:00", periods=6, freq="10min")
    d = drift("m", minutes, 1.0 + 0.1 * np.arange(6), np.full(6, 0.001), "mm", upper=2.0)
    assert d.significant and d.crossing is None and "a forecast needs" in d.forecast_note
    months = pd.date_range("2027-01-01", periods=FORECAST_MIN_RUNS - 1, freq="30D")
    d = drift("m", months, 1.0 + 0.1 * np.arange(len(months)), np.full(len(months), 0.001), "mm", upper=2.0)
    assert d.significant and d.crossing is None and f"over {FORECAST_MIN_SPAN_DAYS:g} days" in d.forecast_note
    months = pd.date_range("2027-01-01", periods=FORECAST_MIN_RUNS, freq="30D")
    d = drift("m", months, 1.0 + 0.1 * np.arange(len(months)), np.full(len(months), 0.001), "mm", upper=2.0)
    assert d.crossing is not None and not d.forecast_note
    same = compare_with_baseline(*[pd.DataFrame({"name": ["a"], "value": [1.0], "u": [0.1], "unit": ["mm"],
                                                 "lower_limit": [None], "upper_limit": [2.0]})] * 2)
    assert recommendation(same) == WITHIN and recommendation(same, "inconclusive") == INCONCLUSIVE
    assert recommendation(same, "does not conform") == RECALIBRATE


def test_the_trend_report_names_the_laboratory_marks_synthetic_runs_and_has_a_signature_block(tmp_path):
    from rigval.history.trend_report import render_trend
    h, _, _ = _mixed_history(tmp_path)
    h.record(tiny_run(value=1.04, date="2026-10-01T00:00:00+00:00", data_kind="synthetic"))
    html, pdf = render_trend(h, "RIG-1", issued="2026-12-01T00:00:00+00:00",
                             laboratory={"name": "Lab & Co", "address": "1 Road"},
                             signatories={"authorised_by": "C. Head"})
    from pypdf import PdfReader
    import io
    pages = [p.extract_text() for p in PdfReader(io.BytesIO(pdf)).pages]
    assert all("Lab & Co, 1 Road" in p and "SYNTHETIC DATA" in p and "DRAFT" in p for p in pages)
    text = " ".join(pages)
    assert "Authorised by" in text and "C. Head" in text and "End of report" in pages[-1]
    assert "no significant drift" in " ".join(text.split()) or "not within 10 years" in text
    # the history's head at the issue, printed whole, is the one `history verify --head` accepts
    import re
    from rigval.cli import main
    printed = re.search(r'id="history-head">[^<]*<code>([0-9a-f]{64})</code> \(the link of run (\d+)\)', html)
    assert printed and (int(printed.group(2)), printed.group(1)) == h.head()
    assert main(["history", "verify", "--history", str(h.path), "--head", printed.group(1)]) == 0
    # a laboratory named without its address: its name on every page, no "not stated" in the running header
    html, pdf = render_trend(h, "RIG-1", issued="2026-12-01T00:00:00+00:00", laboratory={"name": "Lab Only"})
    pages = [p.extract_text() for p in PdfReader(io.BytesIO(pdf)).pages]
    assert all("Lab Only" in p for p in pages)
    assert '<span class="lab-mark">Lab Only</span>' in html and 'content: "Lab Only";' in html


def test_a_count_without_uncertainty_is_judged_on_its_limit_not_by_a_significance_test():
    """A count stated with u = 0 (outliers of a camera, mismatched frames) that changes from its baseline is
    not 'infinitely significant'; outside its limit it still asks for recalibration."""
    import pandas as pd
    from rigval.history.trend import RECALIBRATE, WITHIN, compare_with_baseline
    cols = ["name", "value", "u", "unit", "n", "lower_limit", "upper_limit"]
    base = pd.DataFrame([["outliers", 0.1, 0.0, "%", 1, None, 5.0], ["std", 0.50, 0.02, "mm", 1, None, 1.0]],
                        columns=cols)
    now = pd.DataFrame([["outliers", 0.4, 0.0, "%", 1, None, 5.0], ["std", 0.51, 0.02, "mm", 1, None, 1.0]],
                       columns=cols)
    cmp = compare_with_baseline(now, base).set_index("name")
    assert not cmp.loc["outliers", "significant"] and cmp.loc["outliers", "recommendation"] == WITHIN
    assert np.isnan(cmp.loc["outliers", "z"]) and np.isfinite(cmp.loc["std", "z"])
    now.loc[0, "value"] = 7.0
    assert compare_with_baseline(now, base).set_index("name").loc["outliers", "recommendation"] == RECALIBRATE
