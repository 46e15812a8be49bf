"""Storage keeps its promises: a --force replacement always leaves one whole result under the final
name, an export is replaced only by a complete one, the history cannot be rewritten unnoticed, its
creation is safe under concurrency, and files that are not histories are left byte for byte."""

import multiprocessing
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time

import pandas as pd
import pytest

from rigval.history.store import History, RunRecord
from rigval.io import InputError
from rigval.io.errors import atomic_folder


def _rigval(*args, **kw):
    return subprocess.run([sys.executable, "-m", "rigval", *map(str, args)], capture_output=True, text=True, **kw)


def _fill(folder, marker, n=5):
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        (folder / f"f{i:05d}.txt").write_text(marker)


def test_an_interrupted_removal_of_the_old_result_leaves_the_new_one_whole(tmp_path, monkeypatch):
    out = tmp_path / "result"
    _fill(out, "old")
    real = shutil.rmtree

    def killed(path, *a, **kw):                # the kill arrives while the old result is being removed
        raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        with atomic_folder(out, overwrite=True) as tmp:
            _fill(tmp, "new")
            monkeypatch.setattr(shutil, "rmtree", killed)
    monkeypatch.setattr(shutil, "rmtree", real)
    assert sorted(p.read_text() for p in out.iterdir()) == ["new"] * 5


@pytest.mark.slow
def test_sigkill_during_a_forced_replacement_never_leaves_a_partial_result(tmp_path):
    script = textwrap.dedent("""
        import sys
        from pathlib import Path
        from rigval.io.errors import atomic_folder
        with atomic_folder(Path(sys.argv[1]), overwrite=True) as tmp:
            for i in range(20000):
                (tmp / f"f{i:05d}.txt").write_text("new")
    """)
    for delay in (0.4, 0.8, 1.2):
        out = tmp_path / f"result-{delay}"
        _fill(out, "old", 20000)                 # a large old result: its removal is a wide window
        p = subprocess.Popen([sys.executable, "-c", script, str(out)])
        time.sleep(delay)
        p.send_signal(signal.SIGKILL)
        p.wait()
        texts = {f.read_text() for f in out.iterdir()}
        assert len(list(out.iterdir())) == 20000 and len(texts) == 1, (delay, len(list(out.iterdir())), texts)


def _record(h, outcome="conforms"):
    m = pd.DataFrame([{"name": "std x", "value": 0.5, "u": 0.01, "unit": "mm", "n": 100, "lower_limit": None,
                       "upper_limit": 1.0}])
    v = pd.DataFrame([{"criterion": "std x", "value": 0.5, "U": 0.02, "unit": "mm", "lower_limit": None,
                       "upper_limit": 1.0, "rule": "guarded", "outcome": outcome}])
    return h.record(RunRecord("RIG-1", "acceptance", "acceptance", "1.0", "2027-01-01", outcome, m, v,
                              operator="A", is_baseline=True))


def test_insert_or_replace_is_refused_or_found(tmp_path):
    db = tmp_path / "h.sqlite"
    h = History(db)
    _record(h)
    _record(h)
    assert h.verify().ok
    forge = ("INSERT OR REPLACE INTO runs (run_id, uuid, recorded_at, run_date, rig_serial, kind, protocol, "
             "protocol_version, operator, outcome, is_baseline) SELECT run_id, uuid, recorded_at, run_date, "
             "rig_serial, kind, protocol, protocol_version, 'forger', 'does not conform', 0 FROM runs WHERE run_id=1")
    with h.transaction() as con:                   # the suite's own connections refuse it
        with pytest.raises(sqlite3.IntegrityError, match="append-only"):
            con.execute(forge)
    con = sqlite3.connect(db)                      # another client, with SQLite's defaults, gets it through
    con.execute(forge)
    con.commit()
    con.close()
    check = History(db).verify()
    assert not check.ok and any("run 1" in p for p in check.problems)
    r = _rigval("history", "verify", "--history", db)
    assert r.returncode == 1 and "run 1 was changed" in r.stdout


def _open(path):
    History(path)
    return True


@pytest.mark.slow
def test_simultaneous_first_use_of_a_new_history_opens_one_whole_file(tmp_path):
    db = tmp_path / "new.sqlite"
    with multiprocessing.get_context("spawn").Pool(8) as pool:
        assert all(pool.map(_open, [db] * 40))
    h = History(db)
    _record(h)
    assert len(h.runs()) == 1 and h.verify().ok


