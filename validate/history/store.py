"""The run history: every run recorded in a local SQLite database, append-only.

A run row holds the rig serial, the protocol and its version, dates, operator, the
input files' SHA-256, the outcome and the report's path and hash; its metrics (value,
standard uncertainty, unit, sample count, limits) and verdicts sit in their own
tables. Triggers refuse any UPDATE or DELETE: a recorded run is never changed, a
correction is a new run whose ``corrects`` names the old one. Writers take an
immediate transaction with a busy timeout, so two processes writing at once both
land. A damaged or foreign file is reported, never overwritten.
"""

from __future__ import annotations

import json
import os
import sqlite3
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..io.errors import InputError

SCHEMA_VERSION = 1
ENV_VAR = "RIGVAL_HISTORY"

_SCHEMA = """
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
CREATE INDEX IF NOT EXISTS runs_by_rig ON runs (rig_serial, run_date);
CREATE INDEX IF NOT EXISTS metrics_by_run ON metrics (run_id);
"""
_TRIGGERS = [f"""CREATE TRIGGER IF NOT EXISTS {t}_no_{op.lower()} BEFORE {op} ON {t}
BEGIN SELECT RAISE(ABORT, 'the run history is append-only: record a correcting run instead'); END;"""
             for t in ("runs", "metrics", "verdicts") for op in ("UPDATE", "DELETE")]


def default_path() -> Path:
    """``$RIGVAL_HISTORY`` or ``rigval-history.sqlite`` in the working folder."""
    return Path(os.environ.get(ENV_VAR, "rigval-history.sqlite"))


@dataclass
class RunRecord:
    """What is recorded of one run (metrics and verdicts as DataFrames)."""

    rig_serial: str
    kind: str                      # 'acceptance', 'check' or 'protocol'
    protocol: str
    protocol_version: str
    run_date: str                  # ISO date (or date-time) of the measurement
    outcome: str
    metrics: pd.DataFrame          # name, value, u, unit, n, lower_limit, upper_limit
    verdicts: pd.DataFrame         # criterion, value, U, unit, lower_limit, upper_limit, rule, outcome
    operator: str = ""
    is_baseline: bool = False
    corrects: int | None = None
    inputs_sha256: dict | None = None
    report_path: str = ""
    report_sha256: str = ""
    software_version: str = ""
    note: str = ""


