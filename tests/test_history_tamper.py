"""A history nobody can change unseen: each way a forger with another SQLite client (or a file manager) could
alter the record, and `rigval history verify` finding it, naming the row or file, with exit 1."""

import json
import shutil
import sqlite3

import pandas as pd
import pytest

from rigval.cli import main
from rigval.history.chain import run_link
from rigval.history.store import History, RunRecord
from rigval.protocols.acceptance import seal

RUN_COLUMNS = ("uuid, recorded_at, run_date, rig_serial, kind, protocol, protocol_version, operator, outcome, "
               "is_baseline")


def _run_folder(root, name, value):
    """A run folder as `rigval acceptance` leaves it: acceptance.json, results/, report.pdf."""
    folder = root / name
    (folder / "results" / "distance").mkdir(parents=True)
    (folder / "results" / "distance" / "result.json").write_text(json.dumps({"max_error_mm": value}))
    (folder / "results" / "distance" / "lengths.csv").write_text(f"length,error_mm\n1,{value}\n")
    (folder / "acceptance.json").write_text(json.dumps({"format": "rigval-acceptance", "plan": {"name": "p"},
                                                        "info": {"report_id": name, "revision": 1}}))
    (folder / "report.pdf").write_bytes(b"%PDF-1.7 report " + name.encode())
    return folder


def _record(history, folder, value, outcome="conforms"):
    m = pd.DataFrame([{"name": "max error", "value": value, "u": 0.01, "unit": "mm", "n": 5, "lower_limit": None,
                       "upper_limit": 0.5}])
    v = pd.DataFrame([{"criterion": "max error", "value": value, "U": 0.02, "unit": "mm", "lower_limit": None,
                       "upper_limit": 0.5, "rule": "guarded", "outcome": outcome}])
    run_id = history.record(RunRecord("RIG-1", "acceptance", "acceptance", "1.0", "2027-01-01", outcome, m, v,
                                      operator="A", is_baseline=True, report_path=str(folder / "report.pdf"),
                                      files=seal(folder), data_kind="captured"))
    history.record_report(folder.name, 1, "draft", folder / "report.pdf", "2027-01-01", run_id=run_id)
    return run_id


@pytest.fixture
def recorded(tmp_path):
    """Three recorded runs; the third reissued once (revision 1 kept under revisions/rev1/)."""
    db = tmp_path / "h.sqlite"
    h = History(db)
    folders = [_run_folder(tmp_path, f"RV-{i}", 0.1 * i) for i in (1, 2, 3)]
    for i, f in enumerate(folders, 1):
        _record(h, f, 0.1 * i)
    third = folders[2]
    (third / "revisions" / "rev1").mkdir(parents=True)
    shutil.move(third / "report.pdf", third / "revisions" / "rev1" / "report.pdf")
    (third / "report.pdf").write_bytes(b"%PDF-1.7 report RV-3 revision 2")
    h.record_report("RV-3", 2, "draft", third / "report.pdf", "2027-01-02", reason="customer corrected",
                    supersedes=1)
    ok = h.verify()
    assert ok.ok, ok.problems
    return db, folders, ok.head


def _sql(db, *statements, drop_triggers=False):
    """Another SQLite client with SQLite's defaults; ``drop_triggers``: a forger who removes them first."""
    con = sqlite3.connect(db)
    if drop_triggers:
        for (name,) in con.execute("SELECT name FROM sqlite_master WHERE type = 'trigger'").fetchall():
            con.execute(f"DROP TRIGGER {name}")
    for s in statements:
        con.execute(s)
    con.commit()
    con.close()


def _recompute_from(db, first_run):
    """A forger who recomputes every link from ``first_run`` on with the suite's own formula."""
    con = sqlite3.connect(db)
    for (name,) in con.execute("SELECT name FROM sqlite_master WHERE type = 'trigger'").fetchall():
        con.execute(f"DROP TRIGGER {name}")
    previous = con.execute("SELECT sha256 FROM run_chain WHERE run_id = ?", (first_run - 1,)).fetchone()
    previous = previous[0] if previous else ""
    for (run_id,) in con.execute("SELECT run_id FROM runs WHERE run_id >= ? ORDER BY run_id", (first_run,)).fetchall():
        link = run_link(con, run_id, previous)
        con.execute("UPDATE run_chain SET sha256 = ? WHERE run_id = ?", (link, run_id))
        previous = link
    con.commit()
    con.close()


FORGED_RUN = (f"INSERT INTO runs ({RUN_COLUMNS}) VALUES ('f0rged', '2027-01-05', '2027-01-05', 'RIG-1', "
              "'acceptance', 'acceptance', '1.0', 'forger', 'conforms', 1)")