def test_another_programs_database_is_left_byte_for_byte(tmp_path):
    db = tmp_path / "other.sqlite"
    con = sqlite3.connect(db)
    con.execute("CREATE TABLE runs (id INTEGER, name TEXT)")
    con.execute("INSERT INTO runs VALUES (1, 'not ours')")
    con.commit()
    con.close()
    before = db.read_bytes()
    with pytest.raises(InputError, match="not a rigval run history"):
        History(db)
    assert db.read_bytes() == before and not (tmp_path / "other.sqlite-wal").exists()
    r = _rigval("history", "list", "--history", db)
    assert r.returncode == 2 and db.read_bytes() == before


@pytest.mark.parametrize("action", [["history", "list"], ["history", "export", "--csv", "x.csv"],
                                    ["trend", "--rig", "R"]])
@pytest.mark.slow
def test_a_mistyped_history_path_is_not_created(tmp_path, action):
    db = tmp_path / "typo.sqlite"
    r = _rigval(*action, "--history", db, cwd=tmp_path)
    assert r.returncode == 2 and "no such run history" in r.stderr and not db.exists()


@pytest.mark.slow
def test_acceptance_checks_a_damaged_history_before_the_work(tmp_path):
    db = tmp_path / "damaged.sqlite"
    db.write_bytes(b"SQLite format 3\x00" + os.urandom(3000))
    before = db.read_bytes()
    r = _rigval("acceptance", "--out", tmp_path / "acc", "--history", db)
    assert r.returncode == 2 and "damaged" in r.stderr
    assert not (tmp_path / "acc").exists() and db.read_bytes() == before      # refused before any work


def test_a_forced_export_replaces_the_earlier_one_only_when_complete(tmp_path, monkeypatch):
    h = History(tmp_path / "h.sqlite")
    _record(h)
    csv = tmp_path / "runs.csv"
    csv.write_text("earlier export\n")

    def full_disk(self, *a, **kw):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(pd.DataFrame, "to_csv", full_disk)
    with pytest.raises(OSError):
        h.export_csv(csv, overwrite=True)
    assert csv.read_text() == "earlier export\n"


def _look_alike(db, *, wal=False, version="1", rigval_tables=False):
    con = sqlite3.connect(db)
    if wal:
        con.execute("PRAGMA journal_mode = WAL")
    con.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT)")
    con.execute("INSERT INTO meta VALUES ('schema_version', ?)", (version,))
    if rigval_tables:                                   # a rigval history of a later schema
        con.execute("INSERT INTO meta VALUES ('application', 'rigval run history')")
        con.execute("CREATE TABLE runs (run_id INTEGER PRIMARY KEY, uuid, recorded_at, run_date, rig_serial, kind, "
                    "protocol, outcome, is_baseline)")
        con.execute("CREATE TABLE metrics (run_id, name, value, u, unit, n)")
        con.execute("CREATE TABLE verdicts (run_id, criterion, value, U, outcome)")
    else:
        for t in ("runs", "metrics", "verdicts"):
            con.execute(f"CREATE TABLE {t} (id INTEGER, name TEXT)")
    con.commit()
    con.close()


@pytest.mark.parametrize("kind, match", [
    ("look-alike tables", "not a rigval run history"),
    ("look-alike in WAL mode", "not a rigval run history"),
    ("schema version not a number", "is not a number"),
    ("a newer schema", "schema version 2 is newer"),
])
def test_a_file_that_is_not_a_history_this_rigval_can_write_is_refused_untouched(tmp_path, kind, match, capsys):
    """Refused by name with exit 2, byte for byte as it was, and no -wal, -shm or journal file beside it."""
    from rigval.cli import main
    db = tmp_path / "other.sqlite"
    _look_alike(db, wal="WAL" in kind, version={"schema version not a number": "one",
                                                "a newer schema": "2"}.get(kind, "1"),
                rigval_tables=kind in ("a newer schema", "schema version not a number"))
    before = db.read_bytes()
    with pytest.raises(InputError, match=match):
        History(db)
    assert main(["history", "list", "--history", str(db)]) == 2
    assert main(["history", "verify", "--history", str(db)]) == 2
    assert match in capsys.readouterr().err
    assert db.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["other.sqlite"]