class History:
    """A run history database. Opening checks that the file is one (or creates it)."""

    def __init__(self, path=None, timeout_s: float = 30.0):
        self.path = Path(path) if path is not None else default_path()
        self.timeout_s = timeout_s
        exists = self.path.exists()
        if exists and self.path.is_dir():
            raise InputError(self.path, "is a folder", expected="a run-history database file")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            con = self._connect()
            try:
                if exists:
                    ok = con.execute("PRAGMA quick_check").fetchone()[0]
                    if ok != "ok":
                        raise sqlite3.DatabaseError(ok)
                    tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
                    if tables and "runs" not in tables:
                        raise InputError(self.path, "is an SQLite database but not a rigval run history",
                                         expected="a file created by rigval", hint="choose another --db path")
                con.executescript(_SCHEMA + "\n".join(_TRIGGERS))
                con.execute("INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
                version = int(con.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()[0])
                if version > SCHEMA_VERSION:
                    raise InputError(self.path, f"schema version {version} is newer than this rigval knows",
                                     field="meta.schema_version", expected=f"<= {SCHEMA_VERSION}")
            finally:
                con.close()
        except sqlite3.DatabaseError as exc:
            raise InputError(self.path, f"is damaged or not an SQLite database ({exc})",
                             expected="a rigval run-history database",
                             hint="nothing was written; restore it from a backup or choose another --db path") from None

    def _connect(self) -> sqlite3.Connection:
        con = sqlite3.connect(self.path, timeout=self.timeout_s, isolation_level=None)
        con.execute(f"PRAGMA busy_timeout = {int(self.timeout_s * 1000)}")
        con.execute("PRAGMA foreign_keys = ON")
        con.execute("PRAGMA journal_mode = WAL")
        return con

    def record(self, run: RunRecord) -> int:
        """Append a run with its metrics and verdicts in one transaction; returns its run id."""
        import datetime as dt
        from .. import __version__
        con = self._connect()
        try:
            con.execute("BEGIN IMMEDIATE")
            cur = con.execute(
                "INSERT INTO runs (uuid, recorded_at, run_date, rig_serial, kind, protocol, protocol_version, "
                "operator, outcome, is_baseline, corrects, inputs_sha256, report_path, report_sha256, "
                "software_version, note) VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                (str(uuid.uuid4()), dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"), run.run_date,
                 run.rig_serial, run.kind, run.protocol, run.protocol_version, run.operator, run.outcome,
                 int(run.is_baseline), run.corrects, json.dumps(run.inputs_sha256 or {}, sort_keys=True),
                 run.report_path, run.report_sha256, run.software_version or __version__, run.note))
            run_id = cur.lastrowid
            m = run.metrics
            con.executemany("INSERT INTO metrics VALUES (?,?,?,?,?,?,?,?)",
                            [(run_id, r.name, _f(r.value), _f(r.u), r.unit, _i(r.n), _f(r.lower_limit),
                              _f(r.upper_limit)) for r in m.itertuples(index=False)])
            v = run.verdicts
            con.executemany("INSERT INTO verdicts VALUES (?,?,?,?,?,?,?,?,?)",
                            [(run_id, r.criterion, _f(r.value), _f(r.U), r.unit, _f(r.lower_limit),
                              _f(r.upper_limit), r.rule, r.outcome) for r in v.itertuples(index=False)])
            con.execute("COMMIT")
            return int(run_id)
        except BaseException:
            if con.in_transaction:
                con.execute("ROLLBACK")
            raise
        finally:
            con.close()

    def runs(self, rig_serial: str | None = None, protocol: str | None = None, since: str | None = None,
             until: str | None = None, kind: str | None = None) -> pd.DataFrame:
        """Runs matching the filters, oldest first."""
        q, args = "SELECT * FROM runs WHERE 1=1", []
        for col, val, op in (("rig_serial", rig_serial, "="), ("protocol", protocol, "="), ("kind", kind, "="),
                             ("run_date", since, ">="), ("run_date", until, "<=")):
            if val is not None:
                q += f" AND {col} {op} ?"
                args.append(val)
        con = self._connect()
        try:
            return pd.read_sql_query(q + " ORDER BY run_date, run_id", con, params=args)
        finally:
            con.close()

    def metrics(self, run_ids) -> pd.DataFrame:
        ids = [int(i) for i in run_ids]
        if not ids:
            return pd.DataFrame(columns=["run_id", "name", "value", "u", "unit", "n", "lower_limit", "upper_limit"])
        con = self._connect()
        try:
            return pd.read_sql_query(f"SELECT * FROM metrics WHERE run_id IN ({','.join('?' * len(ids))})", con,
                                     params=ids)
        finally:
            con.close()

    def baseline(self, rig_serial: str) -> pd.Series | None:
        """The accepted baseline: the latest run of this rig marked as baseline."""
        r = self.runs(rig_serial)
        r = r[r["is_baseline"] == 1]
        return None if r.empty else r.iloc[-1]

    def export_csv(self, path, **filters) -> pd.DataFrame:
        """Runs with their metrics, one row per metric, as CSV."""
        from ..io.errors import atomic_write
        runs = self.runs(**filters)
        table = runs.merge(self.metrics(runs["run_id"]), on="run_id", how="left")
        with atomic_write(path, newline="") as fh:
            table.to_csv(fh, index=False, float_format="%.10g")
        return table


def _f(v):
    return None if v is None or (isinstance(v, float) and not np.isfinite(v)) else float(v)


def _i(v):
    return None if v is None or (isinstance(v, float) and not np.isfinite(v)) else int(v)
