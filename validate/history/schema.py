"""The run history's database: its tables and append-only triggers, how a new one is made, how an existing
file is inspected before anything is written, and the one way a connection is opened.

The schema stays 1: later tables join older files when they are opened (:func:`upgrade`), nothing is changed.
"""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path

from ..io.errors import InputError

SCHEMA_VERSION = 1
SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS runs (
    run_id INTEGER PRIMARY KEY AUTOINCREMENT,
    uuid TEXT NOT NULL UNIQUE,
    recorded_at TEXT NOT NULL,
    run_date TEXT NOT NULL,
    rig_serial TEXT NOT NULL,
    kind TEXT NOT NULL,
    protocol TEXT NOT NULL,
    protocol_version TEXT NOT NULL,
    operator TEXT,
    outcome TEXT NOT NULL,
    is_baseline INTEGER NOT NULL DEFAULT 0,
    corrects INTEGER REFERENCES runs(run_id),
    inputs_sha256 TEXT,
    report_path TEXT,
    report_sha256 TEXT,
    software_version TEXT,
    note TEXT
);
CREATE TABLE IF NOT EXISTS metrics (
    run_id INTEGER NOT NULL REFERENCES runs(run_id),
    name TEXT NOT NULL, value REAL, u REAL, unit TEXT, n INTEGER, lower_limit REAL, upper_limit REAL
);
CREATE TABLE IF NOT EXISTS verdicts (
    run_id INTEGER NOT NULL REFERENCES runs(run_id),
    criterion TEXT NOT NULL, value REAL, U REAL, unit TEXT, lower_limit REAL, upper_limit REAL,
    rule TEXT, outcome TEXT
);
CREATE TABLE IF NOT EXISTS run_chain (
    run_id INTEGER PRIMARY KEY REFERENCES runs(run_id),
    sha256 TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS run_data (
    run_id INTEGER PRIMARY KEY REFERENCES runs(run_id),
    data_kind TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS reports (
    report_id TEXT NOT NULL,
    revision INTEGER NOT NULL,
    state TEXT NOT NULL,
    run_id INTEGER REFERENCES runs(run_id),
    issued TEXT NOT NULL,
    recorded_at TEXT NOT NULL,
    path TEXT NOT NULL,
    sha256 TEXT NOT NULL,
    reason TEXT,
    supersedes INTEGER,
    PRIMARY KEY (report_id, revision, state, sha256)
);
CREATE TABLE IF NOT EXISTS run_calibration (
    run_id INTEGER PRIMARY KEY REFERENCES runs(run_id),
    calibration_id TEXT NOT NULL,
    parent_calibration_id TEXT
);
CREATE TABLE IF NOT EXISTS run_files (
    run_id INTEGER NOT NULL REFERENCES runs(run_id),
    path TEXT NOT NULL,
    sha256 TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS report_chain (
    seq INTEGER PRIMARY KEY,
    report_id TEXT NOT NULL, revision INTEGER NOT NULL, state TEXT NOT NULL, file_sha256 TEXT NOT NULL,
    sha256 TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS runs_by_rig ON runs (rig_serial, run_date);
CREATE INDEX IF NOT EXISTS metrics_by_run ON metrics (run_id);
"""
TRIGGERS = [f"""CREATE TRIGGER IF NOT EXISTS {t}_no_{op.lower()} BEFORE {op} ON {t}
BEGIN SELECT RAISE(ABORT, 'the run history is append-only: record a correcting run instead'); END;"""
             for t in ("runs", "metrics", "verdicts", "run_chain", "run_data", "reports", "run_files", "report_chain",
                       "run_calibration", "meta") for op in ("UPDATE", "DELETE")]
APPLICATION = "rigval run history"
# the columns each table of a rigval history has had since schema 1 (a look-alike without them is foreign)
COLUMNS = {"meta": {"key", "value"},
            "runs": {"run_id", "uuid", "recorded_at", "run_date", "rig_serial", "kind", "protocol", "outcome",
                     "is_baseline"},
            "metrics": {"run_id", "name", "value", "u", "unit", "n"},
            "verdicts": {"run_id", "criterion", "value", "U", "outcome"}}


def connect(path: Path, timeout_s: float) -> sqlite3.Connection:
    """A connection as every writer and reader of the suite opens one: a busy timeout, foreign keys, recursive
    triggers (so that ``INSERT OR REPLACE``'s implicit delete meets the append-only trigger), WAL journal.

    Parameters
    ----------
    path : Path, the database file.
    timeout_s : float, s, the busy timeout.

    Returns
    -------
    sqlite3.Connection
    """
    con = sqlite3.connect(path, timeout=timeout_s, isolation_level=None)
    con.execute(f"PRAGMA busy_timeout = {int(timeout_s * 1000)}")
    con.execute("PRAGMA foreign_keys = ON")
    con.execute("PRAGMA recursive_triggers = ON")   # REPLACE's implicit delete fires the delete trigger
    con.execute("PRAGMA journal_mode = WAL")
    return con


def create_database(path: Path) -> None:
    """Build the database under a temporary name, then link it into place: of several processes
    creating it at once, one link wins and every process opens that same whole file.

    Parameters
    ----------
    path : Path, the database file to create.
    """
    import tempfile
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    os.close(fd)
    try:
        con = sqlite3.connect(tmp, isolation_level=None)
        try:
            con.executescript(SCHEMA + "\n".join(TRIGGERS))
            con.execute("INSERT INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
            con.execute("INSERT INTO meta VALUES ('application', ?)", (APPLICATION,))
            con.execute("INSERT INTO meta VALUES ('chain_from', '1')")
            con.execute("INSERT INTO meta VALUES ('unchained_reports', '0')")
        finally:
            con.close()
        try:
            os.link(tmp, path)
        except FileExistsError:
            pass                                   # another process made it first: use theirs
    finally:
        os.unlink(tmp)


def inspect_database(path: Path, timeout_s: float) -> None:
    """Look before writing: a read-only check that the file is a whole rigval history.

    Parameters
    ----------
    path : Path, the database file.
    timeout_s : float, s, the busy timeout.

    Raises
    ------
    InputError
        When the file is not a rigval history, or not a whole one.
    """
    # a WAL-mode file nobody has open would get -wal and -shm files beside it even read-only: read it as
    # immutable then (a writer in WAL mode always has its -wal file there)
    quiet = not any(path.with_name(path.name + x).exists() for x in ("-wal", "-shm", "-journal"))
    uri = f"{path.resolve().as_uri()}?mode=ro" + ("&immutable=1" if quiet else "")
    try:
        con = sqlite3.connect(uri, uri=True, timeout=timeout_s)
        try:
            ok = con.execute("PRAGMA quick_check").fetchone()[0]
            if ok != "ok":
                raise sqlite3.DatabaseError(ok)
            tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
            meta = dict(con.execute("SELECT key, value FROM meta").fetchall()) if "meta" in tables else {}
            columns = {t: {r[1] for r in con.execute(f"PRAGMA table_info({t})")} for t in COLUMNS if t in tables}
        finally:
            con.close()
    except sqlite3.DatabaseError as exc:
        raise InputError(path, f"is damaged or not an SQLite database ({exc})",
                         expected="a rigval run-history database",
                         hint="nothing was written; restore it from a backup or choose another --history path") \
            from None
    if not {"meta", "runs", "metrics", "verdicts"} <= tables or "schema_version" not in meta or \
            meta.get("application", APPLICATION) != APPLICATION or \
            any(not need <= columns.get(t, set()) for t, need in COLUMNS.items() if t in tables):
        raise InputError(path, "is an SQLite database but not a rigval run history",
                         expected="a file created by rigval", hint="nothing was written; choose another --history path")
    try:
        version = int(meta["schema_version"])
    except (TypeError, ValueError):
        raise InputError(path, f"schema version {str(meta['schema_version'])[:40]!r} is not a number",
                         field="meta.schema_version", expected=f"an integer <= {SCHEMA_VERSION}",
                         hint="nothing was written; choose another --history path") from None
    if version > SCHEMA_VERSION:
        raise InputError(path, f"schema version {version} is newer than this rigval knows",
                         field="meta.schema_version", expected=f"<= {SCHEMA_VERSION}")


def mark_chain_start(con) -> None:
    """Record, once, from which run on every run must be on the chain, and how many report rows were
    recorded before the report chain existed: rows before were recorded by a version without it. A
    history made by this version chains from its first row.

    Parameters
    ----------
    con : sqlite3.Connection, open on the history, in a transaction.
    """
    meta = dict(con.execute("SELECT key, value FROM meta").fetchall())
    if "chain_from" not in meta:
        chained = [r[0] for r in con.execute("SELECT run_id FROM run_chain")]
        recorded = [r[0] for r in con.execute("SELECT run_id FROM runs")]
        start = min(chained) if chained else (max(recorded) + 1 if recorded else 1)
        con.execute("INSERT OR IGNORE INTO meta VALUES ('chain_from', ?)", (str(start),))
    if "unchained_reports" not in meta:
        n = con.execute("SELECT COUNT(*) FROM reports").fetchone()[0] - \
            con.execute("SELECT COUNT(*) FROM report_chain").fetchone()[0]
        con.execute("INSERT OR IGNORE INTO meta VALUES ('unchained_reports', ?)", (str(n),))


def upgrade(con) -> None:
    """An older history gains the later tables and triggers (nothing is changed, only added) and its chain's
    start.

    Parameters
    ----------
    con : sqlite3.Connection, open on the history, in a transaction.
    """
    con.executescript(SCHEMA + "\n".join(TRIGGERS))
    mark_chain_start(con)