CASES = {
    # name: (tamper(db, folders), the words verify must print)
    "insert a baseline run, triggers in place": (lambda db, f: _sql(db, FORGED_RUN), "run 4 is not on the chain"),
    "insert or replace a run": (lambda db, f: _sql(db, "INSERT OR REPLACE INTO runs (run_id, " + RUN_COLUMNS + ") "
                                                   "SELECT run_id, uuid, recorded_at, run_date, rig_serial, kind, "
                                                   "protocol, protocol_version, 'forger', 'conforms', 1 FROM runs "
                                                   "WHERE run_id = 1"), "run 1 was changed"),
    "edit a run's outcome": (lambda db, f: _sql(db, "UPDATE runs SET outcome = 'conforms', operator = 'B' "
                                                "WHERE run_id = 2", drop_triggers=True), "run 2 was changed"),
    "edit a metric": (lambda db, f: _sql(db, "UPDATE metrics SET value = 0.01 WHERE run_id = 1",
                                         drop_triggers=True), "run 1 was changed"),
    "add a verdict to a run": (lambda db, f: _sql(db, "INSERT INTO verdicts VALUES (2, 'extra', 0, 0, 'mm', NULL, "
                                                      "1, 'guarded', 'conforms')"), "run 2 was changed"),
    "edit the last run and delete its link": (lambda db, f: _sql(db, "UPDATE runs SET outcome = 'conforms' WHERE "
                                                                     "run_id = 3", "DELETE FROM run_chain WHERE "
                                                                     "run_id = 3", drop_triggers=True),
                                              "run 3 is not on the chain"),
    "edit run 2 and delete every link": (lambda db, f: _sql(db, "UPDATE runs SET operator = 'B' WHERE run_id = 2",
                                                            "DELETE FROM run_chain", drop_triggers=True),
                                         "run 2 is not on the chain"),
    "delete a run, keep its link": (lambda db, f: _sql(db, "DELETE FROM metrics WHERE run_id = 2",
                                                       "DELETE FROM verdicts WHERE run_id = 2",
                                                       "DELETE FROM run_data WHERE run_id = 2",
                                                       "DELETE FROM run_files WHERE run_id = 2",
                                                       "DELETE FROM reports WHERE run_id = 2",
                                                       "DELETE FROM runs WHERE run_id = 2", drop_triggers=True),
                                    "run 2's chain link has no run"),
    "delete a run and its link": (lambda db, f: _sql(db, "DELETE FROM runs WHERE run_id = 2",
                                                     "DELETE FROM run_chain WHERE run_id = 2", drop_triggers=True),
                                  "run 3 was changed after it was recorded, or a run before it removed"),
    "metrics of a run never recorded": (lambda db, f: _sql(db, "INSERT INTO metrics VALUES (99, 'x', 1, 0, 'mm', 1, "
                                                               "NULL, 2)"), "metrics rows of runs [99]"),
    "insert a signed report": (lambda db, f: _sql(db, "INSERT INTO reports VALUES ('RV-2', 1, 'signed', 2, "
                                                      "'2027-01-01', '2027-01-01', '/x/report-signed.pdf', 'ab', '', "
                                                      "NULL)"), "report RV-2 revision 1 (signed), row 5, is not on"),
    "edit a report row": (lambda db, f: _sql(db, "UPDATE reports SET reason = 'none' WHERE report_id = 'RV-3' AND "
                                                 "revision = 2", drop_triggers=True),
                          "report RV-3 revision 2 (draft) was changed"),
    "edit a sealed result": (lambda db, f: (f[1] / "results" / "distance" / "result.json").write_text(
        json.dumps({"max_error_mm": 0.05})), "results/distance/result.json: changed since the run"),
    "add a result file": (lambda db, f: (f[0] / "results" / "distance" / "extra.csv").write_text("a\n1\n"),
                          "results/distance/extra.csv: added since the run"),
    "edit the plan of a run": (lambda db, f: (f[0] / "acceptance.json").write_text(json.dumps(
        {"format": "rigval-acceptance", "plan": {"name": "other"}, "info": {"report_id": "RV-1", "revision": 1}})),
        "acceptance.json (plan and outcome, without the report information): changed since the run"),
    "alter a superseded revision": (lambda db, f: (f[2] / "revisions" / "rev1" / "report.pdf").write_bytes(b"%PDF x"),
                                    "report RV-3 revision 1 (draft): "),
    "delete a superseded revision": (lambda db, f: (f[2] / "revisions" / "rev1" / "report.pdf").unlink(),
                                     "revisions/rev1/report.pdf could not be found"),
    "replace the current report": (lambda db, f: (f[0] / "report.pdf").write_bytes(b"%PDF-1.7 other"),
                                   "report RV-1 revision 1 (draft): "),
}


@pytest.mark.parametrize("case", list(CASES))
def test_verify_finds_each_tampering_and_names_it(recorded, case, capsys, monkeypatch, tmp_path):
    db, folders, _ = recorded
    tamper, words = CASES[case]
    tamper(db, folders)
    monkeypatch.chdir(tmp_path.parent)                 # from any working folder
    capsys.readouterr()
    code = main(["history", "verify", "--history", str(db)])
    out = capsys.readouterr().out
    assert code == 1 and words in out, out


@pytest.mark.parametrize("case", ["truncate the last run", "edit run 2 and recompute the chain"])
def test_truncation_and_recomputation_are_found_only_with_the_head_kept_outside(recorded, case, capsys):
    db, folders, head = recorded
    if case == "truncate the last run":
        _sql(db, *(f"DELETE FROM {t} WHERE run_id = 3" for t in ("metrics", "verdicts", "run_data", "run_files",
                                                               "run_chain", "runs")),
             "DELETE FROM report_chain WHERE report_id = 'RV-3'", "DELETE FROM reports WHERE report_id = 'RV-3'",
             drop_triggers=True)
    else:
        _sql(db, "UPDATE runs SET outcome = 'conforms', operator = 'B' WHERE run_id = 2", drop_triggers=True)
        _recompute_from(db, 2)
    capsys.readouterr()
    assert main(["history", "verify", "--history", str(db)]) == 0       # locally consistent: the forger's aim
    assert main(["history", "verify", "--history", str(db), "--head", head]) == 1
    assert "is not on this history's chain" in capsys.readouterr().out


def test_an_untouched_history_verifies_with_its_head_and_a_later_run(recorded, capsys):
    db, folders, head = recorded
    h = History(db)
    _record(h, _run_folder(folders[0].parent, "RV-4", 0.2), 0.2)
    capsys.readouterr()
    assert main(["history", "verify", "--history", str(db), "--head", head]) == 0
    assert "is run 3's link; 1 runs recorded since" in capsys.readouterr().out
    assert main(["history", "verify", "--history", str(db), "--head", "not-a-hash"]) == 2
